//! Several people (or animals) per frame: which detection in which camera is the same
//! subject, and the same subject over time (Pose2Sim's person association and EasyMocap's
//! cross-view matching, plus a 3D tracker).
//!
//! Input: per camera c and frame f a list of instances `d_{c,f,k}`, each `(J, 3)`:
//! `x, y` in pixels of the distorted image and a score in `[0, 1]` (0 = missing joint).
//!
//! **Across views (one frame).** For two detections `a` in camera `c1` and `b` in `c2`, every
//! joint valid in both is triangulated from the two rays (linear DLT on undistorted
//! normalised coordinates) and reprojected; the pair's cost is the median over joints of the
//! mean reprojection distance in the two views (pixels). Two views of one subject meet within
//! the detector's noise; two subjects miss by about their distance apart. A pair is kept when
//! its cost is below `rel_threshold` times the smaller of the two detections' bounding-box
//! diagonals (a fraction of the subject's size on screen, so the same rule holds at any
//! resolution and distance; default 0.1). A kept pair grows greedily: in every other camera the
//! detection whose keypoints lie closest (median pixel distance) to the pair's reprojection,
//! when closer than the same fraction of its own diagonal, joins; the group is triangulated
//! again from all its views. Groups are ranked by number of views, then cost, and taken
//! greedily so that each detection belongs to at most one subject of the frame.
//!
//! **Split detections.** A detector sometimes reports one person as two (upper and lower
//! body). A detection no subject took that shares at most two joints with the subject's
//! detection in that camera and reprojects onto the subject's 3D joints within the same
//! fraction of its size is a fragment of it ([`Subject::fragments`]); its joints fill the
//! ones the main detection lacks. On Pose2Sim's BalancingTrial (cam01 frame 37) the subject
//! comes back whole (7 + 10 joints) instead of as one of its pieces.
//!
//! **Over time.** Each frame's subjects (3D joints) extend the tracks: the cost between a
//! track and a subject is the median 3D distance of the joints both have (metres, the
//! calibration's unit); the pairs are linked cheapest first when the cost is below
//! `gate_m + max_speed_m_s * gap / fps` (gap: frames since the track was last seen). A track not
//! seen for `max_gap_s` seconds ends; an unlinked subject starts a track.
//!
//! **Which track.** [`Association::rank`] orders tracks by persistence (the number of
//! (frame, camera) detections they hold), [`Association::largest`] picks the largest 3D
//! extent (median bounding-box diagonal); [`Association::keypoints`] gives the per-camera 2D
//! keypoints of one track, missing where the track has no detection.

use crate::{ImportError, Keypoints2d};
use ipet_core::{Calibration, Camera};
use nalgebra::{Matrix3x4, Matrix4, Vector2, Vector3, Vector4};
use ndarray::Array2;
use rayon::prelude::*;

/// Every instance of every frame of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Instances2d {
    /// Joint names (one per row of each instance).
    pub joints: Vec<String>,
    /// Per frame, the instances in the file's order, each `(J, 3)`: `x, y` pixels and score
    /// (`x = y = NaN`, score 0 where missing).
    pub frames: Vec<Vec<Array2<f32>>>,
}

impl Instances2d {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// True when there are no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The most instances any frame has.
    pub fn max_per_frame(&self) -> usize {
        self.frames.iter().map(Vec::len).max().unwrap_or(0)
    }
}

/// Options of [`associate`]; the defaults are documented on each field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssocOptions {
    /// Largest reprojection cost of one subject seen from two cameras, as a fraction of its
    /// bounding-box diagonal on screen (default 0.1).
    pub rel_threshold: f64,
    /// Frame rate of the detections (frames per second).
    pub fps: f64,
    /// Fastest motion a tracked subject makes, m/s (default 10: a running dog).
    pub max_speed_m_s: f64,
    /// Distance gate at zero gap, metres (default 0.3: triangulation noise plus a frame's
    /// worth of limb motion).
    pub gate_m: f64,
    /// A track unseen this long ends, seconds (default 1).
    pub max_gap_s: f64,
}

impl Default for AssocOptions {
    fn default() -> Self {
        AssocOptions {
            rel_threshold: 0.1,
            fps: 30.0,
            max_speed_m_s: 10.0,
            gate_m: 0.3,
            max_gap_s: 1.0,
        }
    }
}

/// One subject in one frame: which instance of each camera it is, and its 3D joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Subject {
    /// Per camera, the instance index (in that camera's list of the frame) or `None`.
    pub views: Vec<Option<usize>>,
    /// Per joint, the triangulated point (calibration units) where two views saw it.
    pub joints: Vec<Option<Vector3<f64>>>,
    /// Median reprojection distance over the views and joints, pixels.
    pub reproj_px: f64,
    /// Per camera, further detections of the same frame that are pieces of this subject (a
    /// detector that split one person into an upper and a lower body): their joints fill the
    /// ones the main detection (`views`) lacks.
    pub fragments: Vec<Vec<usize>>,
}

impl Subject {
    /// Number of cameras that see the subject.
    pub fn n_views(&self) -> usize {
        self.views.iter().filter(|v| v.is_some()).count()
    }
}

/// One subject over time.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// `(frame, subject)` in frame order.
    pub frames: Vec<(usize, Subject)>,
}

impl Track {
    /// (frame, camera) detections the track holds.
    pub fn detections(&self) -> usize {
        self.frames.iter().map(|(_, s)| s.n_views()).sum()
    }

    /// Median bounding-box diagonal of the 3D joints (calibration units).
    pub fn size(&self) -> f64 {
        let mut d: Vec<f64> = self
            .frames
            .iter()
            .filter_map(|(_, s)| diag3(&s.joints))
            .collect();
        median(&mut d).unwrap_or(0.0)
    }

    /// Median of the frames' reprojection costs, pixels.
    pub fn reproj_px(&self) -> f64 {
        let mut d: Vec<f64> = self.frames.iter().map(|(_, s)| s.reproj_px).collect();
        median(&mut d).unwrap_or(f64::NAN)
    }
}

/// The tracks of a clip.
#[derive(Debug, Clone, PartialEq)]
pub struct Association {
    /// Tracks, most persistent first ([`Track::detections`], ties: earlier start).
    pub tracks: Vec<Track>,
    /// Frames of the clip.
    pub frames: usize,
    /// Cameras.
    pub cameras: usize,
}

impl Association {
    /// Index of the track with the largest 3D extent, if any.
    pub fn largest(&self) -> Option<usize> {
        (0..self.tracks.len()).max_by(|&a, &b| {
            self.tracks[a]
                .size()
                .total_cmp(&self.tracks[b].size())
                .then(b.cmp(&a))
        })
    }

    /// Per camera, the 2D keypoints of track `t` (missing where it has no detection).
    pub fn keypoints(&self, t: usize, inputs: &[Instances2d]) -> Vec<Keypoints2d> {
        let mut out: Vec<Keypoints2d> = inputs
            .iter()
            .map(|i| Keypoints2d::missing(i.joints.clone(), self.frames))
            .collect();
        let Some(track) = self.tracks.get(t) else {
            return out;
        };
        for (f, s) in &track.frames {
            for (c, v) in s.views.iter().enumerate() {
                let Some(k) = v else { continue };
                let Some(inst) = inputs.get(c).and_then(|i| i.frames.get(*f)?.get(*k)) else {
                    continue;
                };
                for (j, r) in inst.rows().into_iter().enumerate() {
                    out[c].set(*f, j, f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                }
                // split detections: a fragment's joints where the main detection has none
                for &k2 in s.fragments.get(c).into_iter().flatten() {
                    let Some(frag) = inputs.get(c).and_then(|i| i.frames.get(*f)?.get(k2)) else {
                        continue;
                    };
                    for (j, r) in frag.rows().into_iter().enumerate() {
                        let main_missing =
                            inst.get((j, 2)).is_none_or(|&sc| sc.is_nan() || sc <= 0.0);
                        if main_missing && r[2] > 0.0 {
                            out[c].set(*f, j, f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
                        }
                    }
                }
            }
        }
        out
    }
}

/// Associate the instances of every camera (`inputs[c]`, cameras in the calibration's order)
/// across views and time. Errors: camera and input counts or joint counts that differ.
pub fn associate(
    calib: &Calibration,
    inputs: &[Instances2d],
    opts: &AssocOptions,
) -> Result<Association, ImportError> {
    if inputs.len() != calib.cameras.len() {
        return Err(ImportError::Invalid(format!(
            "association: {} cameras of keypoints, the calibration has {}",
            inputs.len(),
            calib.cameras.len()
        )));
    }
    if !(opts.rel_threshold > 0.0 && opts.rel_threshold.is_finite() && opts.fps > 0.0) {
        return Err(ImportError::Invalid(format!(
            "association: the threshold ({}) and the frame rate ({}) must be positive",
            opts.rel_threshold, opts.fps
        )));
    }
    let j = inputs.first().map_or(0, |i| i.joints.len());
    if inputs.iter().any(|i| i.joints.len() != j) {
        return Err(ImportError::Invalid(
            "association: the cameras' keypoints have different joint counts".into(),
        ));
    }
    let frames = inputs.iter().map(Instances2d::len).max().unwrap_or(0);
    let views = Views::new(calib);
    let per_frame: Vec<Vec<Subject>> = (0..frames)
        .into_par_iter()
        .map(|f| {
            let dets: Vec<&[Array2<f32>]> = inputs
                .iter()
                .map(|i| i.frames.get(f).map_or(&[][..], Vec::as_slice))
                .collect();
            frame_subjects(&views, &dets, j, opts.rel_threshold)
        })
        .collect();
    let tracks = track(per_frame, opts);
    Ok(Association {
        tracks,
        frames,
        cameras: inputs.len(),
    })
}

/// Cameras with their projection matrices in normalised coordinates.
struct Views<'a> {
    cams: &'a [Camera],
    p: Vec<Matrix3x4<f64>>,
}

impl<'a> Views<'a> {
    fn new(calib: &'a Calibration) -> Self {
        let p = calib
            .cameras
            .iter()
            .map(|c| {
                let mut rt = Matrix3x4::zeros();
                rt.fixed_view_mut::<3, 3>(0, 0).copy_from(c.rotation());
                rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&c.tvec);
                rt
            })
            .collect();
        Views {
            cams: &calib.cameras,
            p,
        }
    }
}

/// A detection prepared for matching: pixels, undistorted rays, bounding-box diagonal.
struct Det {
    px: Vec<Option<Vector2<f64>>>,
    ray: Vec<Option<Vector2<f64>>>,
    diag: f64,
}

fn prepare(cam: &Camera, d: &Array2<f32>) -> Option<Det> {
    let mut px = Vec::with_capacity(d.nrows());
    let mut ray = Vec::with_capacity(d.nrows());
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    let mut n = 0;
    for r in d.rows() {
        let p = Vector2::new(f64::from(r[0]), f64::from(r[1]));
        if r[2] > 0.0 && p.x.is_finite() && p.y.is_finite() {
            let u = cam.undistort_pixel(p);
            px.push(u.map(|_| p));
            ray.push(u);
            if u.is_some() {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
                n += 1;
            }
        } else {
            px.push(None);
            ray.push(None);
        }
    }
    (n >= 3).then(|| Det {
        px,
        ray,
        diag: (hi - lo).norm().max(1.0),
    })
}

/// DLT of one joint from (camera, normalised ray) pairs.
fn triangulate(p: &[Matrix3x4<f64>], obs: &[(usize, Vector2<f64>)]) -> Option<Vector3<f64>> {
    let mut ata = Matrix4::<f64>::zeros();
    for (c, r) in obs {
        let m = &p[*c];
        let a1: Vector4<f64> = (m.row(0) * 1.0 - m.row(2) * r.x).transpose();
        let a2: Vector4<f64> = (m.row(1) * 1.0 - m.row(2) * r.y).transpose();
        ata += a1 * a1.transpose() + a2 * a2.transpose();
    }
    let e = ata.symmetric_eigen();
    let (i, _) = e
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = e.eigenvectors.column(i);
    if v[3].abs() < 1e-12 {
        return None;
    }
    let x = Vector3::new(v[0] / v[3], v[1] / v[3], v[2] / v[3]);
    x.iter().all(|c| c.is_finite()).then_some(x)
}

/// Triangulate every joint of a group of (camera, detection) and return the joints and the
/// median reprojection distance (pixels) over views and joints; `None` when fewer than 3
/// joints are seen twice or a point lies behind a camera.
fn solve(
    views: &Views,
    dets: &[Vec<Option<Det>>],
    group: &[(usize, usize)],
    j: usize,
) -> Option<(Vec<Option<Vector3<f64>>>, f64)> {
    let mut joints = vec![None; j];
    let mut errs = Vec::new();
    let mut n = 0;
    for (jj, slot) in joints.iter_mut().enumerate() {
        let obs: Vec<(usize, Vector2<f64>)> = group
            .iter()
            .filter_map(|&(c, k)| Some((c, dets[c][k].as_ref()?.ray[jj]?)))
            .collect();
        if obs.len() < 2 {
            continue;
        }
        let x = triangulate(&views.p, &obs)?;
        for &(c, k) in group {
            let Some(p) = dets[c][k].as_ref().and_then(|d| d.px[jj]) else {
                continue;
            };
            errs.push((views.cams[c].project(&x)? - p).norm());
        }
        *slot = Some(x);
        n += 1;
    }
    if n < 3 {
        return None;
    }
    Some((joints, median(&mut errs)?))
}

/// Median pixel distance between a detection's keypoints and the projection of 3D joints.
fn distance(cam: &Camera, d: &Det, joints: &[Option<Vector3<f64>>]) -> Option<f64> {
    let mut e: Vec<f64> = joints
        .iter()
        .zip(&d.px)
        .filter_map(|(x, p)| Some((cam.project(x.as_ref()?)? - (*p)?).norm()))
        .collect();
    if e.len() < 3 {
        return None;
    }
    median(&mut e)
}

/// A candidate subject: its (camera, detection) pairs, 3D joints and cost (px).
type Group = (Vec<(usize, usize)>, Vec<Option<Vector3<f64>>>, f64);

/// The subjects of one frame: pairs, grown over the other views, taken greedily.
fn frame_subjects(views: &Views, raw: &[&[Array2<f32>]], j: usize, rel: f64) -> Vec<Subject> {
    let dets: Vec<Vec<Option<Det>>> = raw
        .iter()
        .zip(views.cams)
        .map(|(ds, cam)| ds.iter().map(|d| prepare(cam, d)).collect())
        .collect();
    let nc = dets.len();
    let mut groups: Vec<Group> = Vec::new();
    for c1 in 0..nc {
        for c2 in c1 + 1..nc {
            for (a, da) in dets[c1].iter().enumerate() {
                let Some(da) = da else { continue };
                for (b, db) in dets[c2].iter().enumerate() {
                    let Some(db) = db else { continue };
                    let mut group = vec![(c1, a), (c2, b)];
                    let Some((joints, cost)) = solve(views, &dets, &group, j) else {
                        continue;
                    };
                    if cost > rel * da.diag.min(db.diag) {
                        continue;
                    }
                    // grow over the other cameras
                    for (c, dc) in dets.iter().enumerate() {
                        if c == c1 || c == c2 {
                            continue;
                        }
                        let best = dc
                            .iter()
                            .enumerate()
                            .filter_map(|(k, d)| {
                                let d = d.as_ref()?;
                                let e = distance(&views.cams[c], d, &joints)?;
                                (e < rel * d.diag).then_some((k, e / d.diag))
                            })
                            .min_by(|x, y| x.1.total_cmp(&y.1));
                        if let Some((k, _)) = best {
                            group.push((c, k));
                        }
                    }
                    let solved = if group.len() > 2 {
                        solve(views, &dets, &group, j)
                    } else {
                        Some((joints, cost))
                    };
                    if let Some((joints, cost)) = solved {
                        group.sort_unstable();
                        groups.push((group, joints, cost));
                    }
                }
            }
        }
    }
    groups.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(a.2.total_cmp(&b.2)));
    let mut used: Vec<Vec<bool>> = dets.iter().map(|d| vec![false; d.len()]).collect();
    let mut out = Vec::new();
    for (group, joints, cost) in groups {
        if group.iter().any(|&(c, k)| used[c][k]) {
            continue;
        }
        let mut v = vec![None; nc];
        for &(c, k) in &group {
            used[c][k] = true;
            v[c] = Some(k);
        }
        out.push(Subject {
            views: v,
            joints,
            reproj_px: cost,
            fragments: vec![Vec::new(); nc],
        });
    }
    // Split detections: a detection no subject took whose joints are (nearly) all ones the
    // subject's detection in that camera lacks, and which reprojects onto the subject's 3D
    // joints like a view of it, is a piece of the subject.
    for sub in &mut out {
        for c in 0..nc {
            let Some(k) = sub.views[c] else { continue };
            let Some(main) = dets[c].get(k).and_then(Option::as_ref) else {
                continue;
            };
            for (k2, d2) in dets[c].iter().enumerate() {
                let Some(d2) = d2 else { continue };
                if used[c][k2] {
                    continue;
                }
                let overlap = main
                    .px
                    .iter()
                    .zip(&d2.px)
                    .filter(|(a, b)| a.is_some() && b.is_some())
                    .count();
                if overlap > MAX_FRAGMENT_OVERLAP {
                    continue;
                }
                let Some(e) = distance(&views.cams[c], d2, &sub.joints) else {
                    continue;
                };
                if e < rel * main.diag.max(d2.diag) {
                    used[c][k2] = true;
                    sub.fragments[c].push(k2);
                }
            }
        }
    }
    out
}

/// Joints a fragment may share with the detection it completes (the neck or hips of an
/// upper / lower body split).
const MAX_FRAGMENT_OVERLAP: usize = 2;

/// Link the frames' subjects into tracks (greedy, cheapest first, gated by speed).
fn track(per_frame: Vec<Vec<Subject>>, o: &AssocOptions) -> Vec<Track> {
    struct Live {
        track: Track,
        last: usize,
    }
    let max_gap = (o.max_gap_s * o.fps).ceil().max(1.0) as usize;
    let mut live: Vec<Live> = Vec::new();
    let mut done: Vec<Track> = Vec::new();
    for (f, subjects) in per_frame.into_iter().enumerate() {
        // retire the tracks unseen for too long
        let (keep, old): (Vec<Live>, Vec<Live>) =
            live.into_iter().partition(|l| f - l.last <= max_gap);
        done.extend(old.into_iter().map(|l| l.track));
        live = keep;
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ti, l) in live.iter().enumerate() {
            let last = &l.track.frames.last().map(|(_, s)| &s.joints);
            let Some(last) = last else { continue };
            let gap = (f - l.last) as f64 / o.fps;
            let gate = o.gate_m + o.max_speed_m_s * gap;
            for (si, s) in subjects.iter().enumerate() {
                let mut d: Vec<f64> = last
                    .iter()
                    .zip(&s.joints)
                    .filter_map(|(a, b)| Some((a.as_ref()? - b.as_ref()?).norm()))
                    .collect();
                if let Some(m) = median(&mut d) {
                    if m < gate {
                        pairs.push((m, ti, si));
                    }
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut t_used = vec![false; live.len()];
        let mut s_slot: Vec<Option<usize>> = vec![None; subjects.len()];
        for (_, ti, si) in pairs {
            if !t_used[ti] && s_slot[si].is_none() {
                t_used[ti] = true;
                s_slot[si] = Some(ti);
            }
        }
        for (s, slot) in subjects.into_iter().zip(s_slot) {
            match slot {
                Some(ti) => {
                    live[ti].track.frames.push((f, s));
                    live[ti].last = f;
                }
                None => live.push(Live {
                    track: Track {
                        frames: vec![(f, s)],
                    },
                    last: f,
                }),
            }
        }
    }
    done.extend(live.into_iter().map(|l| l.track));
    done.sort_by(|a, b| {
        b.detections()
            .cmp(&a.detections())
            .then(a.frames[0].0.cmp(&b.frames[0].0))
    });
    done
}

fn diag3(joints: &[Option<Vector3<f64>>]) -> Option<f64> {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    let mut n = 0;
    for x in joints.iter().flatten() {
        lo = lo.inf(x);
        hi = hi.sup(x);
        n += 1;
    }
    (n >= 2).then(|| (hi - lo).norm())
}

use ipet_core::stats::median;

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn ring(n: usize) -> Calibration {
        let cams = (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                Camera::look_at(
                    format!("cam{i}"),
                    [1280, 720],
                    nalgebra::Matrix3::new(900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0),
                    [0.0; 5],
                    Vector3::new(4.0 * a.cos(), 4.0 * a.sin(), 1.5),
                    Vector3::new(0.0, 0.0, 1.0),
                    Vector3::new(0.0, 0.0, 1.0),
                )
            })
            .collect();
        Calibration {
            cameras: cams,
            metadata: toml::Table::new(),
        }
    }

    /// A stick figure of `j` points around `centre` (height 1.7 m).
    fn body(centre: Vector3<f64>, j: usize) -> Vec<Vector3<f64>> {
        (0..j)
            .map(|k| {
                let t = k as f64 / j as f64;
                centre
                    + Vector3::new(
                        0.25 * (t * 17.0).sin(),
                        0.2 * (t * 11.0).cos(),
                        1.7 * t - 0.85,
                    )
            })
            .collect()
    }

    fn detect(cam: &Camera, pts: &[Vector3<f64>], noise: f64, seed: u64) -> Array2<f32> {
        let mut a = Array2::from_elem((pts.len(), 3), f32::NAN);
        for (k, x) in pts.iter().enumerate() {
            let p = cam.project(x).unwrap();
            let h = ((seed * 31 + k as u64 * 17) % 97) as f64 / 97.0 - 0.5;
            a[[k, 0]] = (p.x + noise * h) as f32;
            a[[k, 1]] = (p.y - noise * h) as f32;
            a[[k, 2]] = 0.8;
        }
        a
    }

    /// Two people walking past each other, the detection order shuffled per camera and frame,
    /// and a false detection in one camera: each person is one track and never switches.
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn two_people_keep_their_identity() {
        let calib = ring(4);
        let j = 17;
        let frames = 60;
        let mut inputs: Vec<Instances2d> = (0..4)
            .map(|_| Instances2d {
                joints: (0..j).map(|k| format!("j{k}")).collect(),
                frames: vec![Vec::new(); frames],
            })
            .collect();
        let mut truth = vec![vec![vec![0usize; 0]; frames]; 4];
        for f in 0..frames {
            let t = f as f64 / 30.0;
            let a = Vector3::new(-1.0 + 1.0 * t, 0.3, 1.0);
            let b = Vector3::new(1.0 - 1.0 * t, -0.3, 1.0);
            for (c, cam) in calib.cameras.iter().enumerate() {
                let mut dets = vec![
                    (0, detect(cam, &body(a, j), 3.0, f as u64)),
                    (1, detect(cam, &body(b, j), 3.0, f as u64 + 7)),
                ];
                if c == 2 && f % 3 == 0 {
                    // a false detection (a poster on the wall)
                    let mut fake = Array2::zeros((j, 3));
                    for k in 0..j {
                        fake[[k, 0]] = 100.0 + 5.0 * k as f32;
                        fake[[k, 1]] = 100.0 + 9.0 * k as f32;
                        fake[[k, 2]] = 0.5;
                    }
                    dets.push((2, fake));
                }
                if (f + c) % 2 == 1 {
                    dets.reverse();
                }
                truth[c][f] = dets.iter().map(|d| d.0).collect();
                inputs[c].frames[f] = dets.into_iter().map(|d| d.1).collect();
            }
        }
        let a = associate(&calib, &inputs, &AssocOptions::default()).unwrap();
        assert_eq!(a.tracks.len(), 2, "tracks: {}", a.tracks.len());
        for tr in &a.tracks {
            assert_eq!(tr.frames.len(), frames);
            // one identity all along
            let ids: std::collections::BTreeSet<usize> = tr
                .frames
                .iter()
                .flat_map(|(f, s)| {
                    let truth = &truth;
                    s.views
                        .iter()
                        .enumerate()
                        .filter_map(move |(c, k)| Some(truth[c][*f][(*k)?]))
                })
                .collect();
            assert_eq!(ids.len(), 1, "a track mixes subjects {ids:?}");
            assert!(!ids.contains(&2), "the false detection joined a track");
            assert_eq!(tr.detections(), frames * 4);
            assert!(tr.reproj_px() < 3.0, "{}", tr.reproj_px());
        }
        let kp = a.keypoints(0, &inputs);
        assert_eq!(kp.len(), 4);
        assert_eq!(kp[0].frames(), frames);
        assert!(kp[0].data.iter().all(|v| !v.is_nan()));
    }

    #[test]
    fn mismatched_inputs_are_refused() {
        let calib = ring(3);
        let one = Instances2d {
            joints: vec!["a".into()],
            frames: vec![],
        };
        let e = associate(&calib, &[one.clone(), one], &AssocOptions::default()).unwrap_err();
        assert!(e.to_string().contains("2 cameras"), "{e}");
    }
}
