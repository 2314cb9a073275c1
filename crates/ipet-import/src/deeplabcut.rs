//! DeepLabCut prediction CSV (`deeplabcut.analyze_videos(..., save_as_csv=True)`, or
//! `analyze_videos_converth5_to_csv`).
//!
//! Accepted layout (pandas' CSV of DeepLabCut's multi-index data frame):
//!
//! ```text
//! scorer,DLC_resnet50_...,DLC_resnet50_...,DLC_resnet50_...,...
//! individuals,dog1,dog1,dog1,...            (multi-animal only; `single` for unique parts)
//! bodyparts,Nose,Nose,Nose,Withers,...
//! coords,x,y,likelihood,x,...
//! 0,101.5,200.25,0.98,...
//! ```
//!
//! - The header rows start with exactly `scorer`, (`individuals`,) `bodyparts`, `coords`, all
//!   with the same number of cells; after the first column, cells come in triples
//!   `x, y, likelihood` of one (individual,) bodypart.
//! - Every data row starts with the frame index, a non-negative integer, strictly increasing:
//!   row `f` of the result is frame `f`; frames without a row are missing.
//! - Cells are numbers; an empty cell or `nan` is missing. A point is missing when `x` or `y`
//!   is missing, the likelihood is 0, or the likelihood is empty (DeepLabCut's stitched and
//!   filtered multi-animal tracks hold interpolated positions without one: not detections);
//!   a likelihood must be in `[0, 1]`. Double-quoted cells (`"a,b"`, `""` for a quote) are understood; blank lines
//!   are skipped; `\r\n` line ends are fine.
//! - Multi-animal files: one individual is read, the first in column order unless named.
//!
//! Not read: labelled-data files (`CollectedData_*.csv`, whose index is image paths and that
//! have no likelihood). The `.h5` files are [`super::read_deeplabcut_h5`]'s.

use super::{input_err, name_list, read_text, Keypoints2d};
use crate::ImportError;
use std::path::Path;

/// Read a DeepLabCut prediction CSV; for a multi-animal file, the first individual.
pub fn read_deeplabcut_csv(path: &Path) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::First)?)
}

/// Read one individual (its name in the `individuals` row) of a multi-animal DeepLabCut CSV.
pub fn read_deeplabcut_csv_individual(
    path: &Path,
    individual: &str,
) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::Named(individual))?)
}

/// Every individual of a DeepLabCut prediction CSV, in column order, with its name (one
/// unnamed entry for a single-animal file).
pub fn read_deeplabcut_csv_all(path: &Path) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    read(path, Want::All)
}

/// Which individuals of a multi-animal file to read.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Want<'a> {
    /// The first in column order.
    First,
    /// The one with this name.
    Named(&'a str),
    /// All of them.
    All,
}

/// The one individual of a [`Want::First`] / [`Want::Named`] read.
pub(crate) fn one(mut v: Vec<(String, Keypoints2d)>) -> Result<Keypoints2d, ImportError> {
    v.pop()
        .map(|(_, kp)| kp)
        .ok_or_else(|| ImportError::Invalid("no individual read".into()))
}

/// Split one CSV line into cells (RFC 4180 quoting, no line breaks inside quotes).
fn split_csv(line: &str) -> Result<Vec<String>, String> {
    let mut cells = Vec::new();
    let mut chars = line.chars().peekable();
    loop {
        let mut cell = String::new();
        if chars.peek() == Some(&'"') {
            chars.next();
            loop {
                match chars.next() {
                    Some('"') if chars.peek() == Some(&'"') => {
                        chars.next();
                        cell.push('"');
                    }
                    Some('"') => break,
                    Some(c) => cell.push(c),
                    None => {
                        return Err(format!(
                            "cell {} has an unterminated quote",
                            cells.len() + 1
                        ))
                    }
                }
            }
            match chars.next() {
                None => {
                    cells.push(cell);
                    return Ok(cells);
                }
                Some(',') => cells.push(cell),
                Some(c) => {
                    return Err(format!(
                        "cell {}: `{c}` after a closing quote; expected `,`",
                        cells.len() + 1
                    ))
                }
            }
        } else {
            loop {
                match chars.next() {
                    None => {
                        cells.push(cell);
                        return Ok(cells);
                    }
                    Some(',') => {
                        cells.push(cell);
                        break;
                    }
                    Some(c) => cell.push(c),
                }
            }
        }
    }
}

/// A numeric cell: `Ok(NaN)` for empty / `nan`, `Err` for anything else that is not finite.
fn number(cell: &str) -> Result<f64, String> {
    let s = cell.trim();
    if s.is_empty() || s.eq_ignore_ascii_case("nan") {
        return Ok(f64::NAN);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!(
            "`{s}` is not finite; leave the cell empty for a missing value"
        )),
        Err(_) => Err(format!(
            "`{s}` is not a number; fix it or leave the cell empty"
        )),
    }
}

struct Part {
    name: String,
    /// Cell index of `x` (then `y`, `likelihood`).
    col: usize,
}

fn read(path: &Path, want: Want) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    let text = read_text(path)?;
    let err = |line: usize, msg: String| input_err(path, format!("line {line}: {msg}"));
    // Non-blank lines with their 1-based numbers.
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, l));
    let mut header = |expect: &[&str]| -> Result<(usize, Vec<String>), ImportError> {
        let Some((n, l)) = lines.next() else {
            return Err(input_err(
                path,
                format!(
                    "ends before the `{}` header row; is this a DeepLabCut prediction CSV?",
                    expect[0]
                ),
            ));
        };
        let cells = split_csv(l).map_err(|m| err(n, m))?;
        let first = cells[0].trim();
        if !expect.contains(&first) {
            let what = expect
                .iter()
                .map(|e| format!("`{e}`"))
                .collect::<Vec<_>>()
                .join(" or ");
            let hint = if expect[0] == "scorer" {
                "; is this a DeepLabCut prediction CSV (analyze_videos with save_as_csv=True)?"
            } else {
                "; DeepLabCut CSVs have the header rows scorer, [individuals,] bodyparts, coords"
            };
            return Err(err(
                n,
                format!(
                    "expected the {what} header row, found `{}`{hint}",
                    short(first)
                ),
            ));
        }
        Ok((n, cells))
    };
    let (n0, scorer) = header(&["scorer"])?;
    let width = scorer.len();
    if width >= 2 && scorer[1].trim().is_empty() {
        return Err(err(
            n0,
            "the scorer row has an empty second cell: this is a labelled-data file (image paths \
             as the index); ipet reads the prediction CSVs of analyze_videos"
                .into(),
        ));
    }
    if width < 4 || (width - 1) % 3 != 0 {
        return Err(err(
            n0,
            format!(
                "{width} cells; expected the frame index column and then x, y, likelihood per \
                 bodypart (1 + 3k cells)"
            ),
        ));
    }
    let (mut n, mut row) = header(&["bodyparts", "individuals"])?;
    let mut individuals: Option<Vec<String>> = None;
    let ni = n;
    if row[0].trim() == "individuals" {
        if row.len() != width {
            return Err(err(
                n,
                format!("{} cells, expected {width} as in the scorer row", row.len()),
            ));
        }
        individuals = Some(row.iter().map(|c| c.trim().to_string()).collect());
        (n, row) = header(&["bodyparts"])?;
    }
    let (nb, bodyparts) = (n, row);
    if bodyparts.len() != width {
        return Err(err(
            nb,
            format!(
                "{} cells, expected {width} as in the scorer row",
                bodyparts.len()
            ),
        ));
    }
    let (nc, coords) = header(&["coords"])?;
    if coords.len() != width {
        return Err(err(
            nc,
            format!(
                "{} cells, expected {width} as in the scorer row",
                coords.len()
            ),
        ));
    }

    // Group the columns: (individual, parts) in column order.
    let mut groups: Vec<(String, Vec<Part>)> = Vec::new();
    for col in (1..width).step_by(3) {
        let bp = bodyparts[col].trim();
        let triple: Vec<&str> = coords[col..col + 3].iter().map(|c| c.trim()).collect();
        if triple != ["x", "y", "likelihood"] {
            return Err(err(
                nc,
                format!(
                    "columns {}-{} (`{bp}`): coords `{}`, expected `x, y, likelihood`",
                    col + 1,
                    col + 3,
                    triple.join(", ")
                ),
            ));
        }
        if bodyparts[col + 1].trim() != bp || bodyparts[col + 2].trim() != bp || bp.is_empty() {
            return Err(err(
                nb,
                format!(
                    "columns {}-{}: bodypart names `{}`, `{}`, `{}` differ; each bodypart has \
                     three columns x, y, likelihood",
                    col + 1,
                    col + 3,
                    bodyparts[col].trim(),
                    bodyparts[col + 1].trim(),
                    bodyparts[col + 2].trim()
                ),
            ));
        }
        let ind = match &individuals {
            Some(ind) => {
                if ind[col + 1] != ind[col] || ind[col + 2] != ind[col] || ind[col].is_empty() {
                    return Err(err(
                        ni,
                        format!(
                            "columns {}-{}: individual names differ or are empty; each \
                             bodypart's three columns belong to one individual",
                            col + 1,
                            col + 3
                        ),
                    ));
                }
                ind[col].clone()
            }
            None => String::new(),
        };
        let gi = match groups.iter().position(|(g, _)| *g == ind) {
            Some(gi) => gi,
            None => {
                groups.push((ind.clone(), Vec::new()));
                groups.len() - 1
            }
        };
        if groups[gi].1.iter().any(|p| p.name == bp) {
            return Err(err(
                nb,
                format!(
                    "bodypart `{bp}` appears twice{}",
                    if ind.is_empty() {
                        String::new()
                    } else {
                        format!(" for individual `{ind}`")
                    }
                ),
            ));
        }
        groups[gi].1.push(Part {
            name: bp.to_string(),
            col,
        });
    }
    let picked = pick_individuals(path, &groups, individuals.is_some(), want)?;
    let parts: Vec<&Part> = picked.iter().flat_map(|(_, p)| p.iter()).collect();

    // Data rows.
    let mut rows: Vec<(usize, Vec<[f64; 3]>)> = Vec::new();
    for (ln, l) in lines {
        let cells = split_csv(l).map_err(|m| err(ln, m))?;
        if cells.len() != width {
            return Err(err(
                ln,
                format!("{} cells, expected {width} as in the header", cells.len()),
            ));
        }
        let idx = cells[0].trim();
        let frame: usize = idx.parse().map_err(|_| {
            err(
                ln,
                format!(
                    "column 1: frame index `{}` is not a non-negative integer",
                    short(idx)
                ),
            )
        })?;
        if let Some((prev, _)) = rows.last() {
            if frame <= *prev {
                return Err(err(
                    ln,
                    format!(
                        "frame index {frame} after {prev}; rows must be in increasing frame order"
                    ),
                ));
            }
        }
        let mut pts = Vec::with_capacity(parts.len());
        for p in &parts {
            let mut v = [0.0; 3];
            for (k, coord) in ["x", "y", "likelihood"].iter().enumerate() {
                let c = p.col + k;
                v[k] = number(&cells[c]).map_err(|m| {
                    err(ln, format!("column {} (`{}` {coord}): {m}", c + 1, p.name))
                })?;
            }
            let [x, y, lik] = v;
            // x and y without a likelihood: a position DeepLabCut interpolated (stitched or
            // filtered tracks), not a detection; `set` stores it as missing.
            if x.is_finite() && y.is_finite() && !lik.is_nan() && !(0.0..=1.0).contains(&lik) {
                return Err(err(
                    ln,
                    format!(
                        "column {} (`{}` likelihood): {lik} is outside [0, 1]",
                        p.col + 3,
                        p.name
                    ),
                ));
            }
            pts.push(v);
        }
        rows.push((frame, pts));
    }
    let Some((last, _)) = rows.last() else {
        return Err(input_err(path, "no data rows after the header rows"));
    };
    let frames = last + 1;
    if frames > 10 * rows.len() + 10_000 {
        return Err(input_err(
            path,
            format!(
                "the last frame index is {last} but there are only {} rows; the first column must \
                 be the frame number",
                rows.len()
            ),
        ));
    }
    Ok(split_individuals(&picked, frames, &rows))
}

/// Per picked individual (name, parts) its keypoints from `rows` (frame, the values of every
/// picked part in order).
pub(crate) fn split_individuals<T: Named>(
    picked: &[(&str, &[T])],
    frames: usize,
    rows: &[(usize, Vec<[f64; 3]>)],
) -> Vec<(String, Keypoints2d)> {
    let mut out = Vec::with_capacity(picked.len());
    let mut j0 = 0;
    for (name, parts) in picked {
        let joints: Vec<String> = parts.iter().map(|p| p.name().to_string()).collect();
        let mut kp = Keypoints2d::missing(joints, frames);
        for (f, pts) in rows {
            for (j, [x, y, l]) in pts[j0..j0 + parts.len()].iter().copied().enumerate() {
                kp.set(*f, j, x, y, l);
            }
        }
        j0 += parts.len();
        out.push(((*name).to_string(), kp));
    }
    out
}

/// A bodypart column set with a name.
pub(crate) trait Named {
    fn name(&self) -> &str;
}

impl Named for Part {
    fn name(&self) -> &str {
        &self.name
    }
}

/// The individuals' columns `want` asks for out of `groups` ((individual, parts) in column
/// order): see [`pick_individual`]; [`Want::All`]: every group.
pub(crate) fn pick_individuals<'a, T>(
    path: &Path,
    groups: &'a [(String, Vec<T>)],
    multi: bool,
    want: Want,
) -> Result<Vec<(&'a str, &'a [T])>, ImportError> {
    match want {
        Want::All if groups.is_empty() => Err(input_err(path, "no bodypart columns")),
        Want::All => Ok(groups
            .iter()
            .map(|(n, p)| (n.as_str(), p.as_slice()))
            .collect()),
        Want::First | Want::Named(_) => {
            let w = match want {
                Want::Named(w) => Some(w),
                _ => None,
            };
            let p = pick_individual(path, groups, multi, w)?;
            let name = groups
                .iter()
                .find(|(n, _)| w.is_none_or(|w| n == w))
                .map_or("", |(n, _)| n.as_str());
            Ok(vec![(name, p)])
        }
    }
}

/// One individual's columns out of `groups` ((individual, parts) in column order, at least one):
/// the first without `want`, else the one named `want`. `multi`: the file names individuals.
pub(crate) fn pick_individual<'a, T>(
    path: &Path,
    groups: &'a [(String, Vec<T>)],
    multi: bool,
    want: Option<&str>,
) -> Result<&'a [T], ImportError> {
    match (want, multi) {
        (None, _) => groups
            .first()
            .map(|(_, p)| p.as_slice())
            .ok_or_else(|| input_err(path, "no bodypart columns")),
        (Some(w), true) => match groups.iter().find(|(g, _)| g == w) {
            Some((_, p)) => Ok(p),
            None => {
                let names: Vec<String> = groups.iter().map(|(g, _)| g.clone()).collect();
                Err(input_err(
                    path,
                    format!("no individual `{w}`; the file has {}", name_list(&names)),
                ))
            }
        },
        (Some(w), false) => Err(input_err(
            path,
            format!(
                "individual `{w}` requested, but this is a single-animal file (no `individuals` \
                 row or column level); read it without naming an individual"
            ),
        )),
    }
}

/// At most 40 characters of a cell for a message.
fn short(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{map_joints, InstancePick};
    use super::*;
    use ndarray::s;

    const NAN: f32 = f32::NAN;

    #[test]
    fn import_dlc_single_animal_exact() {
        let kp = read_deeplabcut_csv(&fixture("dlc_single.csv")).unwrap();
        assert_eq!(kp.joints, vec!["Nose", "L_Eye", "Withers"]);
        assert_eq!(kp.data.shape(), &[4, 3, 3]);
        let d = &kp.data;
        assert_same(
            d.slice(s![0, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>()
                .as_slice(),
            &[101.5, 200.25, 0.9375, 95.0, 190.5, 0.875, 300.0, 150.0, 0.5],
        );
        // Empty L_Eye cells in frame 1.
        assert_same(&d.slice(s![1, 1, ..]).to_vec(), &[NAN, NAN, 0.0]);
        assert_same(&d.slice(s![1, 2, ..]).to_vec(), &[301.0, 151.0, 0.25]);
        // Likelihood 0 is missing.
        assert_same(&d.slice(s![2, 0, ..]).to_vec(), &[NAN, NAN, 0.0]);
        assert_same(&d.slice(s![2, 2, ..]).to_vec(), &[302.0, 152.0, 1.0]);
        // Empty x only: missing.
        assert_same(&d.slice(s![3, 2, ..]).to_vec(), &[NAN, NAN, 0.0]);
        assert_same(&d.slice(s![3, 0, ..]).to_vec(), &[104.5, 203.25, 0.96875]);
        let missing = d.slice(s![.., .., 0]).iter().filter(|v| v.is_nan()).count();
        assert_eq!(missing, 3);
    }

    #[test]
    fn import_dlc_multi_animal_first_and_named() {
        let path = fixture("dlc_multi.csv");
        let first = read_deeplabcut_csv(&path).unwrap();
        assert_eq!(first.joints, vec!["Nose", "Withers"]);
        assert_eq!(first.data.shape(), &[3, 2, 3]);
        assert_same(
            &first.data.slice(s![0, 0, ..]).to_vec(),
            &[10.5, 20.5, 0.75],
        );
        assert_same(&first.data.slice(s![2, 1, ..]).to_vec(), &[35.0, 45.0, 0.5]);
        let dog2 = read_deeplabcut_csv_individual(&path, "dog2").unwrap();
        assert_eq!(dog2.joints, vec!["Nose", "Withers"]);
        assert_same(
            &dog2.data.slice(s![0, 1, ..]).to_vec(),
            &[530.0, 540.0, 0.625],
        );
        // dog2 is not detected in frame 1 (all cells empty).
        assert_same(
            &dog2
                .data
                .slice(s![1, .., ..])
                .iter()
                .copied()
                .collect::<Vec<_>>(),
            &[NAN, NAN, 0.0, NAN, NAN, 0.0],
        );
        assert_same(
            &dog2.data.slice(s![2, 0, ..]).to_vec(),
            &[512.0, 522.0, 0.875],
        );
        let single = read_deeplabcut_csv_individual(&path, "single").unwrap();
        assert_eq!(single.joints, vec!["ball"]);
        assert_same(
            &single.data.slice(s![1, 0, ..]).to_vec(),
            &[700.0, 710.0, 0.5],
        );
        let e = read_deeplabcut_csv_individual(&path, "dog3")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "{}: no individual `dog3`; the file has `dog1`, `dog2`, `single`",
                path.display()
            )
        );
        let e = read_deeplabcut_csv_individual(&fixture("dlc_single.csv"), "dog1")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("single-animal file (no `individuals` row"),
            "{e}"
        );
    }

    #[test]
    fn import_dlc_animalpose_names_map_to_dog() {
        let kp = read_deeplabcut_csv(&fixture("dlc_animalpose.csv")).unwrap();
        assert_eq!(
            kp.joints,
            vec!["Withers", "Nose", "L_F_Paw", "TailBase", "tail_tip"]
        );
        let dog = ipet_core::Skeleton::dog();
        let m = map_joints(&kp, &dog, None).unwrap();
        assert_eq!(m.shape(), &[2, 20, 3]);
        assert_same(&m.slice(s![0, 7, ..]).to_vec(), &[400.0, 300.0, 0.5]); // Withers
        assert_same(&m.slice(s![0, 4, ..]).to_vec(), &[520.0, 280.0, 0.75]); // Nose
        assert_same(&m.slice(s![0, 16, ..]).to_vec(), &[450.0, 420.0, 0.25]); // L_F_Paw
        assert_same(&m.slice(s![0, 6, ..]).to_vec(), &[300.0, 310.0, 1.0]); // TailBase
        assert_same(&m.slice(s![1, 16, ..]).to_vec(), &[NAN, NAN, 0.0]); // empty cells
        assert_same(&m.slice(s![1, 7, ..]).to_vec(), &[401.0, 301.0, 0.5]);
        // Every other dog joint is missing, in both frames.
        for j in [0, 1, 2, 3, 5, 8, 9, 10, 11, 12, 13, 14, 15, 17, 18, 19] {
            assert_same(
                &m.slice(s![.., j, ..]).iter().copied().collect::<Vec<_>>(),
                &[NAN, NAN, 0.0, NAN, NAN, 0.0],
            );
        }
        let _ = InstancePick::HighestScore;
    }

    #[test]
    fn import_dlc_errors_name_file_and_line() {
        let p = fixture("dlc_missing_header.csv");
        let e = read_deeplabcut_csv(&p).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: line 2: expected the `bodyparts` or `individuals` header row, found `coords`; \
                 DeepLabCut CSVs have the header rows scorer, [individuals,] bodyparts, coords",
                p.display()
            )
        );
        let p = fixture("dlc_bad_cell.csv");
        let e = read_deeplabcut_csv(&p).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: line 6: column 6 (`L_Eye` y): `19o.5` is not a number; fix it or leave the \
                 cell empty",
                p.display()
            )
        );
        let dir = tempfile::tempdir().unwrap();
        let good = std::fs::read_to_string(fixture("dlc_single.csv")).unwrap();
        let cases = [
            (good.replacen("scorer", "bodyparts", 1), "line 1: expected the `scorer` header row, found `bodyparts`; is this a DeepLabCut prediction CSV (analyze_videos with save_as_csv=True)?"),
            (good.replace("\n2,", "\n0,"), "line 6: frame index 0 after 1; rows must be in increasing frame order"),
            (good.replace("301.0,151.0,0.25", "301.0,151.0"), "line 5: 9 cells, expected 10 as in the header"),
            (good.replace("301.0,151.0,0.25", "301.0,151.0,1.5"), "line 5: column 10 (`Withers` likelihood): 1.5 is outside [0, 1]"),
            (good.replace("x,y,likelihood\n", "x,y,likelihood\n\nabc"), "line 5: column 1: frame index `abc0` is not a non-negative integer"),
            (good.replacen("x,y,likelihood", "x,likelihood,y", 1), "line 3: columns 2-4 (`Nose`): coords `x, likelihood, y`, expected `x, y, likelihood`"),
        ];
        for (i, (text, msg)) in cases.iter().enumerate() {
            let p = dir.path().join(format!("bad{i}.csv"));
            std::fs::write(&p, text).unwrap();
            let e = read_deeplabcut_csv(&p).unwrap_err().to_string();
            assert_eq!(e, format!("{}: {msg}", p.display()));
            assert!(!e.contains('\n'));
        }
    }

    #[test]
    fn import_dlc_csv_quotes_and_crlf() {
        assert_eq!(
            split_csv("a,\"b,c\",\"d\"\"e\",").unwrap(),
            vec!["a", "b,c", "d\"e", ""]
        );
        assert!(split_csv("a,\"b").is_err());
        let dir = tempfile::tempdir().unwrap();
        let good = std::fs::read_to_string(fixture("dlc_single.csv")).unwrap();
        // x and y without a likelihood (an interpolated position): missing.
        let p = dir.path().join("nolik.csv");
        std::fs::write(&p, good.replace("301.0,151.0,0.25", "301.0,151.0,")).unwrap();
        let kp = read_deeplabcut_csv(&p).unwrap();
        assert_same(&kp.data.slice(s![1, 2, ..]).to_vec(), &[NAN, NAN, 0.0]);
        let p = dir.path().join("crlf.csv");
        std::fs::write(&p, good.replace('\n', "\r\n")).unwrap();
        let a = read_deeplabcut_csv(&p).unwrap();
        let b = read_deeplabcut_csv(&fixture("dlc_single.csv")).unwrap();
        assert_same(a.data.as_slice().unwrap(), b.data.as_slice().unwrap());
    }
}
