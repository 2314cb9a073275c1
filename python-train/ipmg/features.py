"""Feature extraction shared by training, sampling and the Rust `ipet generate` (paper §6.1).

Everything here is specified exactly so that `crates/ipmg-infer` can re-implement it; the
constants are written into the bundle's ``manifest.json`` (docs/FORMATS.md, "Model bundle").

- Frame rate: motion is resampled to :data:`FPS` = 30 (integer ratios take every k-th frame,
  other ratios interpolate linearly in time, axis-angle included).
- Canonical frame of a window: subtract the human pelvis ground point ``(x, y, 0)`` of the
  window's first frame and rotate about z so the human's initial facing direction is +x.
  Facing: ``left = (J[left_hip] - J[right_hip]) + (J[left_shoulder] - J[right_shoulder])``
  projected on the floor, ``forward = left x z = (left_y, -left_x)``.
- Streams (canonical frame): human body local rotations (axis-angle, SMPL order; row 0 is
  ignored by the models) and joint positions; hand finger local rotations (2, 15, 3) and hand
  keypoints (2, 21, 3); the pet-human translation ``withers_xy - pelvis_xy`` (T, 2); the dog pose
  ``keypoints - (withers_x, withers_y, 0)`` (T, 20, 3).
- Tokenizer features (:data:`FEATURES_VERSION` 2, computed inside the exported encoder graphs
  from the canonical streams above, reference: :func:`human_local`): the body position stream
  is pelvis-relative per frame (joints 1..23 minus joint 0) plus the pelvis trajectory as its
  own channel ``root`` (T, 3) = (pelvis_x[t] - pelvis_x[t-1], pelvis_y[t] - pelvis_y[t-1],
  pelvis_z[t]) in the canonical ground plane (the previous pelvis of frame 0 is the canonical
  origin; padding frames and the first padding frame's step are 0), so
  ``pelvis_xy[t] = cumsum(root_xy)[t]`` (:func:`root_to_pelvis`); each hand's keypoints are
  relative to its wrist (MANO keypoint 0, the body's wrist joint). Rotations are unchanged.
- Audio: :func:`log_mel` with :data:`MEL` (the parameters of ``crates/synth/src/audio.rs``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FPS = 30.0
SAMPLE_RATE = 16000
#: log-mel parameters, identical to ``MelParams::default()`` in crates/synth/src/audio.rs.
MEL = {"n_fft": 400, "hop": 160, "n_mels": 80, "fmin": 0.0, "fmax": 8000.0, "log_floor": 1e-10}
#: SMPL joint indices used for the facing direction.
PELVIS, LEFT_HIP, RIGHT_HIP, LEFT_SHOULDER, RIGHT_SHOULDER = 0, 1, 2, 16, 17
#: the tokenizer feature layout written to the bundle manifest (``features_version``); 1 fed
#: canonical positions to the body / hand tokenizers, 2 = pelvis-relative body + root
#: trajectory channel and wrist-relative hands (:func:`human_local`).
FEATURES_VERSION = 2
#: MANO keypoint of the wrist; SMPL joints of the left and right wrist.
HAND_WRIST = 0
BODY_WRISTS = (20, 21)
#: AnimalPose (Table 7) index of the withers, the dog's root.
WITHERS = 7
#: AnimalPose index of the tail base: TailBase -> Withers on the floor is the dog's heading.
TAIL = 6
#: parents of the 20 dog keypoints (docs/FORMATS.md "Skeletons", re-rooted at Withers).
DOG_PARENTS = [5, 0, 0, 1, 2, 7, 7, -1, 5, 5, 6, 6, 8, 9, 10, 11, 12, 13, 14, 15]


def _hz_to_mel(f: np.ndarray) -> np.ndarray:
    f = np.asarray(f, dtype=np.float64)
    logstep = math.log(6.4) / 27.0
    return np.where(
        f >= 1000.0, 15.0 + np.log(np.maximum(f, 1e-300) / 1000.0) / logstep, f * 3.0 / 200.0
    )


def _mel_to_hz(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=np.float64)
    logstep = math.log(6.4) / 27.0
    return np.where(m >= 15.0, 1000.0 * np.exp(logstep * (m - 15.0)), m * 200.0 / 3.0)


def mel_filterbank(
    sample_rate: int = SAMPLE_RATE,
    n_fft: int = 400,
    n_mels: int = 80,
    fmin: float = 0.0,
    fmax: float = 8000.0,
) -> np.ndarray:
    """(n_mels, n_fft/2+1) float64, librosa ``filters.mel(htk=False, norm="slaney")``."""
    n_freqs = n_fft // 2 + 1
    edges = _mel_to_hz(np.linspace(_hz_to_mel(fmin), _hz_to_mel(fmax), n_mels + 2))
    freqs = np.arange(n_freqs, dtype=np.float64) * sample_rate / n_fft
    w = np.zeros((n_mels, n_freqs))
    for i in range(n_mels):
        lo, c, hi = edges[i], edges[i + 1], edges[i + 2]
        if c <= lo or hi <= c:
            continue
        lower = (freqs - lo) / (c - lo)
        upper = (hi - freqs) / (hi - c)
        w[i] = np.maximum(np.minimum(lower, upper), 0.0) * (2.0 / (hi - lo))
    return w


def log_mel(
    samples: np.ndarray, sample_rate: int = SAMPLE_RATE, params: dict | None = None
) -> np.ndarray:
    """(frames, n_mels) float32; frames = 1 + len // hop (centre padding with zeros).

    The same definition as ``ipet_synth::audio::log_mel``: periodic Hann, exact n_fft DFT,
    power spectrum, Slaney mel, natural log of max(., 1e-10), computed in float64.
    """
    p = dict(MEL, **(params or {}))
    n_fft, hop, n_mels = int(p["n_fft"]), int(p["hop"]), int(p["n_mels"])
    x = np.asarray(samples, dtype=np.float64).reshape(-1)
    half = n_fft // 2
    padded = np.concatenate([np.zeros(half), x, np.zeros(half)])
    if padded.size < n_fft:
        return np.zeros((0, n_mels), np.float32)
    frames = 1 + (padded.size - n_fft) // hop
    idx = np.arange(n_fft)[None, :] + hop * np.arange(frames)[:, None]
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n_fft) / n_fft)
    spec = np.fft.rfft(padded[idx] * window[None, :], axis=1)
    power = spec.real**2 + spec.imag**2
    w = mel_filterbank(sample_rate, n_fft, n_mels, float(p["fmin"]), float(p["fmax"]))
    return np.log(np.maximum(power @ w.T, float(p["log_floor"]))).astype(np.float32)


def mel_frames(window_frames: int, fps: float = FPS) -> int:
    """Log-mel frames of the audio of a window of ``window_frames`` motion frames."""
    return 1 + audio_samples(window_frames, fps) // MEL["hop"]


def audio_frames(cfg: dict) -> int:
    """Audio feature frames per window of a config: log-mel frames, or for
    ``audio.features = "precomputed"`` ``round(T / FPS * rate)`` at the window rate."""
    t = int(cfg["data"]["window"])
    a = cfg["audio"]
    if a["features"] == "precomputed":
        return round(t / FPS * window_rate(a))
    return mel_frames(t)


def window_rate(audio_cfg: dict) -> float:
    """Rate (Hz) of the precomputed feature frames fed to the model (``audio.window_rate``,
    0 = the file's ``audio.feature_rate``)."""
    r = float(audio_cfg["window_rate"])
    return r if r > 0 else float(audio_cfg["feature_rate"])


def precomputed_window(
    feats: np.ndarray, rate: float, start: int, length: int, out_rate: float | None = None
) -> np.ndarray:
    """Precomputed audio features (F, D) at ``rate`` Hz (frame k at time k / rate, time 0 = motion
    frame 0) -> the window ``[start, start + length)`` of motion frames at 30 fps as
    ``round(length / FPS * out_rate)`` frames (``out_rate`` default ``rate``) at times
    ``start / FPS + i / out_rate``, linearly interpolated between the two nearest feature
    frames; times past the last feature frame are 0 (no audio)."""
    out_rate = rate if out_rate is None else out_rate
    n = round(length / FPS * out_rate)
    f = np.asarray(feats, np.float32)
    out = np.zeros((n, f.shape[1]), np.float32)
    if f.shape[0] == 0:
        return out
    pos = (start / FPS + np.arange(n) / out_rate) * rate
    ok = pos <= f.shape[0] - 1 + 1e-6
    p = np.minimum(pos[ok], f.shape[0] - 1)
    i0 = np.floor(p).astype(int)
    i1 = np.minimum(i0 + 1, f.shape[0] - 1)
    w = (p - i0)[:, None].astype(np.float32)
    out[ok] = f[i0] * (1.0 - w) + f[i1] * w
    return out


def audio_samples(window_frames: int, fps: float = FPS) -> int:
    return round(window_frames / fps * SAMPLE_RATE)


def resample_audio(x: np.ndarray, sr: int) -> np.ndarray:
    """Linear-interpolation resampling to 16 kHz (identity when sr == 16000)."""
    if sr == SAMPLE_RATE:
        return np.asarray(x, np.float32)
    n = round(len(x) * SAMPLE_RATE / sr)
    t = np.arange(n) * (sr / SAMPLE_RATE)
    return np.interp(t, np.arange(len(x)), x).astype(np.float32)


def resample_motion(a: np.ndarray, fps: float, target: float = FPS) -> np.ndarray:
    """Resample along axis 0 from ``fps`` to ``target``: every k-th frame for integer ratios (within 1e-3),
    else linear interpolation at times ``k / target``."""
    ratio = fps / target
    if abs(ratio - round(ratio)) < 1e-3 and round(ratio) >= 1:
        return a[:: round(ratio)]
    n = math.floor((a.shape[0] - 1) / ratio) + 1
    t = np.arange(n) * ratio
    i0 = np.clip(np.floor(t).astype(int), 0, a.shape[0] - 1)
    i1 = np.clip(i0 + 1, 0, a.shape[0] - 1)
    w = (t - i0).reshape((-1,) + (1,) * (a.ndim - 1))
    return (a[i0] * (1.0 - w) + a[i1] * w).astype(a.dtype)


def canonical_frame(body_joints0: np.ndarray) -> tuple[np.ndarray, float]:
    """Origin ``(pelvis_x, pelvis_y, 0)`` and heading (rad, atan2 of the facing direction)
    from the SMPL joints (24, 3) of a window's first frame."""
    j = body_joints0
    left = (j[LEFT_HIP] - j[RIGHT_HIP]) + (j[LEFT_SHOULDER] - j[RIGHT_SHOULDER])
    fx, fy = float(left[1]), float(-left[0])
    heading = math.atan2(fy, fx) if (fx * fx + fy * fy) > 1e-12 else 0.0
    origin = np.array([j[PELVIS, 0], j[PELVIS, 1], 0.0], np.float64)
    return origin, heading


def to_canonical(x: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """World points (..., 3) -> canonical: ``Rz(-heading) (x - origin)``."""
    c, s = math.cos(heading), math.sin(heading)
    d = x.astype(np.float64) - origin
    out = np.empty_like(d)
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    out[..., 2] = d[..., 2]
    return out.astype(np.float32)


def from_canonical(x: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Inverse of :func:`to_canonical`."""
    c, s = math.cos(heading), math.sin(heading)
    d = x.astype(np.float64)
    out = np.empty_like(d)
    out[..., 0] = c * d[..., 0] - s * d[..., 1] + origin[0]
    out[..., 1] = s * d[..., 0] + c * d[..., 1] + origin[1]
    out[..., 2] = d[..., 2] + origin[2]
    return out.astype(np.float32)


@dataclass
class Motion:
    """One recording at 30 fps in world coordinates (metres, z up).

    ``body_rot`` (F,24,3) SMPL local axis-angle, ``body_pos`` (F,24,3), ``hand_rot`` (F,2,15,3)
    MANO finger local axis-angle, ``hand_pos`` (F,2,21,3), ``dog`` (F,20,3) or None, ``audio``
    16 kHz float32 samples or None (time 0 = frame 0).
    """

    body_rot: np.ndarray
    body_pos: np.ndarray
    hand_rot: np.ndarray
    hand_pos: np.ndarray
    dog: np.ndarray | None = None
    audio: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return int(self.body_pos.shape[0])


def window_starts(frames: int, length: int, stride: int) -> list[int]:
    """Window starts 0, stride, ... while start + length <= frames, plus a last window ending
    at the final frame when the stride does not reach it; one window when frames <= length."""
    if frames <= length:
        return [0]
    starts = list(range(0, frames - length + 1, stride))
    if starts[-1] + length < frames:
        starts.append(frames - length)
    return starts


def _pad(a: np.ndarray, length: int) -> np.ndarray:
    if a.shape[0] >= length:
        return a[:length]
    out = np.zeros((length,) + a.shape[1:], a.dtype)
    out[: a.shape[0]] = a
    return out


def make_window(m: Motion, start: int, length: int) -> dict[str, np.ndarray]:
    """Canonicalised, zero-padded window ``[start, start+length)`` of a :class:`Motion`.

    Returns float32 arrays: ``body_rot`` (T,24,3), ``body_pos`` (T,24,3), ``hand_rot``
    (T,2,15,3), ``hand_pos`` (T,2,21,3), ``mask`` (T,) 1 = real frame, ``body_local``,
    ``root``, ``hand_local`` (the tokenizer features of :func:`human_local`), ``mel`` (M,80) with
    M = :func:`mel_frames` (silence when there is no audio), ``origin`` (3,), ``heading`` (),
    and when the dog is known ``dog`` (T,20,3) canonical keypoints, ``pet`` (T,20,3) pose
    relative to the withers ground point, ``transl`` (T,2) withers_xy - pelvis_xy.
    """
    end = min(start + length, m.frames)
    origin, heading = canonical_frame(m.body_pos[start])
    n = end - start
    out: dict[str, np.ndarray] = {
        "body_rot": _pad(m.body_rot[start:end].astype(np.float32), length),
        "body_pos": _pad(to_canonical(m.body_pos[start:end], origin, heading), length),
        "hand_rot": _pad(m.hand_rot[start:end].astype(np.float32), length),
        "hand_pos": _pad(to_canonical(m.hand_pos[start:end], origin, heading), length),
        "mask": _pad(np.ones(n, np.float32), length),
        "origin": origin.astype(np.float32),
        "heading": np.array(heading, np.float32),
    }
    n_samples = audio_samples(length)
    s0 = audio_samples(start)
    if m.audio is not None:
        seg = m.audio[s0 : s0 + n_samples]
    else:
        seg = np.zeros(0, np.float32)
    seg = (
        np.concatenate([seg, np.zeros(n_samples - seg.size, np.float32)])
        if seg.size < n_samples
        else seg
    )
    out["mel"] = log_mel(seg)
    out.update(human_local(out["body_pos"], out["hand_pos"], out["mask"]))
    if m.dog is not None:
        dog = to_canonical(m.dog[start:end], origin, heading)
        pet, transl = split_dog(dog, out["body_pos"][:n, PELVIS])
        out["dog"] = _pad(dog, length)
        out["pet"] = _pad(pet, length)
        out["transl"] = _pad(transl, length)
    return out


def human_local(
    body_pos: np.ndarray, hand_pos: np.ndarray, mask: np.ndarray
) -> dict[str, np.ndarray]:
    """Tokenizer features of :data:`FEATURES_VERSION` 2 from canonical streams (numpy reference of
    the encoders' in-graph transform, ``ipmg.system.body_features`` / ``hand_features``).

    ``body_pos`` (T,24,3), ``hand_pos`` (T,2,21,3), ``mask`` (T,) -> ``body_local`` (T,24,3)
    joints minus the pelvis (row 0 is 0), ``root`` (T,3) pelvis step in x, y and height (see the
    module docstring), ``hand_local`` (T,2,21,3) keypoints minus the hand's wrist."""
    v = (np.asarray(mask) > 0).astype(np.float32)
    pel = body_pos[:, PELVIS].astype(np.float32)
    prev = np.concatenate([np.zeros((1, 3), np.float32), pel[:-1]])
    vprev = np.concatenate([np.ones(1, np.float32), v[:-1]])
    root = np.empty((pel.shape[0], 3), np.float32)
    root[:, :2] = (pel[:, :2] - prev[:, :2]) * (v * vprev)[:, None]
    root[:, 2] = pel[:, 2] * v
    return {
        "body_local": (body_pos - body_pos[:, PELVIS : PELVIS + 1]).astype(np.float32),
        "root": root,
        "hand_local": (hand_pos - hand_pos[:, :, HAND_WRIST : HAND_WRIST + 1]).astype(np.float32),
    }


def root_to_pelvis(root: np.ndarray) -> np.ndarray:
    """Inverse of the ``root`` channel: (..., T, 3) -> canonical pelvis (..., T, 3)."""
    out = np.empty_like(root)
    out[..., :2] = np.cumsum(root[..., :2], axis=-2)
    out[..., 2] = root[..., 2]
    return out


def split_dog(dog: np.ndarray, pelvis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Canonical dog keypoints (T,20,3) and human pelvis (T,3) -> pet pose (T,20,3) and
    translation (T,2)."""
    w = dog[:, WITHERS, :2]
    pet = dog.copy()
    pet[..., :2] -= w[:, None, :]
    transl = (w - pelvis[:, :2]).astype(np.float32)
    return pet.astype(np.float32), transl


def combine_dog(pet: np.ndarray, transl: np.ndarray, pelvis: np.ndarray) -> np.ndarray:
    """Inverse of :func:`split_dog`: (..., T,20,3), (..., T,2), (..., T,3) -> canonical dog."""
    dog = pet.copy()
    dog[..., :2] += (transl + pelvis[..., :2])[..., None, :]
    return dog


def bone_lengths(kp: np.ndarray) -> np.ndarray:
    """(..., 20, 3) -> (..., 20) distance of each keypoint to its parent (0 for the withers)."""
    par = np.array([p if p >= 0 else i for i, p in enumerate(DOG_PARENTS)])
    return np.linalg.norm(kp - kp[..., par, :], axis=-1)
