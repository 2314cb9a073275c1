//! Writing a synthetic dataset in the session layout (see `docs/FORMATS.md`).
//!
//! Sessions are generated in parallel (rayon). Each session is written into a hidden
//! temporary folder and renamed into place when complete, so an interrupted run never leaves a
//! half-written session. Memory is bounded: a session's arrays are dropped once written, and
//! cameras are observed and written one at a time per worker.

use crate::audio::{self, Speaker};
use crate::dog::{simulate_dog_with, DogTrack, Softness};
use crate::human::{animate_human, HumanParams, HumanTrack};
use crate::observe::{observe_camera, CameraStats, DetectorModel, Observation, MASK_SCALE};
use crate::plan::{draw_script, front_distance};
use crate::population::{dogs, humans, plan_sessions, Dog, Human, PlannedSession};
use crate::rig;
use crate::script::Script;
use crate::video;
use crate::SynthError;
use ipet_core::npz::NpzOut;
use ipet_core::session::{
    AudioInfo, Command, DatasetInfo, SessionEntry, SessionInfo, SessionPaths,
};
use ipet_core::skeleton::Skeleton;
use ipet_core::{Calibration, Camera};
use nalgebra::{Vector2, Vector3};
use ndarray::{Array1, Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Generator settings.
#[derive(Debug, Clone)]
pub struct SynthConfig {
    /// Dataset folder to write.
    pub out: PathBuf,
    /// Number of sessions.
    pub sessions: usize,
    /// Seconds per session.
    pub seconds: f64,
    /// Frames per second (the paper: 60).
    pub fps: f64,
    /// Master seed.
    pub seed: u64,
    /// Also write MP4s per camera and the glasses (needs ffmpeg).
    pub videos: bool,
    /// Detector error model.
    pub detector: DetectorModel,
    /// Audio signal-to-noise ratio (dB).
    pub snr_db: f64,
    /// Number of capture cameras (the paper: 12).
    pub cameras: usize,
    /// How non-rigid the dogs are (`synth::dog::soft`). Default: [`Softness::default`], real
    /// dogs' soft landmarks; [`Softness::rigid`] for a rigid tree.
    pub softness: Softness,
    /// Also write OpenPose BODY_25 JSON with this many bystanders and false detections
    /// (`openpose/<camera>_json/`, [`crate::crowd`]); `None`: no JSON.
    pub openpose: Option<usize>,
    /// Also write multi-animal DeepLabCut CSVs: the session dog, a second dog walking through
    /// and false detections under per-camera labels that swap (`deeplabcut/<camera>.csv`,
    /// [`crate::pack`]).
    pub dlc: bool,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            out: PathBuf::from("ipet-data"),
            sessions: 2,
            seconds: 10.0,
            fps: 60.0,
            seed: 0,
            videos: false,
            detector: DetectorModel::default(),
            snr_db: 20.0,
            cameras: 12,
            softness: Softness::default(),
            openpose: None,
            dlc: false,
        }
    }
}

/// What one generated session looked like.
#[derive(Debug, Clone)]
pub struct SessionSummary {
    pub id: String,
    pub dog: String,
    pub breed: String,
    pub human: String,
    pub category: &'static str,
    pub frames: usize,
    pub commands: usize,
    /// Per camera (name, stats).
    pub cameras: Vec<(String, CameraStats)>,
    /// Foot sliding (mean m/s, max m/frame).
    pub foot_slide: (f64, f64),
}

/// Dataset-level summary.
#[derive(Debug, Clone)]
pub struct DatasetSummary {
    pub out: PathBuf,
    pub sessions: Vec<SessionSummary>,
    pub seconds: f64,
}

impl DatasetSummary {
    /// Total frames.
    pub fn frames(&self) -> usize {
        self.sessions.iter().map(|s| s.frames).sum()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Everything simulated for one session, before observation.
#[derive(Debug)]
pub struct SimulatedSession {
    pub script: Script,
    pub dog: DogTrack,
    pub human: HumanTrack,
    pub calibration: Calibration,
    pub audio: Vec<f32>,
}

/// Simulate one session (script, dog, human, rig, audio) without writing anything, with the
/// default non-rigid dog.
pub fn simulate_session(
    plan: &PlannedSession,
    dog: &Dog,
    human: &Human,
    seconds: f64,
    fps: f64,
    snr_db: f64,
    cameras: usize,
) -> SimulatedSession {
    let soft = Softness::default();
    simulate_session_with(plan, dog, human, seconds, fps, snr_db, cameras, &soft)
}

/// [`simulate_session`] with the dog's non-rigidity `softness`.
#[allow(clippy::too_many_arguments)]
pub fn simulate_session_with(
    plan: &PlannedSession,
    dog: &Dog,
    human: &Human,
    seconds: f64,
    fps: f64,
    snr_db: f64,
    cameras: usize,
    softness: &Softness,
) -> SimulatedSession {
    let frames = (seconds * fps).round().max(1.0) as usize;
    let script = draw_script(plan.category, dog, human, fps, frames, plan.seed);
    let h0 = script.human_root(0.0);
    let mut rng = ChaCha8Rng::seed_from_u64(plan.seed ^ 0x57A7);
    let ang = h0.yaw + rng.random_range(-0.5..0.5);
    let start = h0.pos + Vector2::new(ang.cos(), ang.sin()) * (front_distance(dog) + 0.2);
    let start_yaw = (h0.pos - start).y.atan2((h0.pos - start).x);
    let dog_track = simulate_dog_with(&script, dog, start, start_yaw, plan.seed, softness);
    let params = HumanParams {
        height: human.info.height,
        gesture_speed: human.gesture_speed,
        amplitude: human.amplitude,
        handedness: human.handedness,
        seed: plan.seed ^ 0x4B4D,
    };
    let human_track = animate_human(&script, &params, Some(&dog_track.keypoints));
    let calibration = rig::rig_n(plan.seed, cameras);
    let speaker = Speaker {
        f0: human.info.voice_f0,
        rate: human.speech_rate,
        seed: plan.seed ^ 0xA0D1,
    };
    let audio = audio::synthesize(
        script.duration(),
        script.clap_time,
        &script.voice,
        &speaker,
        snr_db,
        plan.seed ^ 0xA1D0,
    );
    SimulatedSession {
        script,
        dog: dog_track,
        human: human_track,
        calibration,
        audio,
    }
}

/// Observe one camera.
pub fn observe(
    sim: &SimulatedSession,
    cam_index: usize,
    model: &DetectorModel,
    seed: u64,
) -> Observation {
    let cam = &sim.calibration.cameras[cam_index];
    let caps = |f: usize| sim.human.capsules(f);
    observe_camera(
        cam,
        &sim.dog.keypoints,
        &sim.human.joints,
        &sim.human.hands,
        &caps,
        model,
        seed ^ (cam_index as u64 + 1).wrapping_mul(0x9E37_79B9),
    )
}

fn bone_lengths(sk: &Skeleton, rest: &Array2<f32>) -> Array1<f32> {
    Array1::from_iter((0..sk.len()).map(|j| {
        if sk.parents[j].is_some() {
            let r = rest.row(j);
            (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt()
        } else {
            0.0
        }
    }))
}

/// Generate and write one session into `sessions/<id>`.
pub fn write_session(
    cfg: &SynthConfig,
    plan: &PlannedSession,
    dog: &Dog,
    human: &Human,
) -> Result<SessionSummary, SynthError> {
    write_session_with(cfg, plan, dog, human, &|| {})
}

/// Progress steps of one session ([`write_session_with`] calls `step` this many times): the
/// simulation, each camera's detections, the videos (when asked).
pub fn session_steps(cfg: &SynthConfig) -> u64 {
    1 + cfg.cameras as u64 + u64::from(cfg.videos)
}

/// [`write_session`] calling `step` after each of its [`session_steps`] parts.
pub fn write_session_with(
    cfg: &SynthConfig,
    plan: &PlannedSession,
    dog: &Dog,
    human: &Human,
    step: &(dyn Fn() + Sync),
) -> Result<SessionSummary, SynthError> {
    let sessions_dir = cfg.out.join("sessions");
    let final_dir = sessions_dir.join(&plan.id);
    let tmp_dir = sessions_dir.join(format!(".{}.partial", plan.id));
    if tmp_dir.exists() {
        std::fs::remove_dir_all(&tmp_dir).map_err(io_err(&tmp_dir))?;
    }
    std::fs::create_dir_all(&tmp_dir).map_err(io_err(&tmp_dir))?;
    let paths = SessionPaths::new(&tmp_dir);
    let sim = simulate_session_with(
        plan,
        dog,
        human,
        cfg.seconds,
        cfg.fps,
        cfg.snr_db,
        cfg.cameras,
        &cfg.softness,
    );
    let frames = sim.script.frames;
    step();

    sim.calibration.write(&paths.calibration())?;
    audio::write_wav(&paths.audio(), &sim.audio, audio::SAMPLE_RATE)?;

    // Ground truth.
    let dsk = Skeleton::dog();
    let mut g = NpzOut::new();
    g.add("keypoints", sim.dog.keypoints.clone())
        .add("rotations", sim.dog.rotations.clone())
        .add("root", sim.dog.root.clone())
        .add("rest_offsets", sim.dog.rest_offsets.clone())
        .add("bone_lengths", sim.dog.bone_lengths.clone())
        .add("bone_length_std", sim.dog.bone_length_std.clone())
        .add("behaviour", sim.dog.behaviour.clone())
        .add("command", sim.dog.command.clone())
        .add("contacts", sim.dog.contacts.clone())
        .add("speed", sim.dog.speed.clone());
    g.write(&paths.gt("dog.npz"))?;
    let bsk = Skeleton::body();
    let mut g = NpzOut::new();
    g.add("joints", sim.human.joints.clone())
        .add("keypoints", sim.human.joints.clone())
        .add("local_rotations", sim.human.local_rotations.clone())
        .add("root_translation", sim.human.root_translation.clone())
        .add("rest_offsets", sim.human.rest_offsets.clone())
        .add("bone_lengths", bone_lengths(&bsk, &sim.human.rest_offsets))
        .add("hands", sim.human.hands.clone())
        .add("hand_pose", sim.human.hand_pose.clone())
        .add("ego_position", sim.human.ego_position.clone())
        .add("ego_rvec", sim.human.ego_rvec.clone());
    g.write(&paths.gt("human.npz"))?;
    debug_assert_eq!(dsk.len(), 20);
    let second_dog = if cfg.dlc {
        let s = crate::pack::second_dog(sim.dog.keypoints.view(), cfg.fps, plan.seed);
        let mut g = NpzOut::new();
        g.add("keypoints", s.clone());
        g.write(&paths.gt("second_dog.npz"))?;
        Some(s)
    } else {
        None
    };

    // Observations, one camera at a time (bounded memory).
    let mut cams = Vec::new();
    for (ci, cam) in sim.calibration.cameras.iter().enumerate() {
        let obs = observe(&sim, ci, &cfg.detector, plan.seed);
        cams.push((cam.name.clone(), obs.stats()));
        let Observation {
            dog,
            body,
            hands,
            mask,
            dog_projected,
            dog_depth,
            dog_occluded,
            dog_error_kind,
        } = obs;
        if let Some(bystanders) = cfg.openpose {
            crate::crowd::write_openpose(
                &tmp_dir.join("openpose").join(format!("{}_json", cam.name)),
                cam,
                body.view(),
                sim.human.joints.view(),
                bystanders,
                cfg.fps,
                plan.seed,
            )?;
        }
        if let Some(second) = &second_dog {
            crate::pack::write_dlc_csv(
                &tmp_dir.join("deeplabcut").join(format!("{}.csv", cam.name)),
                cam,
                dog.view(),
                second.view(),
                cfg.fps,
                plan.seed,
            )?;
        }
        let mut k = NpzOut::new();
        k.add("dog", dog).add("body", body).add("hands", hands);
        k.write(&paths.keypoints2d(&cam.name))?;
        let mut m = NpzOut::new();
        ipet_core::mask_npz::add_packed(&mut m, &mask, MASK_SCALE as i32);
        m.write(&paths.mask(&cam.name))?;
        let mut o = NpzOut::new();
        o.add("dog_projected", dog_projected)
            .add("dog_depth", dog_depth)
            .add("dog_occluded", dog_occluded)
            .add("dog_error_kind", dog_error_kind);
        o.write(&paths.gt(&format!("observations/{}.npz", cam.name)))?;
        step();
    }

    if cfg.videos {
        write_videos(&paths, &sim, plan.seed)?;
        step();
    }

    let info = SessionInfo {
        id: plan.id.clone(),
        dog: dog.info.id.clone(),
        human: human.info.id.clone(),
        category: Some(plan.category),
        fps: cfg.fps,
        frames,
        cameras: sim
            .calibration
            .names()
            .iter()
            .map(|s| s.to_string())
            .collect(),
        caption: sim.script.caption.clone(),
        audio: Some(AudioInfo {
            file: "audio.wav".into(),
            sample_rate: audio::SAMPLE_RATE,
        }),
        commands: sim
            .script
            .commands
            .iter()
            .map(|c| Command {
                word: c.word.as_str().to_string(),
                start: round_ms(c.start),
                end: round_ms(c.end),
                modality: c.modality,
                complied: c.complied,
            })
            .collect(),
    };
    info.write(&paths.session_toml())?;
    let words = voice_toml(&sim.script);
    ipet_core::fsutil::write_string_atomic(&paths.gt("voice.toml"), &words)?;

    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(io_err(&final_dir))?;
    }
    std::fs::rename(&tmp_dir, &final_dir).map_err(io_err(&final_dir))?;
    Ok(SessionSummary {
        id: plan.id.clone(),
        dog: dog.info.id.clone(),
        breed: dog.info.breed.clone(),
        human: human.info.id.clone(),
        category: plan.category.as_str(),
        frames,
        commands: sim.script.commands.len(),
        cameras: cams,
        foot_slide: sim.dog.foot_slide(cfg.fps),
    })
}

fn round_ms(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// Every spoken word with exact boundaries (`gt/voice.toml`).
fn voice_toml(script: &Script) -> String {
    let mut s =
        String::from("# Every spoken word rendered into audio.wav, seconds from frame 0.\n");
    s.push_str(&format!("clap = {}\n\n", round_ms(script.clap_time)));
    for v in &script.voice {
        s.push_str(&format!(
            "[[word]]\nword = \"{}\"\nstart = {}\nend = {}\n\n",
            v.word.as_str(),
            round_ms(v.start),
            round_ms(v.end)
        ));
    }
    s
}

/// Raw (unsynchronised) recordings: each camera starts `start_offset` frames before session
/// frame 0 (the latest-starting camera exactly at frame 0) and stops `end_pad` frames after the
/// last session frame (the earliest-stopping exactly at it), so the common overlap is the
/// session. Frames carry a 16-bit barcode of the session frame index in the top rows. The
/// glasses video starts `ego_offset` seconds (not a whole frame) before session time 0.
fn write_videos(paths: &SessionPaths, sim: &SimulatedSession, seed: u64) -> Result<(), SynthError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x71DE);
    let fps = sim.script.fps;
    let fps_i = fps.round() as u32;
    let n = sim.calibration.len();
    let mut offsets: Vec<u64> = (0..n).map(|_| rng.random_range(0..45)).collect();
    let mut pads: Vec<u64> = (0..n).map(|_| rng.random_range(0..30)).collect();
    let latest = rng.random_range(0..n);
    offsets[latest] = 0;
    let first_stop = rng.random_range(0..n);
    pads[first_stop] = 0;
    // Session frame 0 on the synchronised clock.
    let base = (rng.random_range(8..18) as u64 * 3600 + rng.random_range(0..3600) as u64)
        * fps_i as u64
        + rng.random_range(0..fps_i) as u64;
    let ego_offset = rng.random_range(0.4..1.6_f64) + rng.random_range(0.0..1.0) / fps;
    let frames = sim.script.frames as u64;
    let (w, h) = (320u32, 180u32);
    let sr = audio::SAMPLE_RATE;
    let mut sync = String::from(
        "# Ground truth of the raw recordings in videos/.\n# Camera i's first recorded frame is session frame -start_offset.\n",
    );
    sync.push_str(&format!(
        "fps = {fps_i}\nsession_frames = {frames}\nsession_start_timecode = \"{}\"\n\n",
        video::timecode_from_frames(base, fps_i)
    ));
    for (ci, cam) in sim.calibration.cameras.iter().enumerate() {
        let off = offsets[ci];
        let total = off + frames + pads[ci];
        let tc = video::timecode_from_frames(base - off, fps_i);
        let audio_track = if ci == 0 {
            // The reference camera hears the room: the same sound, its own noise.
            let mut a = vec![0.0f32; ((total as f64 / fps) * sr as f64).round() as usize];
            let shift = (off as f64 / fps * sr as f64).round() as usize;
            let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0xCA01);
            for (i, s) in a.iter_mut().enumerate() {
                let src = i
                    .checked_sub(shift)
                    .and_then(|j| sim.audio.get(j))
                    .copied()
                    .unwrap_or(0.0);
                *s = 0.8 * src + 0.004 * (r.random::<f32>() - 0.5);
            }
            Some((a, sr))
        } else {
            None
        };
        let spec = video::VideoSpec {
            path: paths.video(&cam.name),
            width: w,
            height: h,
            fps_num: fps_i,
            fps_den: 1,
            timecode: tc.clone(),
            audio: audio_track,
        };
        let sx = w as f64 / cam.size[0] as f64;
        let sy = h as f64 / cam.size[1] as f64;
        let mut draw = |i: usize, buf: &mut [u8]| {
            let sf = i as i64 - off as i64;
            draw_frame(buf, w, h, sf, sim, cam, sx, sy);
        };
        video::write_video(&spec, total as usize, &mut draw)?;
        sync.push_str(&format!(
            "[[camera]]\nname = \"{}\"\nfile = \"videos/{}.mp4\"\nstart_offset = {off}\nframes = {total}\ntimecode = \"{tc}\"\n\n",
            cam.name, cam.name
        ));
    }
    // Glasses: starts ego_offset seconds before session time 0, carries the mic audio.
    let ego_frames = ((ego_offset + sim.script.duration()) * fps).floor() as usize;
    let shift = (ego_offset * sr as f64).round() as usize;
    let n_samples = ((ego_frames as f64 / fps) * sr as f64).round() as usize;
    let mut r = ChaCha8Rng::seed_from_u64(seed ^ 0xE60);
    let ego_audio: Vec<f32> = (0..n_samples)
        .map(|i| {
            let src = i
                .checked_sub(shift)
                .and_then(|j| sim.audio.get(j))
                .copied()
                .unwrap_or(0.0);
            src + 0.002 * (r.random::<f32>() - 0.5)
        })
        .collect();
    let (ew, eh) = (120u32, 160u32);
    let (esize, ek) = rig::ego_camera_intrinsics();
    let spec = video::VideoSpec {
        path: paths.video("glasses"),
        width: ew,
        height: eh,
        fps_num: fps_i,
        fps_den: 1,
        timecode: video::timecode_from_frames(0, fps_i),
        audio: Some((ego_audio, sr)),
    };
    let mut draw = |i: usize, buf: &mut [u8]| {
        let t = i as f64 / fps - ego_offset;
        let sf = (t * fps).round() as i64;
        let f = sf.clamp(0, frames as i64 - 1) as usize;
        let e = &sim.human;
        let cam = Camera::new(
            "glasses",
            esize,
            ek,
            [0.0; 5],
            Vector3::new(
                e.ego_rvec[[f, 0]] as f64,
                e.ego_rvec[[f, 1]] as f64,
                e.ego_rvec[[f, 2]] as f64,
            ),
            Vector3::zeros(),
        );
        let c = Vector3::new(
            e.ego_position[[f, 0]] as f64,
            e.ego_position[[f, 1]] as f64,
            e.ego_position[[f, 2]] as f64,
        );
        let t_vec = -(cam.rotation() * c);
        let cam = Camera::new("glasses", esize, ek, [0.0; 5], cam.rvec, t_vec);
        draw_frame(
            buf,
            ew,
            eh,
            sf,
            sim,
            &cam,
            ew as f64 / esize[0] as f64,
            eh as f64 / esize[1] as f64,
        );
    };
    video::write_video(&spec, ego_frames, &mut draw)?;
    sync.push_str(&format!(
        "[ego]\nfile = \"videos/glasses.mp4\"\n# session time 0 is at this time in the glasses recording (s)\noffset = {}\nframes = {ego_frames}\n",
        round_ms(ego_offset)
    ));
    ipet_core::fsutil::write_string_atomic(&paths.gt("sync.toml"), &sync)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn draw_frame(
    buf: &mut [u8],
    w: u32,
    h: u32,
    session_frame: i64,
    sim: &SimulatedSession,
    cam: &Camera,
    sx: f64,
    sy: f64,
) {
    let mut c = video::Canvas::new(buf, w, h);
    c.clear([40, 44, 52]);
    let frames = sim.script.frames as i64;
    if session_frame >= 0 && session_frame < frames {
        let f = session_frame as usize;
        let proj = |p: [f32; 3]| {
            cam.project(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .map(|q| (q.x * sx, q.y * sy))
        };
        let dsk = Skeleton::dog();
        let get = |a: &Array3<f32>, j: usize| [a[[f, j, 0]], a[[f, j, 1]], a[[f, j, 2]]];
        for (child, par) in dsk.bones() {
            if let (Some(a), Some(b)) = (
                proj(get(&sim.dog.keypoints, child)),
                proj(get(&sim.dog.keypoints, par)),
            ) {
                c.line(a.0, a.1, b.0, b.1, 1.5, [240, 170, 60]);
            }
        }
        let bsk = Skeleton::body();
        for (child, par) in bsk.bones() {
            if let (Some(a), Some(b)) = (
                proj(get(&sim.human.joints, child)),
                proj(get(&sim.human.joints, par)),
            ) {
                c.line(a.0, a.1, b.0, b.1, 2.0, [90, 160, 240]);
            }
        }
    }
    // Barcode of the session frame index (16 bits, two's complement for pre-roll) in the top
    // 8 rows: bit k occupies columns [k*w/16, (k+1)*w/16).
    let code = (session_frame as i32 as u32) & 0xFFFF;
    for k in 0..16u32 {
        let on = (code >> (15 - k)) & 1 == 1;
        let x0 = (k * w / 16) as f64;
        let x1 = ((k + 1) * w / 16) as f64;
        let col = if on { [255, 255, 255] } else { [0, 0, 0] };
        c.line(x0, 3.5, x1 - 1.0, 3.5, 8.0, col);
    }
}

/// Generate the whole dataset. `on_session` is called after each session (for progress).
pub fn generate_dataset(
    cfg: &SynthConfig,
    on_session: &(dyn Fn(&SessionSummary) + Sync),
) -> Result<DatasetSummary, SynthError> {
    generate_dataset_with(cfg, on_session, &|| {})
}

/// [`generate_dataset`] also calling `step` after every part of every session
/// ([`session_steps`] per session), for a progress bar that moves within sessions.
pub fn generate_dataset_with(
    cfg: &SynthConfig,
    on_session: &(dyn Fn(&SessionSummary) + Sync),
    step: &(dyn Fn() + Sync),
) -> Result<DatasetSummary, SynthError> {
    if !(cfg.seconds > 0.0 && cfg.seconds.is_finite()) {
        return Err(SynthError::Invalid(format!(
            "--seconds {} must be a positive number",
            cfg.seconds
        )));
    }
    if !(2..=64).contains(&cfg.cameras) {
        return Err(SynthError::Invalid(format!(
            "--cameras {} must be between 2 and 64",
            cfg.cameras
        )));
    }
    if cfg.sessions == 0 {
        return Err(SynthError::Invalid("--sessions must be at least 1".into()));
    }
    if cfg.videos && !video::ffmpeg_available() {
        return Err(SynthError::Tool(
            "ffmpeg not found: install it with `apt-get install ffmpeg` (Debian/Ubuntu) or `brew install ffmpeg`, or run without --videos".into(),
        ));
    }
    let t0 = Instant::now();
    std::fs::create_dir_all(cfg.out.join("sessions")).map_err(io_err(&cfg.out))?;
    let dogs = dogs(cfg.seed);
    let humans = humans(cfg.seed);
    let plan = plan_sessions(cfg.sessions, cfg.seed);
    let results: Vec<Result<SessionSummary, SynthError>> = plan
        .par_iter()
        .map(|p| {
            let r = write_session_with(cfg, p, &dogs[p.dog], &humans[p.human], step);
            if let Ok(s) = &r {
                on_session(s);
            }
            r
        })
        .collect();
    let mut sessions = Vec::with_capacity(results.len());
    for r in results {
        sessions.push(r?);
    }
    let info = DatasetInfo {
        name: "ipet-synthetic".into(),
        version: 1,
        seed: Some(cfg.seed),
        dogs: dogs.iter().map(|d| d.info.clone()).collect(),
        humans: humans.iter().map(|h| h.info.clone()).collect(),
        sessions: plan
            .iter()
            .map(|p| SessionEntry {
                id: p.id.clone(),
                dog: dogs[p.dog].info.id.clone(),
                human: humans[p.human].info.id.clone(),
                category: p.category,
                split: p.split.to_string(),
            })
            .collect(),
    };
    info.write(&cfg.out.join("dataset.toml"))?;
    Ok(DatasetSummary {
        out: cfg.out.clone(),
        sessions,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
