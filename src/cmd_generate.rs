//! `ipet generate`: dog motion from human motion (+ audio) through the model bundle, on ONNX
//! Runtime (`--backend ort`, default) or libtorch over the TorchScript files (`--backend tch`,
//! only in a build with the cargo feature `tch`).

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use indicatif::ProgressBar;
use ipet_core::session::SessionPaths;
use ipmg_infer::backend::Backend;
use ipmg_infer::human::HumanMotion;
use ipmg_infer::output::PostInfo;
use ipmg_infer::pipeline::{generate, GenerateOptions, Generation};
use ipmg_infer::sample::guided;
use ipmg_infer::{contact, dog_size, human, Manifest, OrtBackend, OrtOptions, SampleOptions};
use std::path::{Path, PathBuf};

/// Which runtime executes the bundle's models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendKind {
    /// ONNX Runtime over the `.onnx` files.
    Ort,
    /// libtorch over the TorchScript `.ts` files (build with `--features tch`).
    Tch,
}

#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// Model bundle folder (manifest.json + ONNX and TorchScript files from `ipmg export`).
    /// Default: $IPET_MODEL, else `models/ipmg-small` in the current folder, else the one in
    /// the ipet checkout this binary was built from (so it works from any folder).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Human motion: a session folder (gt/human.npz, or without it the capture: fit/body.npz +
    /// triangulated/hands.npz; audio.wav), a human .npz or a .bvh.
    #[arg(long)]
    pub human: PathBuf,
    /// Audio WAV (any rate, resampled); default: the session's audio.wav.
    #[arg(long)]
    pub audio: Option<PathBuf>,
    /// Frame rate of a human .npz without an `fps` array.
    #[arg(long, value_parser = crate::args::fps_f64)]
    pub fps: Option<f64>,
    /// Samples generated in one batch.
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
    /// Top-k sampling (1 = greedy).
    #[arg(long, default_value_t = 50)]
    pub top_k: usize,
    /// Sampling temperature.
    #[arg(long, default_value_t = 1.0, value_parser = crate::args::positive_f32)]
    pub temperature: f32,
    /// Classifier-free guidance weight: sample from l_u + w (l_c - l_u), amplifying what the
    /// human and the audio change in the GPT's prediction (1 = none; costs a second batch row
    /// per sample). Default: the bundle's (manifest `sampling.guidance`).
    #[arg(long, value_parser = crate::args::non_negative_f32)]
    pub guidance: Option<f32>,
    /// Seed: the same seed gives identical outputs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output npz (default <session>/generated/ipmg.npz for a session, else the input with the
    /// extension .dog.npz beside it: take.bvh -> take.dog.npz, human.npz -> human.dog.npz).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Target dog, whose bone lengths the generated dog takes: a dog npz (`gt/dog.npz`
    /// `bone_lengths`, `triangulated/dog.npz` `points`, `fit/dog.npz` `keypoints`). Default for
    /// a session: its own dog (gt, then triangulated, then fit); none: the model's dog size.
    #[arg(long)]
    pub dog: Option<PathBuf>,
    /// Leave generated dogs inside the human's body capsules as they are (default: push the
    /// dog out horizontally when it penetrates more often than the ground truth, or at all
    /// without one).
    #[arg(long)]
    pub no_push_out: bool,
    /// Also fit the built-in dog body model (smal-fit) to sample 0 and write it as binary glTF.
    #[arg(long)]
    pub glb: Option<PathBuf>,
    /// Recompute the whole prefix at every step instead of using the KV cache (slow; for checks).
    #[arg(long)]
    pub no_kv_cache: bool,
    /// Run on CUDA (ort: the CUDA execution provider, needs onnxruntime-gpu; tch: the first
    /// CUDA device libtorch sees).
    #[arg(long)]
    pub cuda: bool,
    /// Runtime: ort (ONNX Runtime, .onnx files) or tch (libtorch, .ts files; needs a build
    /// with `--features tch`).
    #[arg(long, value_enum, default_value_t = BackendKind::Ort)]
    pub backend: BackendKind,
}

/// The bundle `ipet generate` uses: `--model` as given, else the first bundle folder (one
/// with a manifest.json) of [`default_models`].
pub fn resolve_model(given: Option<&Path>) -> Result<PathBuf> {
    if let Some(p) = given {
        return Ok(p.to_path_buf());
    }
    let tried = default_models(std::env::var_os("IPET_MODEL").map(PathBuf::from));
    if let Some(p) = tried.iter().find(|p| p.join("manifest.json").is_file()) {
        return Ok(p.clone());
    }
    let list: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    bail!(
        "no model bundle found (looked in {}); pass --model <bundle folder> (ipmg export writes one) or set IPET_MODEL",
        list.join(", ")
    )
}

/// Where a bundle is looked for without `--model`: `$IPET_MODEL`, `./models/ipmg-small`, then
/// `models/ipmg-small` of the checkout the binary was built in (found from the executable,
/// `target/<profile>/ipet`, and from the build's manifest folder).
pub fn default_models(env: Option<PathBuf>) -> Vec<PathBuf> {
    const BUNDLE: &str = "models/ipmg-small";
    let mut out: Vec<PathBuf> = env.into_iter().collect();
    out.push(PathBuf::from(BUNDLE));
    if let Ok(exe) = std::env::current_exe() {
        if let Some(root) = exe.ancestors().nth(3) {
            out.push(root.join(BUNDLE));
        }
    }
    out.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(BUNDLE));
    out.dedup();
    out
}

pub fn run(a: GenerateArgs, quiet: bool, verbose: u8, threads: Option<usize>) -> Result<()> {
    let t_start = std::time::Instant::now();
    let mut phases = Phases::default();
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    // every sample is one row of the GPT's batch, with its own KV cache (2 x layers x tokens
    // x width floats: 9 MB with the paper-size model) and dog track
    const MAX_SAMPLES: usize = 256;
    if a.samples > MAX_SAMPLES {
        bail!(
            "--samples {}: at most {MAX_SAMPLES} per run (each sample is a row of the GPT batch with its own KV cache); run several times with other --seed values",
            a.samples
        );
    }
    if !(a.temperature > 0.0 && a.temperature.is_finite()) {
        bail!("--temperature {} must be a positive number", a.temperature);
    }
    if a.top_k == 0 {
        bail!("--top-k must be at least 1 (1 = greedy)");
    }
    let model = resolve_model(a.model.as_deref())?;
    if a.model.is_none() && !quiet {
        println!("model: {}", model.display());
    }
    let man = Manifest::read(&model)?;
    let opts = GenerateOptions {
        samples: a.samples,
        sample: SampleOptions {
            top_k: a.top_k,
            temperature: a.temperature,
            seed: a.seed,
            kv_cache: !a.no_kv_cache,
            guidance: a
                .guidance
                .unwrap_or(man.sampling.map_or(1.0, |s| s.guidance)),
        },
    };
    let threads = threads.unwrap_or(0);
    let ort_opts = OrtOptions {
        threads,
        cuda: a.cuda,
        step_rows: opts.samples * if guided(&opts.sample) { 2 } else { 1 },
    };
    // ONNX Runtime loads and the models open on other threads while the inputs are read; an
    // input error is reported first, as when the two ran one after the other
    let t0 = std::time::Instant::now();
    let (inputs, read_took, opened) = std::thread::scope(|sc| {
        let opener = (a.backend == BackendKind::Ort).then(|| {
            sc.spawn(|| {
                let t = std::time::Instant::now();
                (OrtBackend::open(&model, &man, ort_opts), t.elapsed())
            })
        });
        let t = std::time::Instant::now();
        let inputs = read_inputs(&a, &man, quiet);
        let read_took = t.elapsed();
        let opened = opener.map(|h| {
            h.join().unwrap_or_else(|_| {
                (
                    Err(ipmg_infer::GenError::Runtime(
                        "opening the models panicked".into(),
                    )),
                    Default::default(),
                )
            })
        });
        (inputs, read_took, opened)
    });
    let Inputs {
        motion,
        session,
        target,
        gt_dog,
        audio_path,
        audio,
    } = inputs?;
    // the two overlap: the phase is their wall time, the parts go to the -vv line
    phases.mark("read inputs + open models", t0);
    let bar = crate::progress::bar(quiet, 0, "generate {bar:30} window {pos}/{len} {elapsed}");
    let mut g = match (a.backend, opened) {
        (BackendKind::Ort, Some((b, took))) => {
            let mut b = b?;
            if verbose > 1 && !quiet {
                eprintln!(
                    "read inputs {:.3} s, open models {:.3} s (in parallel)",
                    read_took.as_secs_f64(),
                    took.as_secs_f64()
                );
            }
            let t = std::time::Instant::now();
            let g = run_on(&mut b, &man, &motion, audio.as_deref(), &opts, &bar)?;
            phases.mark("sample and decode", t);
            g
        }
        (BackendKind::Ort, None) => bail!("internal: the ONNX Runtime backend was not opened"),
        (BackendKind::Tch, _) => run_tch(
            &model,
            &man,
            &motion,
            audio.as_deref(),
            &opts,
            &bar,
            threads,
            a.cuda,
        )?,
    };
    bar.finish_and_clear();
    let t_post = std::time::Instant::now();
    let size_line = match &target {
        Some(t) => {
            let r = dog_size::rescale_generation(&mut g, &t.lengths);
            let th = t
                .withers_height
                .map(|h| format!(", withers {h:.3} m"))
                .unwrap_or_default();
            format!(
                "dog size: target {:.3} m of bones{th} from {} `{}`; generated {:.3} m, withers height {:.3} -> {:.3} m, bone-length error {:.1} -> {:.1} mm",
                r.target_size,
                t.source.display(),
                t.key,
                r.generated_size,
                r.withers_before,
                r.withers_after,
                1000.0 * r.bone_error_before,
                1000.0 * r.bone_error_after,
            )
        }
        None => format!(
            "dog size: no target dog (no --dog{}), keeping the model's dog size",
            if session.is_some() {
                " and no gt/, triangulated/ or fit/ dog.npz in the session"
            } else {
                ", and the input is not a session"
            }
        ),
    };
    let pen = contact::resolve(&mut g, &motion.joints, gt_dog.as_deref(), !a.no_push_out);
    let pct = |v: f64| format!("{:.1} %", 100.0 * v);
    let before = contact::PenetrationReport::mean(&pen.before);
    let after = contact::PenetrationReport::mean(&pen.after);
    let pen_line = format!(
        "penetration (frames with a dog keypoint inside the human's body capsules): ground truth {}, generated {}{}",
        pen.gt.map(pct).unwrap_or_else(|| "n/a (no gt/dog.npz)".into()),
        pct(before),
        if pen.pushed.iter().any(|p| *p) {
            format!(" -> {} after push-out (max shift {:.3} m)", pct(after), pen.max_shift)
        } else if a.no_push_out {
            " (--no-push-out)".to_string()
        } else {
            " (no push-out needed)".to_string()
        }
    );
    let out = match (&a.out, &session) {
        (Some(o), _) => o.clone(),
        (None, Some(s)) => SessionPaths::new(s).generated("ipmg"),
        (None, None) => a.human.with_extension("dog.npz"),
    };
    let post = PostInfo {
        target,
        penetration: Some(pen),
    };
    phases.mark("rescale and push-out", t_post);
    let t_write = std::time::Instant::now();
    ipmg_infer::output::write_npz_with(&out, &g, &post)?;
    phases.mark("write", t_write);
    if let Some(glb) = &a.glb {
        write_glb(glb, &g, quiet)?;
    }
    if !quiet {
        println!(
            "generated {} sample(s) x {} frames at {} fps ({} window(s), {} pet tokens each, audio: {}) in {:.2} s -> {}",
            g.samples,
            g.frames,
            fmt_fps(g.fps),
            g.windows,
            g.tokens.first().map(|t| t.len()).unwrap_or(0),
            audio_path.map(|p| p.display().to_string()).unwrap_or_else(|| "none".into()),
            t0.elapsed().as_secs_f64(),
            out.display()
        );
        println!("{size_line}");
        println!("{pen_line}");
        println!("{}", man.reaction_line());
    }
    if verbose > 0 && !quiet {
        eprintln!("{}", phases.line(t_start));
    }
    Ok(())
}

/// What `ipet generate` reads besides the bundle: the human motion (validated), the target
/// dog, the ground-truth dog and the audio.
struct Inputs {
    motion: HumanMotion,
    session: Option<PathBuf>,
    target: Option<dog_size::TargetDog>,
    gt_dog: Option<Vec<dog_size::DogFrame>>,
    audio_path: Option<PathBuf>,
    audio: Option<Vec<f32>>,
}

fn read_inputs(a: &GenerateArgs, man: &Manifest, quiet: bool) -> Result<Inputs> {
    let input = human::read_input(&a.human, a.fps)?;
    if !quiet {
        println!("{}", input.origin.line());
    }
    let mut motion = input.motion;
    let min_s = 1.0;
    let filled = human::validate(&mut motion, min_s)?;
    if filled > 0 && !quiet {
        eprintln!(
            "{}: {filled} frames with NaN joints were interpolated",
            motion.source.display()
        );
    }
    // the target dog and the ground truth first: a bad --dog fails before generating
    let target = match (&a.dog, &input.session) {
        (Some(p), _) => Some(dog_size::read_target(p)?),
        (None, Some(s)) => dog_size::session_target(s)
            .map(|p| dog_size::read_target(&p))
            .transpose()?,
        (None, None) => None,
    };
    let gt_dog = match input
        .session
        .as_ref()
        .map(|s| SessionPaths::new(s).gt("dog.npz"))
    {
        Some(p) if p.is_file() => Some(dog_size::read_keypoints(&p)?),
        _ => None,
    };
    let audio_path = a.audio.clone().or(input.session_audio.clone());
    let audio = match &audio_path {
        Some(p) => Some(ipmg_infer::audio::read_audio(p, man.audio.sample_rate)?),
        None => None,
    };
    Ok(Inputs {
        motion,
        session: input.session,
        target,
        gt_dog,
        audio_path,
        audio,
    })
}

/// Wall-clock seconds of each phase of one run, for `-v`.
#[derive(Debug, Default)]
struct Phases(Vec<(&'static str, f64)>);

impl Phases {
    fn mark(&mut self, name: &'static str, since: std::time::Instant) {
        self.0.push((name, since.elapsed().as_secs_f64()));
    }

    fn line(&self, start: std::time::Instant) -> String {
        let parts: Vec<String> = self.0.iter().map(|(n, s)| format!("{n} {s:.3}")).collect();
        format!(
            "timings (s): {}; total {:.3}",
            parts.join(", "),
            start.elapsed().as_secs_f64()
        )
    }
}

/// The generation on an opened backend, reporting windows on `bar`.
fn run_on<B: Backend>(
    b: &mut B,
    man: &Manifest,
    motion: &HumanMotion,
    audio: Option<&[f32]>,
    opts: &GenerateOptions,
    bar: &ProgressBar,
) -> Result<Generation> {
    Ok(generate(b, man, motion, audio, opts, |d, n| {
        bar.set_length(n as u64);
        bar.set_position(d as u64);
    })?)
}

#[cfg(feature = "tch")]
#[allow(clippy::too_many_arguments)]
fn run_tch(
    model: &Path,
    man: &Manifest,
    motion: &HumanMotion,
    audio: Option<&[f32]>,
    opts: &GenerateOptions,
    bar: &ProgressBar,
    threads: usize,
    cuda: bool,
) -> Result<Generation> {
    let mut b = ipmg_infer::TchBackend::open(model, man, ipmg_infer::TchOptions { threads, cuda })?;
    run_on(&mut b, man, motion, audio, opts, bar)
}

#[cfg(not(feature = "tch"))]
#[allow(clippy::too_many_arguments)]
fn run_tch(
    _model: &Path,
    _man: &Manifest,
    _motion: &HumanMotion,
    _audio: Option<&[f32]>,
    _opts: &GenerateOptions,
    _bar: &ProgressBar,
    _threads: usize,
    _cuda: bool,
) -> Result<Generation> {
    bail!(
        "--backend tch: this ipet was built without the libtorch backend; rebuild it with `LIBTORCH_USE_PYTORCH=1 PATH=$PWD/.venv/bin:$PATH cargo build --release --features tch` (torch 2.13.0 in .venv: `make setup-python`), or use --backend ort"
    )
}

/// Fits the built-in dog model to sample 0 and writes it as a skinned, animated glTF.
fn write_glb(path: &std::path::Path, g: &ipmg_infer::Generation, quiet: bool) -> Result<()> {
    let model = smal_fit::builtin::dog();
    let f = g.frames;
    let kp: Vec<f32> = g.keypoints[..f * 60].iter().map(|v| *v as f32).collect();
    let points = ndarray::Array3::from_shape_vec((f, 20, 3), kp)?;
    let weights = ndarray::Array2::<f32>::ones((f, 20));
    let res = smal_fit::fit::fit_keypoints(
        &model,
        points.view(),
        weights.view(),
        &smal_fit::fit::FitOptions::default(),
    )?;
    smal_fit::gltf::write_glb(path, &model, &res.betas, &res.poses, &res.trans, g.fps)?;
    if !quiet {
        let err: Vec<f64> = res
            .error
            .iter()
            .copied()
            .filter(|e| e.is_finite())
            .collect();
        let mean_mm = 1000.0 * err.iter().sum::<f64>() / err.len().max(1) as f64;
        println!(
            "fitted the dog body model to sample 0 (mean keypoint error {mean_mm:.1} mm over {} frames) -> {}",
            err.len(),
            path.display()
        );
    }
    Ok(())
}

/// A frame rate for people: `60` for 59.999988 (a BVH's Frame Time 0.0166667), else 3 decimals.
fn fmt_fps(f: f64) -> String {
    if (f - f.round()).abs() < 1e-3 {
        format!("{}", f.round())
    } else {
        format!("{f:.3}")
    }
}
