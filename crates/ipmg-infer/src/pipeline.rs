//! The whole generation: resample to the model rate, window, tokenise, sample, decode,
//! stitch overlapping windows, undo the canonicalisation, resample to the input rate.

use crate::audio::window_mel;
use crate::backend::{ArrF, ArrI, Backend};
use crate::error::{GenError, Result};
use crate::features::{along_heading, combine, split, window_inputs, WindowInputs};
use crate::human::{resample, HumanMotion};
use crate::manifest::{Manifest, Model};
use crate::sample::{generate_window, guided, sample_rngs, HumanTokens, SampleOptions};
use ipet_core::skeleton::dog;

/// Options of one generation run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerateOptions {
    /// Samples generated in one batch.
    pub samples: usize,
    /// Sampling parameters.
    pub sample: SampleOptions,
}

/// The planned windows on the model-rate timeline.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WindowPlan {
    /// Start frame of every window (model rate).
    pub starts: Vec<usize>,
    /// Frames per window.
    pub window: usize,
    /// Frames shared with the previous window (context).
    pub overlap_frames: usize,
    /// Translation tokens shared with the previous window.
    pub overlap_transl: usize,
    /// Pet tokens shared with the previous window.
    pub overlap_pet: usize,
}

/// One window when the motion fits, else windows overlapping by half their translation
/// tokens (rounded down; `overlap_frames = overlap_transl * window / transl_tokens`, a whole
/// number of pet tokens too, `stride = window - overlap_frames`), the last one reaching the end.
pub fn plan_windows(man: &Manifest, frames: usize) -> WindowPlan {
    let w = man.window;
    let overlap_transl = man.transl_tokens() / 2;
    let overlap_frames = overlap_transl * (w / man.transl_tokens());
    let overlap_pet = overlap_frames / (w / man.pet_tokens());
    let stride = w - overlap_frames;
    let mut starts = vec![0usize];
    while let Some(&s) = starts.last() {
        if s + w >= frames || stride == 0 {
            break;
        }
        starts.push(s + stride);
    }
    WindowPlan {
        starts,
        window: w,
        overlap_frames,
        overlap_transl,
        overlap_pet,
    }
}

/// Result of [`generate`].
#[derive(Debug, Clone, PartialEq)]
pub struct Generation {
    /// Output frame rate (= the input's).
    pub fps: f64,
    /// Samples N.
    pub samples: usize,
    /// Frames F (= the input's).
    pub frames: usize,
    /// Dog keypoints (N, F, 20, 3), world m, row-major.
    pub keypoints: Vec<f64>,
    /// Dog root (Withers) trajectory (N, F, 3), world m.
    pub translation: Vec<f64>,
    /// Pet codes (N, K) in time order: each window's own codes, context codes not repeated.
    pub tokens: Vec<Vec<i32>>,
    /// Translation codes (N, K), same order.
    pub translation_tokens: Vec<Vec<i32>>,
    /// Human prefix codes of the first window.
    pub first_window_human: HumanTokens,
    /// Windows generated.
    pub windows: usize,
}

/// Human codes of one window.
pub fn human_codes<B: Backend>(
    backend: &mut B,
    man: &Manifest,
    w: &WindowInputs,
) -> Result<HumanTokens> {
    let mut h = HumanTokens::default();
    let enc = |b: &mut B, m: Model, stream: &str, r: &ArrF, p: &ArrF| -> Result<Vec<i64>> {
        let c = b.encode(m, &[r, p])?;
        let n = man.stream_len(stream);
        if c.shape != [1, n] {
            return Err(GenError::infer(
                m.as_str(),
                format!("codes of shape {:?}, expected [1, {n}]", c.shape),
            ));
        }
        Ok(c.data)
    };
    for s in &man.tokens.prefix_streams {
        match s.as_str() {
            "hand_left" => {
                h.hand_left = enc(
                    backend,
                    Model::HandEncoder,
                    s,
                    &w.hand_rot[0],
                    &w.hand_pos[0],
                )?
            }
            "hand_right" => {
                h.hand_right = enc(
                    backend,
                    Model::HandEncoder,
                    s,
                    &w.hand_rot[1],
                    &w.hand_pos[1],
                )?
            }
            "hands" => {
                let (r, p) = (both_hands(&w.hand_rot), both_hands(&w.hand_pos));
                h.hands = enc(backend, Model::HandEncoder, s, &r, &p)?
            }
            _ => h.body = enc(backend, Model::BodyEncoder, s, &w.body_rot, &w.body_pos)?,
        }
    }
    Ok(h)
}

/// The two hands' (1, F, J, 3) arrays as one (1, F, 2, J, 3) array (left, then right, per
/// frame): the input of the 525 layout's `hand_encoder`.
fn both_hands(a: &[ArrF; 2]) -> ArrF {
    let f = a[0].shape[1];
    let row = a[0].data.len() / f.max(1);
    let mut data = Vec::with_capacity(2 * a[0].data.len());
    for t in 0..f {
        for h in a {
            data.extend_from_slice(&h.data[t * row..(t + 1) * row]);
        }
    }
    let mut shape = a[0].shape.clone();
    shape.insert(2, 2);
    ArrF { shape, data }
}

/// Per sample, the pet and translation codes of the previous window (context of the next).
type SampleCodes = (Vec<Vec<i64>>, Vec<Vec<i64>>);

/// Generates dog motion for `human` (any frame rate) with `audio` (mono samples at the
/// manifest's sample rate, time 0 = frame 0) or without (fed as silence, only for bundles
/// trained with audio dropout). `progress(done, total)` is called after each window.
pub fn generate<B: Backend>(
    backend: &mut B,
    man: &Manifest,
    human: &HumanMotion,
    audio: Option<&[f32]>,
    opts: &GenerateOptions,
    mut progress: impl FnMut(usize, usize),
) -> Result<Generation> {
    let n = opts.samples.max(1);
    if audio.is_none() && man.audio.enabled && man.audio.missing_audio != "silence" {
        return Err(GenError::Invalid(format!(
            "{}: no audio (no --audio and no session audio.wav), and this bundle was not trained with audio dropout; pass --audio FILE.wav",
            human.source.display()
        )));
    }
    let m = resample(human, man.fps);
    let f30 = m.joints.len();
    let plan = plan_windows(man, f30);
    let w = man.window;
    let (n_t, n_p) = (man.transl_tokens(), man.pet_tokens());
    let gen_len = n_t + n_p;
    let ov_frames = plan.overlap_frames;
    let mut rngs = sample_rngs(opts.sample.seed, n);
    let mut acc = vec![0.0f64; n * f30 * dog::COUNT * 3];
    let mut wsum = vec![0.0f64; f30];
    let mut prev_codes: Option<SampleCodes> = None;
    let mut tokens = vec![Vec::new(); n];
    let mut ttokens = vec![Vec::new(); n];
    let mut first_human = None;
    for (wi, &start) in plan.starts.iter().enumerate() {
        let win = window_inputs(&m, start, w);
        let c = win.canonical;
        let human_tokens = human_codes(backend, man, &win)?;
        let memory = if man.audio.enabled {
            let mel = window_mel(audio, &man.audio, man.fps, start, w);
            let rows = if guided(&opts.sample) { 2 * n } else { n };
            let mut data = Vec::with_capacity(rows * mel.data.len());
            for _ in 0..n {
                data.extend_from_slice(&mel.data);
            }
            // the null condition of guidance: silence (what audio dropout trained on)
            data.resize(rows * mel.data.len(), man.audio.silence_value as f32);
            Some(backend.audio(&ArrF {
                shape: vec![rows, mel.shape[1], mel.shape[2]],
                data,
            })?)
        } else {
            None
        };
        // context: the overlap with what is already generated, re-encoded in this window's
        // canonical frame (or the previous codes verbatim when the bundle lacks encoders)
        let forced: Vec<Vec<Option<i64>>> = if wi == 0 {
            Vec::new()
        } else if man.has_context_encoders() {
            let mut pet = vec![0.0f32; n * w * 60];
            let mut tr = vec![0.0f32; n * w * 2];
            for i in 0..n {
                for f in 0..ov_frames.min(f30 - start) {
                    let g = start + f;
                    let o = (i * f30 + g) * 60;
                    let dog: [[f64; 3]; 20] = std::array::from_fn(|j| {
                        let p = [0, 1, 2].map(|k| acc[o + j * 3 + k] / wsum[g].max(1e-12));
                        c.point(&p)
                    });
                    let pel = man.dog.transl_frame.reference([
                        f64::from(win.body_pos.data[f * 72]),
                        f64::from(win.body_pos.data[f * 72 + 1]),
                    ]);
                    let (p, t) = split(&dog, &pel);
                    pet[(i * w + f) * 60..(i * w + f + 1) * 60].copy_from_slice(&p);
                    tr[(i * w + f) * 2..(i * w + f + 1) * 2].copy_from_slice(&t);
                }
            }
            let pc = backend.encode(
                Model::PetEncoder,
                &[&ArrF {
                    shape: vec![n, w, 20, 3],
                    data: pet,
                }],
            )?;
            let tc = backend.encode(
                Model::TranslEncoder,
                &[&ArrF {
                    shape: vec![n, w, 2],
                    data: tr,
                }],
            )?;
            (0..n)
                .map(|i| {
                    let mut f = vec![None; gen_len];
                    for k in 0..plan.overlap_transl {
                        f[man.transl_step(k)] = tc.data.get(i * n_t + k).copied();
                    }
                    for j in 0..plan.overlap_pet {
                        f[man.pet_step(j)] = pc.data.get(i * n_p + j).copied();
                    }
                    f
                })
                .collect()
        } else {
            let (pt, pp) = prev_codes
                .as_ref()
                .ok_or_else(|| GenError::Invalid("no previous window".into()))?;
            (0..n)
                .map(|i| {
                    let mut f = vec![None; gen_len];
                    for k in 0..plan.overlap_transl {
                        f[man.transl_step(k)] = pt[i].get(n_t - plan.overlap_transl + k).copied();
                    }
                    for j in 0..plan.overlap_pet {
                        f[man.pet_step(j)] = pp[i].get(n_p - plan.overlap_pet + j).copied();
                    }
                    f
                })
                .collect()
        };
        let g = generate_window(
            backend,
            man,
            &human_tokens,
            memory.as_ref(),
            n,
            &forced,
            &opts.sample,
            &mut rngs,
        )?;
        if first_human.is_none() {
            first_human = Some(human_tokens.clone());
        }
        let (skip_t, skip_p) = if wi == 0 {
            (0, 0)
        } else {
            (plan.overlap_transl, plan.overlap_pet)
        };
        for i in 0..n {
            tokens[i].extend(g.pet[i][skip_p..].iter().map(|t| *t as i32));
            ttokens[i].extend(g.translation[i][skip_t..].iter().map(|t| *t as i32));
        }
        let tr = backend.decode(
            Model::TranslDecoder,
            &ArrI {
                shape: vec![n, n_t],
                data: g.translation.concat(),
            },
        )?;
        let pet = backend.decode(
            Model::PetDecoder,
            &ArrI {
                shape: vec![n, n_p],
                data: g.pet.concat(),
            },
        )?;
        if tr.shape != [n, w, 2] || pet.shape != [n, w, 20, 3] {
            return Err(GenError::infer(
                "decoders",
                format!(
                    "transl {:?} / pet {:?}, expected [{n}, {w}, 2] / [{n}, {w}, 20, 3]",
                    tr.shape, pet.shape
                ),
            ));
        }
        let mut tr = tr;
        if man.dog.transl_along_heading {
            let refs: Vec<[f64; 2]> = (0..w)
                .map(|f| {
                    let r = man.dog.transl_frame.reference([
                        f64::from(win.body_pos.data[f * 72]),
                        f64::from(win.body_pos.data[f * 72 + 1]),
                    ]);
                    [r[0], r[1]]
                })
                .collect();
            for i in 0..n {
                along_heading(
                    &pet.data[i * w * 60..(i + 1) * w * 60],
                    &mut tr.data[i * w * 2..(i + 1) * w * 2],
                    &refs,
                );
            }
        }
        let has_next = wi + 1 < plan.starts.len();
        for f in 0..win.valid {
            let gf = start + f;
            let mut wt = 1.0f64;
            if wi > 0 && f < ov_frames {
                wt = wt.min((f as f64 + 0.5) / ov_frames as f64);
            }
            if has_next && f + ov_frames >= w {
                wt = wt.min(((w - f) as f64 - 0.5) / ov_frames as f64);
            }
            wsum[gf] += wt;
            let pel = man.dog.transl_frame.reference([
                f64::from(win.body_pos.data[f * 72]),
                f64::from(win.body_pos.data[f * 72 + 1]),
            ]);
            for i in 0..n {
                let kp = combine(
                    &pet.data[(i * w + f) * 60..(i * w + f + 1) * 60],
                    &tr.data[(i * w + f) * 2..(i * w + f + 1) * 2],
                    &pel,
                );
                let o = (i * f30 + gf) * dog::COUNT * 3;
                for (j, q) in kp.iter().enumerate() {
                    let wq = c.world(q);
                    for k in 0..3 {
                        acc[o + j * 3 + k] += wt * wq[k];
                    }
                }
            }
        }
        prev_codes = Some((g.translation, g.pet));
        progress(wi + 1, plan.starts.len());
    }
    for i in 0..n {
        for (gf, ws) in wsum.iter().enumerate() {
            let o = (i * f30 + gf) * dog::COUNT * 3;
            for v in &mut acc[o..o + dog::COUNT * 3] {
                *v /= ws.max(1e-12);
            }
        }
    }
    // back to the input frame rate (linear in time)
    let fo = human.joints.len();
    let mut kp = vec![0.0f64; n * fo * dog::COUNT * 3];
    let mut root = vec![0.0f64; n * fo * 3];
    for i in 0..n {
        for fi in 0..fo {
            let x = fi as f64 * man.fps / human.fps;
            let a = (x.floor() as usize).min(f30 - 1);
            let b = (a + 1).min(f30 - 1);
            let t = (x - a as f64).clamp(0.0, 1.0);
            let (oa, ob, oo) = ((i * f30 + a) * 60, (i * f30 + b) * 60, (i * fo + fi) * 60);
            for k in 0..60 {
                kp[oo + k] = acc[oa + k] + t * (acc[ob + k] - acc[oa + k]);
            }
            for k in 0..3 {
                root[(i * fo + fi) * 3 + k] = kp[oo + dog::WITHERS * 3 + k];
            }
        }
    }
    Ok(Generation {
        fps: human.fps,
        samples: n,
        frames: fo,
        keypoints: kp,
        translation: root,
        tokens,
        translation_tokens: ttokens,
        first_window_human: first_human
            .ok_or_else(|| GenError::Invalid("no window generated".into()))?,
        windows: plan.starts.len(),
    })
}
