//! SLEAP analysis `.h5` (SLEAP's File > Export Analysis HDF5 / `sleap-convert --format
//! analysis`, and sleap-io's `save_analysis_h5`).
//!
//! Accepted layout (datasets at the root):
//!
//! | dataset | stored shape (SLEAP's default, transposed for MATLAB) | what |
//! |---|---|---|
//! | `tracks` | `(tracks, 2, nodes, frames)` | x, y (pixels); NaN where missing |
//! | `node_names` | `(nodes,)` strings | the keypoint names |
//! | `track_names` | `(tracks,)` strings, or empty | the instance (animal) names; empty for an untracked single instance |
//! | `point_scores` | `(tracks, nodes, frames)` | per-point confidence; NaN for user-labelled points (optional) |
//! | `track_occupancy` | `(frames, tracks)` | 1 where the track has an instance (optional) |
//!
//! - The axis order of each array is read from its `dims` attribute (a JSON list of `frame`,
//!   `track`, `node`, `xy`, as sleap-io writes, e.g. its `preset="standard"` `(frames,
//!   tracks, nodes, 2)`); without one, SLEAP's transposed order above, or, where the file's
//!   root attribute `transpose` is false, the untransposed `(frames, nodes, 2, tracks)`,
//!   `(frames, nodes, tracks)` and `(tracks, frames)`.
//! - The sizes must agree: 2 coordinates, one node name per node, one track name per track
//!   (when names are given), and the same frames and tracks in every array.
//! - One track is read: the first, or the one named. Row `f` of the result is index `f` of
//!   the frame axis (the video frame when SLEAP exported all frames, its default).
//! - Score: `point_scores` clamped to `[0, 1]` (peak values can pass 1); a point with x and y
//!   but no score (NaN: a user-labelled point, or no `point_scores`) gets 1. A point is missing
//!   where x or y is NaN, its score is 0, or `track_occupancy` is 0.

use super::deeplabcut::{one, Want};
use super::h5::{attr, attr_int, attr_text, read_numbers, read_strings};
use super::{input_err, name_list, Keypoints2d};
use crate::ImportError;
use hdf5_reader::{Dataset, Hdf5File};
use std::path::Path;

/// Read the first track of a SLEAP analysis `.h5`.
pub fn read_sleap_analysis(path: &Path) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::First)?)
}

/// Read the track named `track` (an entry of `track_names`) of a SLEAP analysis `.h5`.
pub fn read_sleap_analysis_track(path: &Path, track: &str) -> Result<Keypoints2d, ImportError> {
    one(read(path, Want::Named(track))?)
}

/// Every track of a SLEAP analysis `.h5` in the file's order, with its name (one unnamed
/// entry for a file without track names).
pub fn read_sleap_analysis_all(path: &Path) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    read(path, Want::All)
}

/// The four axes of `tracks`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    Frame,
    Track,
    Node,
    Xy,
}

impl Axis {
    fn name(self) -> &'static str {
        match self {
            Axis::Frame => "frame",
            Axis::Track => "track",
            Axis::Node => "node",
            Axis::Xy => "xy",
        }
    }
}

/// A dataset's axis order from its `dims` attribute; `Ok(None)` without one.
fn dims_attr(path: &Path, ds: &Dataset, name: &str) -> Result<Option<Vec<Axis>>, ImportError> {
    let attrs = ds.attributes();
    let Some(a) = attr(&attrs, "dims") else {
        return Ok(None);
    };
    let bad = |what: String| {
        input_err(
            path,
            format!(
                "dataset `{name}` attribute `dims` {what}; expected a JSON list of \"frame\", \
                 \"track\", \"node\", \"xy\""
            ),
        )
    };
    let text = attr_text(a).ok_or_else(|| bad("is not a string".into()))?;
    let list: Vec<String> = serde_json::from_str(&text).map_err(|_| bad(format!("is `{text}`")))?;
    list.iter()
        .map(|d| match d.as_str() {
            "frame" => Ok(Axis::Frame),
            "track" => Ok(Axis::Track),
            "node" => Ok(Axis::Node),
            "xy" => Ok(Axis::Xy),
            other => Err(bad(format!("names `{other}`"))),
        })
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

/// A numeric array with named axes.
struct Named {
    name: &'static str,
    axes: Vec<Axis>,
    shape: Vec<usize>,
    values: Vec<f64>,
}

impl Named {
    /// Size of `axis`.
    fn size(&self, axis: Axis) -> Option<usize> {
        self.axes
            .iter()
            .position(|&a| a == axis)
            .map(|i| self.shape[i])
    }

    /// The element at the given axis indices.
    fn at(&self, idx: &[(Axis, usize)]) -> f64 {
        let mut flat = 0;
        for (k, a) in self.axes.iter().enumerate() {
            let i = idx.iter().find(|(b, _)| b == a).map_or(0, |(_, i)| *i);
            flat = flat * self.shape[k] + i;
        }
        self.values.get(flat).copied().unwrap_or(f64::NAN)
    }
}

fn dataset(file: &Hdf5File, name: &str) -> Option<Dataset> {
    file.dataset(&format!("/{name}")).ok()
}

/// Read a numeric dataset with its axis order (`dims`, else `default`).
fn named(
    path: &Path,
    ds: &Dataset,
    name: &'static str,
    default: &[Axis],
) -> Result<Named, ImportError> {
    let axes = dims_attr(path, ds, name)?.unwrap_or_else(|| default.to_vec());
    let (shape, values) =
        read_numbers(ds).map_err(|m| input_err(path, format!("dataset `{name}` {m}")))?;
    let mut sorted: Vec<&str> = axes.iter().map(|a| a.name()).collect();
    sorted.sort();
    let mut want: Vec<&str> = default.iter().map(|a| a.name()).collect();
    want.sort();
    if shape.len() != axes.len() || sorted != want {
        let axes: Vec<&str> = axes.iter().map(|a| a.name()).collect();
        return Err(input_err(
            path,
            format!(
                "dataset `{name}` has shape {shape:?} with axes ({}); expected the {} axes {}",
                axes.join(", "),
                want.len(),
                want.join(", ")
            ),
        ));
    }
    Ok(Named {
        name,
        axes,
        shape,
        values,
    })
}

fn read(path: &Path, want: Want) -> Result<Vec<(String, Keypoints2d)>, ImportError> {
    let file = super::h5::open(path)?;
    let Some(tracks_ds) = dataset(&file, "tracks") else {
        let hint = if file.group("/df_with_missing").is_ok() {
            "this is a DeepLabCut file; import it with --format dlc"
        } else {
            "is this a SLEAP analysis file (File > Export Analysis HDF5)? A .slp project must be \
             exported to one first"
        };
        return Err(input_err(path, format!("no dataset `tracks`; {hint}")));
    };
    let transposed = file
        .root_group()
        .ok()
        .and_then(|g| g.attributes().ok())
        .and_then(|a| attr(&a, "transpose").and_then(attr_int))
        .is_none_or(|t| t != 0);
    use Axis::*;
    let (d_tracks, d_scores, d_occ): (&[Axis], &[Axis], &[Axis]) = if transposed {
        (
            &[Track, Xy, Node, Frame],
            &[Track, Node, Frame],
            &[Frame, Track],
        )
    } else {
        (
            &[Frame, Node, Xy, Track],
            &[Frame, Node, Track],
            &[Track, Frame],
        )
    };
    let tracks = named(path, &tracks_ds, "tracks", d_tracks)?;
    let size = |a: Axis| tracks.size(a).unwrap_or(0);
    let (frames, n_tracks, nodes) = (size(Frame), size(Track), size(Node));
    if size(Xy) != 2 {
        return Err(input_err(
            path,
            format!(
                "dataset `tracks` has {} coordinates on its xy axis, expected 2 (x, y)",
                size(Xy)
            ),
        ));
    }
    let node_ds = dataset(&file, "node_names").ok_or_else(|| {
        input_err(
            path,
            "no dataset `node_names`; a SLEAP analysis file names its nodes",
        )
    })?;
    let joints =
        read_strings(&node_ds).map_err(|m| input_err(path, format!("dataset `node_names` {m}")))?;
    if joints.len() != nodes {
        return Err(input_err(
            path,
            format!(
                "dataset `node_names` has {} names but `tracks` has {nodes} nodes",
                joints.len()
            ),
        ));
    }
    // `track_names`: strings, or an empty array of any type (no tracks).
    let track_names: Vec<String> = match dataset(&file, "track_names") {
        Some(ds) if ds.shape().iter().product::<u64>() == 0 => Vec::new(),
        Some(ds) => {
            read_strings(&ds).map_err(|m| input_err(path, format!("dataset `track_names` {m}")))?
        }
        None => Vec::new(),
    };
    if !track_names.is_empty() && track_names.len() != n_tracks {
        return Err(input_err(
            path,
            format!(
                "dataset `track_names` has {} names but `tracks` has {n_tracks} tracks",
                track_names.len()
            ),
        ));
    }
    let optional = |name: &'static str, default: &[Axis]| -> Result<Option<Named>, ImportError> {
        let Some(ds) = dataset(&file, name) else {
            return Ok(None);
        };
        let a = named(path, &ds, name, default)?;
        for axis in default {
            let (have, expect) = (a.size(*axis).unwrap_or(0), size(*axis));
            if have != expect {
                return Err(input_err(
                    path,
                    format!(
                        "dataset `{}` has {have} on its {} axis but `tracks` has {expect}",
                        a.name,
                        axis.name()
                    ),
                ));
            }
        }
        Ok(Some(a))
    };
    let scores = optional("point_scores", d_scores)?;
    let occupancy = optional("track_occupancy", d_occ)?;

    let picked: Vec<usize> = match want {
        _ if n_tracks == 0 => {
            return Err(input_err(path, "dataset `tracks` has no tracks"));
        }
        Want::First => vec![0],
        Want::All => (0..n_tracks).collect(),
        Want::Named(w) if track_names.is_empty() => {
            return Err(input_err(
                path,
                format!(
                    "track `{w}` requested, but the file has no track names (one untracked \
                     instance); read it without naming one"
                ),
            ))
        }
        Want::Named(w) => vec![track_names.iter().position(|n| n == w).ok_or_else(|| {
            input_err(
                path,
                format!("no track `{w}`; the file has {}", name_list(&track_names)),
            )
        })?],
    };
    let mut out = Vec::with_capacity(picked.len());
    for t in picked {
        let mut kp = Keypoints2d::missing(joints.clone(), frames);
        for f in 0..frames {
            if let Some(o) = &occupancy {
                let v = o.at(&[(Frame, f), (Track, t)]);
                if v == 0.0 {
                    continue;
                }
            }
            for j in 0..nodes {
                let x = tracks.at(&[(Frame, f), (Track, t), (Node, j), (Xy, 0)]);
                let y = tracks.at(&[(Frame, f), (Track, t), (Node, j), (Xy, 1)]);
                if x.is_infinite() || y.is_infinite() {
                    return Err(input_err(
                        path,
                        format!(
                            "dataset `tracks`: frame {f}, node `{}`: x or y is infinite",
                            kp.joints[j]
                        ),
                    ));
                }
                let s = scores
                    .as_ref()
                    .map_or(f64::NAN, |s| s.at(&[(Frame, f), (Track, t), (Node, j)]));
                let s = if s.is_nan() { 1.0 } else { s.clamp(0.0, 1.0) };
                kp.set(f, j, x, y, s);
            }
        }
        out.push((track_names.get(t).cloned().unwrap_or_default(), kp));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    /// The values `tests/data/sleap/make_sleap_analysis.py` writes for (frame, node, track), as
    /// the reader should return them.
    fn expected(f: usize, j: usize, t: usize) -> [f32; 3] {
        let (ff, jf, tf) = (f as f64, j as f64, t as f64);
        let missing =
            (t == 1 && f == 2) || (t == 0 && f == 1 && j == 3) || (t == 1 && f == 3 && j == 1);
        if missing {
            return [f32::NAN, f32::NAN, 0.0];
        }
        let x = 100.0 + 10.0 * ff + jf + 50.0 * tf;
        let y = 200.0 + 5.0 * ff + 2.0 * jf + 0.25 * tf;
        // User-labelled (no score, frame 4 of track 0) and 1.03 (clamped): 1.
        let score = if (t == 0 && f == 4) || (t == 0 && f == 5 && j == 0) {
            1.0
        } else {
            0.5 + 0.1 * jf - 0.05 * tf
        };
        [x as f32, y as f32, score as f32]
    }

    fn check(kp: &Keypoints2d, t: usize) {
        assert_eq!(
            kp.joints,
            vec!["nose", "left_ear", "right_ear", "tail_base"]
        );
        assert_eq!(kp.data.shape(), &[6, 4, 3]);
        for f in 0..6 {
            for j in 0..4 {
                let got = [kp.data[[f, j, 0]], kp.data[[f, j, 1]], kp.data[[f, j, 2]]];
                assert_same(&got, &expected(f, j, t));
            }
        }
    }

    #[test]
    fn import_sleap_analysis_generated_layouts() {
        // Generated files in SLEAP's and sleap-io's layouts (tests/data/sleap/README.md): not
        // real SLEAP output.
        for file in ["two_mice.analysis.h5", "two_mice_standard.analysis.h5"] {
            let p = test_data(&format!("sleap/{file}"));
            check(&read_sleap_analysis(&p).unwrap(), 0);
            check(&read_sleap_analysis_track(&p, "mouse_a").unwrap(), 0);
            check(&read_sleap_analysis_track(&p, "mouse_b").unwrap(), 1);
            let all = read_sleap_analysis_all(&p).unwrap();
            assert_eq!(all.len(), 2);
            for (t, (name, kp)) in all.iter().enumerate() {
                assert_eq!(name, ["mouse_a", "mouse_b"][t]);
                check(kp, t);
            }
            let e = read_sleap_analysis_track(&p, "rat")
                .unwrap_err()
                .to_string();
            assert_eq!(
                e,
                format!(
                    "{}: no track `rat`; the file has `mouse_a`, `mouse_b`",
                    p.display()
                )
            );
        }
        // The generator's VERSION (make_sleap_analysis.py).
        let root = super::super::h5::open(&test_data("sleap/two_mice.analysis.h5"))
            .unwrap()
            .root_group()
            .unwrap()
            .attributes()
            .unwrap();
        assert_eq!(
            attr(&root, "ipet_fixture_version").and_then(attr_int),
            Some(1)
        );
        let p = test_data("sleap/untracked.analysis.h5");
        check(&read_sleap_analysis(&p).unwrap(), 0);
        let all = read_sleap_analysis_all(&p).unwrap();
        assert_eq!(all.len(), 1);
        assert_eq!(all[0].0, "", "no track names: one unnamed entry");
        let e = read_sleap_analysis_track(&p, "mouse_a")
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with(
                "the file has no track names (one untracked instance); read it without naming one"
            ),
            "{e}"
        );
    }

    #[test]
    fn import_sleap_errors_name_file_and_what_to_do() {
        let dlc = test_data("deeplabcut/vid1_camera-1DLC_resnet50_TESTNov4shuffle1_10filtered.h5");
        let e = read_sleap_analysis(&dlc).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: no dataset `tracks`; this is a DeepLabCut file; import it with --format dlc",
                dlc.display()
            )
        );
        let e = read_sleap_analysis(&test_data("deeplabcut/nothing.h5"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nothing.h5: cannot read: "), "{e}");
        assert!(!e.contains('\n'));
    }
}
