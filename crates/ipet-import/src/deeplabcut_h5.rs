//! DeepLabCut prediction `.h5` — its default output (`analyze_videos`, `filterpredictions`,
//! `stitch_tracklets`): a pandas data frame saved by PyTables (`df.to_hdf(path,
//! "df_with_missing", format="table")`).
//!
//! Accepted layout (the same data frame as the CSV, [`super::read_deeplabcut_csv`]):
//!
//! ```text
//! /df_with_missing                group; attributes (protocol-0 pickles, as PyTables writes):
//!     pandas_type = "frame_table"
//!     non_index_axes = [(1, [(scorer, [individual,] bodypart, coord), ...])]  column labels
//!     info = {1: {"names": ["scorer", ["individuals",] "bodyparts", "coords"]}, ...}
//!     values_cols = ["values_block_0", ...], index_cols = [(0, "index")]
//! /df_with_missing/table          compound dataset, one element per row:
//!     index            integer frame number
//!     values_block_0   float array, the columns of `table.attrs["values_block_0_kind"]`
//! ```
//!
//! - The key is `df_with_missing`, else the file's only pandas group (the unfiltered
//!   multi-animal `_el.h5` uses `tracks`).
//! - Column levels are found by their names in `info` (`bodyparts` and `coords` required,
//!   `individuals` for multi-animal files, `scorer` ignored); without names, 3 levels are
//!   scorer / bodyparts / coords and 4 add individuals second. Every bodypart (of an
//!   individual) needs the coords `x`, `y` and `likelihood`.
//! - Bodyparts and individuals come in column order, as the CSV lists them; the values are
//!   read through each block's own column list, so any column order and several value blocks
//!   are fine.
//! - The index is the frame number: non-negative integers, strictly increasing; row `f` of the
//!   result is frame `f`, frames without a row are missing.
//! - Points: as the CSV (missing where `x` or `y` is NaN or the likelihood is 0 or NaN; a
//!   likelihood must be in `[0, 1]`).
//!
//! Not read: labelled-data files (`CollectedData_*.h5`: image paths as the index, no
//! likelihood) and pandas' `fixed` format (`to_hdf` without `format="table"`).

use super::deeplabcut::{one, pick_individuals, split_individuals, Named, Want};
use super::h5::{attr, attr_bytes, attr_text, describe, number, numeric_size, open};
use super::pickle::{loads, PyValue};
use super::{input_err, name_list, one_line, Keypoints2d};
use crate::ImportError;
use hdf5_reader::{Attribute, Datatype, Hdf5File};
use std::path::Path;

/// Read a DeepLabCut prediction `.h5`; for a multi-animal file, the first individual.
pub fn read_deeplabcut_h5(path: &Path) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::First)?)
}

/// Read one individual (its name in the `individuals` column level) of a multi-animal
/// DeepLabCut `.h5`.
pub fn read_deeplabcut_h5_individual(
    path: &Path,
    individual: &str,
) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::Named(individual))?)
}

/// Every individual of a DeepLabCut prediction `.h5`, in column order, with its name (one
/// unnamed entry for a single-animal file).
pub fn read_deeplabcut_h5_all(path: &Path) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    read(path, Want::All)
}

/// Every individual of a DeepLabCut prediction file (by its extension, as [`read_deeplabcut`]).
pub fn read_deeplabcut_all(path: &Path) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    if is_h5(path) {
        read(path, Want::All)
    } else {
        super::read_deeplabcut_csv_all(path)
    }
}

fn is_h5(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("h5") || e.eq_ignore_ascii_case("hdf5"))
}

/// Read a DeepLabCut prediction file by its extension: `.h5` / `.hdf5` as
/// [`read_deeplabcut_h5`], anything else as the CSV; `individual` as the `_individual` readers.
pub fn read_deeplabcut(path: &Path, individual: Option<&str>) -> Result<Keypoints2d, ImportError> {
    match (is_h5(path), individual) {
        (true, None) => read_deeplabcut_h5(path),
        (true, Some(i)) => read_deeplabcut_h5_individual(path, i),
        (false, None) => super::read_deeplabcut_csv(path),
        (false, Some(i)) => super::read_deeplabcut_csv_individual(path, i),
    }
}

/// One bodypart's value positions: (block, index in the block) of x, y, likelihood.
struct Part {
    name: String,
    at: [Option<(usize, usize)>; 3],
}

/// A value block: the compound field's byte offset, element datatype and length.
struct Block {
    name: String,
    offset: usize,
    base: Datatype,
    size: usize,
    len: usize,
}

/// The pickle in attribute `name`, or an error naming it.
fn pickled(path: &Path, attrs: &[Attribute], at: &str, name: &str) -> Result<PyValue, ImportError> {
    let a = attr(attrs, name).ok_or_else(|| {
        input_err(
            path,
            format!(
                "{at} has no `{name}` attribute; is this a pandas table written by DeepLabCut?"
            ),
        )
    })?;
    let bytes = attr_bytes(a).ok_or_else(|| {
        input_err(
            path,
            format!("{at} attribute `{name}` is not a pickled string as PyTables writes it"),
        )
    })?;
    loads(bytes).map_err(|m| input_err(path, format!("{at} attribute `{name}`: {m}")))
}

/// The labels of one column as strings (a MultiIndex tuple).
fn label_tuple(v: &PyValue) -> Option<Vec<String>> {
    v.items()?
        .iter()
        .map(|x| match x {
            PyValue::Str(s) => Some(s.clone()),
            PyValue::Int(i) => Some(i.to_string()),
            _ => None,
        })
        .collect()
}

/// The pandas group of the file: `df_with_missing`, else the only group with `pandas_type`.
fn find_table_group(path: &Path, file: &Hdf5File) -> Result<String, ImportError> {
    let root = file.root_group().map_err(|e| {
        input_err(
            path,
            format!("cannot read the root group: {}", one_line(&e.to_string())),
        )
    })?;
    let (groups, datasets) = root.member_names().map_err(|e| {
        input_err(
            path,
            format!("cannot list the root group: {}", one_line(&e.to_string())),
        )
    })?;
    if groups.iter().any(|g| g == "df_with_missing") {
        return Ok("df_with_missing".into());
    }
    if datasets.iter().any(|d| d == "track_occupancy") {
        return Err(input_err(
            path,
            "this is a SLEAP analysis file (it has `track_occupancy`), not a DeepLabCut one; \
             import it with --format sleap",
        ));
    }
    let pandas: Vec<String> = groups
        .iter()
        .filter(|g| {
            file.group(&format!("/{g}"))
                .and_then(|grp| grp.attributes())
                .is_ok_and(|a| attr(&a, "pandas_type").is_some())
        })
        .cloned()
        .collect();
    match pandas.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(input_err(
            path,
            format!(
                "no pandas table (DeepLabCut writes the key `df_with_missing`); the file's groups \
                 are {}",
                name_list(&groups)
            ),
        )),
        many => Err(input_err(
            path,
            format!(
                "several pandas tables ({}) and none is `df_with_missing`; keep one per file",
                name_list(many)
            ),
        )),
    }
}

fn read(path: &Path, want: Want) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    let file = open(path)?;
    let key = find_table_group(path, &file)?;
    let gat = format!("group `/{key}`");
    let group = file
        .group(&format!("/{key}"))
        .map_err(|e| input_err(path, format!("{gat}: {}", one_line(&e.to_string()))))?;
    let gattrs = group.attributes().map_err(|e| {
        input_err(
            path,
            format!("{gat}: attributes: {}", one_line(&e.to_string())),
        )
    })?;
    let pandas_type = attr(&gattrs, "pandas_type")
        .and_then(attr_text)
        .unwrap_or_default();
    match pandas_type.as_str() {
        "frame_table" => {}
        "frame" => {
            return Err(input_err(
                path,
                format!(
                    "{gat} is a pandas `fixed`-format frame; DeepLabCut writes format=\"table\": \
                     re-save it with df.to_hdf(path, key=\"df_with_missing\", format=\"table\") \
                     or import the CSV"
                ),
            ))
        }
        other => {
            return Err(input_err(
                path,
                format!(
                    "{gat} has pandas_type `{other}`, expected `frame_table` (a DeepLabCut data \
                     frame)"
                ),
            ))
        }
    }
    let table = group.dataset("table").map_err(|e| {
        input_err(
            path,
            format!(
                "{gat} has no `table` dataset ({})",
                one_line(&e.to_string())
            ),
        )
    })?;
    let tat = format!("`/{key}/table`");
    let Datatype::Compound {
        size: row_size,
        fields,
    } = table.dtype().clone()
    else {
        return Err(input_err(
            path,
            format!(
                "{tat} holds {}, expected a compound table",
                describe(table.dtype())
            ),
        ));
    };
    let row_size = row_size as usize;
    let tattrs = table.attributes();

    // Column labels and level names.
    let axes = pickled(path, &gattrs, &gat, "non_index_axes")?;
    let columns: Vec<Vec<String>> = axes
        .items()
        .and_then(|a| {
            a.iter().find_map(|ax| match ax.items() {
                Some([PyValue::Int(1), labels]) => labels.items(),
                _ => None,
            })
        })
        .ok_or_else(|| {
            input_err(
                path,
                format!("{gat} attribute `non_index_axes` has no column axis (axis 1)"),
            )
        })?
        .iter()
        .map(label_tuple)
        .collect::<Option<_>>()
        .ok_or_else(|| {
            input_err(
                path,
                format!(
                    "{gat}: the columns are not DeepLabCut's multi-level (scorer, [individuals,] \
                     bodyparts, coords) labels"
                ),
            )
        })?;
    let nlev = columns.first().map_or(0, Vec::len);
    if columns.is_empty() || columns.iter().any(|c| c.len() != nlev) {
        return Err(input_err(
            path,
            format!("{gat}: no columns, or columns with different numbers of levels"),
        ));
    }
    let names: Vec<Option<String>> = match attr(&gattrs, "info") {
        Some(_) => {
            let info = pickled(path, &gattrs, &gat, "info")?;
            let level_names = info
                .get(&PyValue::Int(1))
                .and_then(|l| l.get(&PyValue::Str("names".into())))
                .and_then(PyValue::items);
            match level_names {
                Some(n) => n.iter().map(|v| v.as_str().map(str::to_string)).collect(),
                None => vec![None; nlev],
            }
        }
        None => vec![None; nlev],
    };
    let level = |want: &str| names.iter().position(|n| n.as_deref() == Some(want));
    let (ind_level, bp_level, coord_level) = if names.iter().all(Option::is_none) {
        match nlev {
            3 => (None, 1, 2),
            4 => (Some(1), 2, 3),
            _ => {
                return Err(input_err(
                    path,
                    format!(
                        "{gat}: {nlev} unnamed column levels; DeepLabCut's are scorer, \
                         [individuals,] bodyparts, coords"
                    ),
                ))
            }
        }
    } else {
        if names.len() != nlev {
            return Err(input_err(
                path,
                format!(
                    "{gat}: `info` names {} column levels but the columns have {nlev}",
                    names.len()
                ),
            ));
        }
        let (Some(bp), Some(co)) = (level("bodyparts"), level("coords")) else {
            let shown: Vec<String> = names
                .iter()
                .map(|n| n.clone().unwrap_or_else(|| "None".into()))
                .collect();
            return Err(input_err(
                path,
                format!(
                    "{gat}: column levels {}; a DeepLabCut table has bodyparts and coords",
                    name_list(&shown)
                ),
            ));
        };
        (level("individuals"), bp, co)
    };

    // Where each column's values are: blocks of `values_cols`, each with its `_kind` labels.
    let values_cols = pickled(path, &gattrs, &gat, "values_cols")?;
    let block_names: Vec<String> = values_cols
        .items()
        .and_then(|v| v.iter().map(|b| b.as_str().map(str::to_string)).collect())
        .ok_or_else(|| {
            input_err(
                path,
                format!("{gat} attribute `values_cols` is not a list of names"),
            )
        })?;
    let mut blocks: Vec<Block> = Vec::new();
    let mut located: Vec<(Vec<String>, (usize, usize))> = Vec::new();
    for name in &block_names {
        let field = fields.iter().find(|f| f.name == *name).ok_or_else(|| {
            input_err(
                path,
                format!("{tat} has no field `{name}` (named in `values_cols`)"),
            )
        })?;
        let (base, len) = match &field.datatype {
            Datatype::Array { base, dims } => {
                (base.as_ref().clone(), dims.iter().product::<u64>() as usize)
            }
            other => (other.clone(), 1),
        };
        let size = numeric_size(&base).ok_or_else(|| {
            input_err(
                path,
                format!(
                    "{tat} field `{name}` holds {}, expected numbers",
                    describe(&base)
                ),
            )
        })?;
        let kind = pickled(path, &tattrs, &tat, &format!("{name}_kind"))?;
        let labels: Vec<Vec<String>> = kind
            .items()
            .and_then(|k| k.iter().map(label_tuple).collect())
            .ok_or_else(|| {
                input_err(
                    path,
                    format!("{tat} attribute `{name}_kind` is not a list of column labels"),
                )
            })?;
        if labels.len() != len {
            return Err(input_err(
                path,
                format!(
                    "{tat} field `{name}` holds {len} values per row but `{name}_kind` names {} \
                     columns",
                    labels.len()
                ),
            ));
        }
        let bi = blocks.len();
        for (k, l) in labels.into_iter().enumerate() {
            located.push((l, (bi, k)));
        }
        blocks.push(Block {
            name: name.clone(),
            offset: field.byte_offset as usize,
            base,
            size,
            len,
        });
    }

    // Group the columns: (individual, parts) in column order.
    let mut groups: Vec<(String, Vec<Part>)> = Vec::new();
    for col in &columns {
        let at = located
            .iter()
            .find(|(l, _)| l == col)
            .map(|(_, a)| *a)
            .ok_or_else(|| {
                input_err(
                    path,
                    format!(
                        "column ({}) is in `non_index_axes` but in no value block",
                        col.join(", ")
                    ),
                )
            })?;
        let ind = ind_level.map(|i| col[i].clone()).unwrap_or_default();
        let bp = &col[bp_level];
        let k = match col[coord_level].as_str() {
            "x" => 0,
            "y" => 1,
            "likelihood" => 2,
            other => {
                return Err(input_err(
                    path,
                    format!(
                        "column ({}): coord `{other}`, expected x, y or likelihood",
                        col.join(", ")
                    ),
                ))
            }
        };
        let gi = match groups.iter().position(|(g, _)| *g == ind) {
            Some(gi) => gi,
            None => {
                groups.push((ind.clone(), Vec::new()));
                groups.len() - 1
            }
        };
        let parts = &mut groups[gi].1;
        let pi = match parts.iter().position(|p| p.name == *bp) {
            Some(pi) => pi,
            None => {
                parts.push(Part {
                    name: bp.clone(),
                    at: [None; 3],
                });
                parts.len() - 1
            }
        };
        if parts[pi].at[k].replace(at).is_some() {
            return Err(input_err(
                path,
                format!("column ({}) appears twice", col.join(", ")),
            ));
        }
    }
    for (ind, parts) in &groups {
        for p in parts {
            if let Some(k) = p.at.iter().position(Option::is_none) {
                let what = ["x", "y", "likelihood"][k];
                let who = if ind.is_empty() {
                    format!("bodypart `{}`", p.name)
                } else {
                    format!("individual `{ind}` bodypart `{}`", p.name)
                };
                let hint = if k == 2 {
                    "; a labelled-data file (CollectedData_*.h5) has no likelihood: ipet reads \
                     the predictions of analyze_videos"
                } else {
                    ""
                };
                return Err(input_err(
                    path,
                    format!("{who} has no `{what}` column{hint}"),
                ));
            }
        }
    }
    let picked = pick_individuals(path, &groups, ind_level.is_some(), want)?;
    let parts: Vec<&Part> = picked.iter().flat_map(|(_, p)| p.iter()).collect();

    // The index field.
    let index_cols = pickled(path, &gattrs, &gat, "index_cols")?;
    let index_name = index_cols
        .items()
        .and_then(|i| i.first())
        .and_then(PyValue::items)
        .and_then(|t| t.get(1))
        .and_then(PyValue::as_str)
        .unwrap_or("index")
        .to_string();
    let index = fields
        .iter()
        .find(|f| f.name == index_name)
        .ok_or_else(|| input_err(path, format!("{tat} has no index field `{index_name}`")))?;
    if numeric_size(&index.datatype).is_none() {
        let hint = if matches!(index.datatype, Datatype::String { .. }) {
            ": image paths, so this is a labelled-data file (CollectedData_*.h5); ipet reads the \
             predictions of analyze_videos"
        } else {
            ""
        };
        return Err(input_err(
            path,
            format!(
                "{tat} index `{index_name}` holds {}, expected frame numbers{hint}",
                describe(&index.datatype)
            ),
        ));
    }

    // Rows.
    let raw = table.read_raw_bytes().map_err(|e| {
        input_err(
            path,
            format!("{tat} cannot be read ({})", one_line(&e.to_string())),
        )
    })?;
    let nrows = table.shape().first().copied().unwrap_or(0) as usize;
    if raw.len() < nrows * row_size {
        return Err(input_err(
            path,
            format!("{tat} is shorter than its {nrows} rows"),
        ));
    }
    for b in &blocks {
        if b.offset + b.len * b.size > row_size {
            return Err(input_err(
                path,
                format!("{tat} field `{}` lies outside the row", b.name),
            ));
        }
    }
    let mut rows: Vec<(usize, Vec<[f64; 3]>)> = Vec::with_capacity(nrows);
    for r in 0..nrows {
        let row = &raw[r * row_size..(r + 1) * row_size];
        let idx = number(&row[index.byte_offset as usize..], &index.datatype).unwrap_or(f64::NAN);
        if !(idx >= 0.0 && idx.fract() == 0.0 && idx < 1e12) {
            return Err(input_err(
                path,
                format!("row {r}: index {idx} is not a frame number (a non-negative integer)"),
            ));
        }
        let frame = idx as usize;
        if let Some((prev, _)) = rows.last() {
            if frame <= *prev {
                return Err(input_err(
                    path,
                    format!(
                        "row {r}: frame {frame} after {prev}; rows must be in increasing frame order"
                    ),
                ));
            }
        }
        let mut pts = Vec::with_capacity(parts.len());
        for p in &parts {
            let mut v = [f64::NAN; 3];
            for (k, at) in p.at.iter().enumerate() {
                if let Some((bi, i)) = at {
                    let b = &blocks[*bi];
                    let o = b.offset + i * b.size;
                    v[k] = number(&row[o..o + b.size], &b.base).unwrap_or(f64::NAN);
                }
            }
            let [x, y, lik] = v;
            if x.is_infinite() || y.is_infinite() {
                return Err(input_err(
                    path,
                    format!("row {r} (frame {frame}): `{}` x or y is infinite", p.name),
                ));
            }
            // x and y without a likelihood: interpolated, not detected (missing, as the CSV).
            if x.is_finite() && y.is_finite() && !lik.is_nan() && !(0.0..=1.0).contains(&lik) {
                return Err(input_err(
                    path,
                    format!(
                        "row {r} (frame {frame}): `{}` likelihood {lik} is outside [0, 1]",
                        p.name
                    ),
                ));
            }
            pts.push(v);
        }
        rows.push((frame, pts));
    }
    let Some((last, _)) = rows.last() else {
        return Err(input_err(path, format!("{tat} has no rows")));
    };
    let frames = last + 1;
    if frames > 10 * rows.len() + 10_000 {
        return Err(input_err(
            path,
            format!(
                "the last frame index is {last} but there are only {} rows; the index must be \
                 the frame number",
                rows.len()
            ),
        ));
    }
    Ok(split_individuals(&picked, frames, &rows))
}

impl Named for Part {
    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{read_deeplabcut_csv, read_deeplabcut_csv_individual};
    use super::*;
    use ndarray::s;

    const SINGLE: &str = "deeplabcut/vid1_camera-1DLC_resnet50_TESTNov4shuffle1_10filtered";
    const MULTI: &str =
        "deeplabcut/m3v1mp4shortDLC_effnet_b0_multi_mouseApr12shuffle1_5_el_filtered";

    fn same(a: &Keypoints2d, b: &Keypoints2d) {
        assert_eq!(a.joints, b.joints);
        assert_eq!(a.data.shape(), b.data.shape());
        // Bit for bit, NaN matching NaN.
        for (x, y) in a.data.iter().zip(b.data.iter()) {
            assert!(
                (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits(),
                "{x} vs {y}"
            );
        }
    }

    #[test]
    fn import_dlc_h5_single_animal_equals_its_csv() {
        let h5 = read_deeplabcut_h5(&test_data(&format!("{SINGLE}.h5"))).unwrap();
        let csv = read_deeplabcut_csv(&test_data(&format!("{SINGLE}.csv"))).unwrap();
        same(&h5, &csv);
        assert_eq!(
            h5.joints,
            vec!["bodypart1", "bodypart2", "bodypart3", "objectA"]
        );
        assert_eq!(h5.data.shape(), &[12, 4, 3]);
        // Row 0 of the CSV: 612.3765869140625,2.9905123710632324,0.5585317611694336, ...
        assert_same(
            &h5.data.slice(s![0, 0, ..]).to_vec(),
            &[
                612.376_586_914_062_5f64,
                2.990_512_371_063_232_4,
                0.558_531_761_169_433_6,
            ]
            .map(|v| v as f32),
        );
        // By extension: the same reader.
        let by_ext = read_deeplabcut(&test_data(&format!("{SINGLE}.h5")), None).unwrap();
        same(&by_ext, &h5);
        let e = read_deeplabcut_h5_individual(&test_data(&format!("{SINGLE}.h5")), "mouse1")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("single-animal file (no `individuals` row or column level)"),
            "{e}"
        );
    }

    #[test]
    fn import_dlc_h5_multi_animal_equals_its_csv_for_every_individual() {
        let h5p = test_data(&format!("{MULTI}.h5"));
        let csvp = test_data(&format!("{MULTI}.csv"));
        same(
            &read_deeplabcut_h5(&h5p).unwrap(),
            &read_deeplabcut_csv(&csvp).unwrap(),
        );
        for ind in ["individual1", "individual2", "individual3", "single"] {
            let h5 = read_deeplabcut_h5_individual(&h5p, ind).unwrap();
            let csv = read_deeplabcut_csv_individual(&csvp, ind).unwrap();
            same(&h5, &csv);
            assert_eq!(h5.frames(), 31, "{ind}");
            let by_ext = read_deeplabcut(&h5p, Some(ind)).unwrap();
            same(&by_ext, &h5);
        }
        // every individual in one read, in column order, as read one by one
        for all in [
            read_deeplabcut_all(&h5p).unwrap(),
            read_deeplabcut_all(&csvp).unwrap(),
        ] {
            let names: Vec<&str> = all.iter().map(|(n, _)| n.as_str()).collect();
            assert_eq!(
                names,
                ["individual1", "individual2", "individual3", "single"]
            );
            for (ind, kp) in &all {
                same(kp, &read_deeplabcut_h5_individual(&h5p, ind).unwrap());
            }
        }
        let one = read_deeplabcut_all(&test_data(&format!("{SINGLE}.h5"))).unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].0, "", "a single-animal file: one unnamed entry");
        let single = read_deeplabcut_h5_individual(&h5p, "single").unwrap();
        assert_eq!(single.joints, vec!["corner1", "corner2"]);
        // CSV row 0: ...,135.268,139.63,0.7609999775886536,215.291,233.065,0.531000018119812
        assert_same(
            &single
                .data
                .slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[135.268, 139.63, 0.761, 215.291, 233.065, 0.531],
        );
        let e = read_deeplabcut_h5_individual(&h5p, "mouse9")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}: no individual `mouse9`; the file has `individual1`, `individual2`, \
                 `individual3`, `single`",
                h5p.display()
            )
        );
    }

    #[test]
    fn import_dlc_h5_unfiltered_tracks_key() {
        // `_el.h5` keeps its table under `tracks`; values checked against h5py.
        let p = test_data("deeplabcut/m3v1mp4shortDLC_effnet_b0_multi_mouseApr12shuffle1_5_el.h5");
        let kp = read_deeplabcut_h5_individual(&p, "individual2").unwrap();
        assert_eq!(kp.joints, vec!["bodypart1", "bodypart2", "bodypart3"]);
        assert_eq!(kp.data.shape(), &[31, 3, 3]);
        assert_same(
            &kp.data.slice(s![12, 2, ..]).to_vec(),
            &[89.267f64, 467.221, 0.700_999_975_204_467_8].map(|v| v as f32),
        );
        assert_same(
            &kp.data.slice(s![11, 2, ..]).to_vec(),
            &[f32::NAN, f32::NAN, 0.0],
        );
        let single = read_deeplabcut_h5_individual(&p, "single").unwrap();
        assert_same(
            &single.data.slice(s![0, 1, ..]).to_vec(),
            &[215.291f64, 233.065, 0.531_000_018_119_812].map(|v| v as f32),
        );
    }

    #[test]
    fn import_dlc_h5_errors_name_file_and_what_to_do() {
        let p = test_data("deeplabcut/CollectedData_Mackenzie.h5");
        let e = read_deeplabcut_h5(&p).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: bodypart `Hand` has no `likelihood` column; a labelled-data file \
                 (CollectedData_*.h5) has no likelihood: ipet reads the predictions of \
                 analyze_videos",
                p.display()
            )
        );
        // A CSV given as .h5, a missing file, a SLEAP file.
        let csv = test_data(&format!("{SINGLE}.csv"));
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("x.h5");
        std::fs::copy(&csv, &fake).unwrap();
        let e = read_deeplabcut_h5(&fake).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: not a readable HDF5 file (", fake.display())),
            "{e}"
        );
        assert!(
            e.ends_with("give the .h5 file the tool wrote, or its CSV export"),
            "{e}"
        );
        let e = read_deeplabcut_h5(&dir.path().join("none.h5"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.h5: cannot read: "), "{e}");
        let e = read_deeplabcut_h5(&test_data("sleap/two_mice.analysis.h5"))
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("not a DeepLabCut one; import it with --format sleap"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
