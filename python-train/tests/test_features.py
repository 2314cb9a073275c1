"""Feature extraction: log-mel definition, resampling, canonical frame, windows, the loader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ipmg.data import load_dataset
from ipmg.features import (
    Motion,
    _hz_to_mel,
    _mel_to_hz,
    combine_dog,
    from_canonical,
    log_mel,
    make_window,
    mel_filterbank,
    resample_motion,
    split_dog,
    to_canonical,
    window_starts,
)
from ipmg.windows import load_windows


def test_log_mel_matches_a_direct_dft_definition() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(0, 0.1, 1234).astype(np.float32)
    lm = log_mel(x)
    assert lm.shape == (1 + 1234 // 160, 80) and lm.dtype == np.float32
    # independent: explicit DFT sum per frame, centre zero padding, periodic Hann
    padded = np.concatenate([np.zeros(200), x.astype(np.float64), np.zeros(200)])
    n = np.arange(400)
    win = 0.5 - 0.5 * np.cos(2 * np.pi * n / 400)
    k = np.arange(201)[:, None]
    basis = np.exp(-2j * np.pi * k * n[None, :] / 400)
    w = mel_filterbank()
    for f in (0, 3, 7):
        seg = padded[f * 160 : f * 160 + 400] * win
        power = np.abs(basis @ seg) ** 2
        ref = np.log(np.maximum(w @ power, 1e-10))
        np.testing.assert_allclose(lm[f], ref, rtol=1e-5, atol=1e-4)


def test_mel_scale_and_filterbank() -> None:
    assert abs(float(_hz_to_mel(1000.0)) - 15.0) < 1e-12
    f = np.array([0.0, 300.0, 999.0, 1000.0, 4000.0, 8000.0])
    np.testing.assert_allclose(_mel_to_hz(_hz_to_mel(f)), f, atol=1e-9)
    w = mel_filterbank()
    assert w.shape == (80, 201)
    # Slaney area normalisation: each triangle integrates (over Hz) to ~1
    df = 16000 / 400
    areas = w.sum(1) * df
    assert np.all(np.abs(areas - 1.0) < 0.1) and abs(float(areas.mean()) - 1.0) < 0.01


def test_log_mel_of_a_1khz_tone_peaks_in_the_1khz_band() -> None:
    t = np.arange(16000) / 16000
    lm = log_mel(np.sin(2 * np.pi * 1000 * t).astype(np.float32))
    edges = _mel_to_hz(np.linspace(_hz_to_mel(0.0), _hz_to_mel(8000.0), 82))
    band = int(np.argmax(lm[50]))
    assert edges[band] < 1000.0 < edges[band + 2]
    assert np.all(log_mel(np.zeros(1600)) == np.float32(math.log(1e-10)))


def test_resample_integer_and_fractional() -> None:
    a = np.arange(10, dtype=np.float32)[:, None] * np.ones((1, 3), np.float32)
    np.testing.assert_array_equal(resample_motion(a, 60.0)[:, 0], [0, 2, 4, 6, 8])
    r = resample_motion(a, 50.0)  # times k/30 s -> source index 5k/3
    np.testing.assert_allclose(r[:, 0], np.arange(r.shape[0]) * 5 / 3, atol=1e-5)
    assert r.shape[0] == 6


def test_window_starts() -> None:
    assert window_starts(200, 300, 50) == [0]
    assert window_starts(300, 300, 50) == [0]
    assert window_starts(420, 300, 50) == [0, 50, 100, 120]
    assert window_starts(400, 300, 50) == [0, 50, 100]


def _motion(rng: np.random.Generator, frames: int = 40) -> Motion:
    body = rng.normal(0, 0.3, (frames, 24, 3)).astype(np.float32)
    body[:, 0] = [1.5, -2.0, 0.9]
    body[:, 1] = body[:, 0] + [0.0, 0.1, 0.0]  # left hip at +y: facing +x before the world turn
    body[:, 2] = body[:, 0] - [0.0, 0.1, 0.0]
    body[:, 16] = body[:, 0] + [0.0, 0.2, 0.5]
    body[:, 17] = body[:, 0] + [0.0, -0.2, 0.5]
    return Motion(
        body_rot=rng.normal(0, 0.5, (frames, 24, 3)).astype(np.float32),
        body_pos=body,
        hand_rot=rng.normal(0, 0.5, (frames, 2, 15, 3)).astype(np.float32),
        hand_pos=rng.normal(0, 0.5, (frames, 2, 21, 3)).astype(np.float32),
        dog=rng.normal(0, 0.5, (frames, 20, 3)).astype(np.float32),
        audio=rng.normal(0, 0.1, int(frames / 30 * 16000)).astype(np.float32),
    )


def _turn(x: np.ndarray, ang: float, shift: np.ndarray) -> np.ndarray:
    c, s = math.cos(ang), math.sin(ang)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return (x.astype(np.float64) @ r.T + shift).astype(np.float32)


def test_canonical_window_is_invariant_to_world_rotation_and_translation() -> None:
    rng = np.random.default_rng(0)
    m = _motion(rng)
    w0 = make_window(m, 0, 48)
    np.testing.assert_allclose(w0["body_pos"][0, 0, :2], [0, 0], atol=1e-6)
    assert abs(float(w0["heading"])) < 1e-6
    ang, shift = 2.1, np.array([3.0, -1.0, 0.0])
    m2 = Motion(
        m.body_rot,
        _turn(m.body_pos, ang, shift),
        m.hand_rot,
        _turn(m.hand_pos, ang, shift),
        _turn(m.dog, ang, shift),
        m.audio,
    )
    w1 = make_window(m2, 0, 48)
    assert abs(float(w1["heading"]) - ang) < 1e-6
    for k in ("body_pos", "hand_pos", "dog", "pet", "transl", "body_rot", "mel", "mask"):
        np.testing.assert_allclose(w1[k], w0[k], atol=2e-5, err_msg=k)
    assert w0["mask"].sum() == 40 and np.all(w0["body_pos"][40:] == 0)
    assert w0["mel"].shape == (1 + round(48 / 30 * 16000) // 160, 80)
    # back to the world
    back = from_canonical(w1["dog"][:40], w1["origin"].astype(np.float64), float(w1["heading"]))
    np.testing.assert_allclose(back, m2.dog, atol=2e-5)


def test_split_and_combine_dog_are_inverse() -> None:
    rng = np.random.default_rng(1)
    dog = rng.normal(0, 1, (30, 20, 3)).astype(np.float32)
    pelvis = rng.normal(0, 1, (30, 3)).astype(np.float32)
    pet, tr = split_dog(dog, pelvis)
    np.testing.assert_allclose(pet[:, 7, :2], 0.0, atol=1e-7)
    np.testing.assert_allclose(combine_dog(pet, tr, pelvis), dog, atol=1e-6)
    x = rng.normal(0, 1, (5, 3))
    o = np.array([1.0, 2.0, 0.0])
    np.testing.assert_allclose(from_canonical(to_canonical(x, o, 0.7), o, 0.7), x, atol=1e-6)


def test_load_windows_reads_the_split_and_pads(dataset: Path) -> None:
    ds = load_dataset(dataset)
    w = load_windows(dataset, split=None, window=300, stride=50)
    # 3 sessions x 8 s at 60 fps -> 240 frames at 30 fps -> one padded window each
    assert len(w) == 3 and [m["frames"] for m in w.meta] == [240, 240, 240]
    assert w.arrays["mask"].sum(1).tolist() == [240.0] * 3
    assert w.arrays["mel"].shape == (3, 1001, 80)
    gt = ds.session("s0001").gt("dog")
    kp = gt["keypoints"][::2]
    back = from_canonical(
        w.arrays["dog"][0, :240],
        w.arrays["origin"][0].astype(np.float64),
        float(w.arrays["heading"][0]),
    )
    np.testing.assert_allclose(back, kp, atol=1e-4)
    np.testing.assert_allclose(w.arrays["bones"][0], gt["bone_lengths"], atol=1e-7)
    train_ids = set(ds.session_ids("train"))
    tr = load_windows(dataset, split="train", window=120, stride=60)
    assert {m["session"] for m in tr.meta} == train_ids
    assert all(m["frames"] == 120 for m in tr.meta) and len(tr) == 3 * len(train_ids)


def test_source_triangulated_reads_triangulated_dog_and_fills_gaps(
    dataset: Path, tmp_path: Path
) -> None:
    import shutil

    ds = tmp_path / "ds"
    (ds / "sessions").mkdir(parents=True)
    shutil.copy(dataset / "dataset.toml", ds / "dataset.toml")
    for sid in load_dataset(dataset).session_ids():
        src, dst = dataset / "sessions" / sid, ds / "sessions" / sid
        dst.mkdir()
        for f in ("session.toml", "calibration.toml", "audio.wav", "gt"):
            (dst / f).symlink_to(src / f)
        pts = np.load(src / "gt" / "dog.npz")["keypoints"].copy()
        pts += 0.01  # distinguishable from gt
        pts[10:14, 3] = np.nan  # a gap, filled by interpolation
        (dst / "triangulated").mkdir()
        np.savez(dst / "triangulated" / "dog.npz", points=pts)
    gt = load_windows(dataset, None, 300, 300)
    tri = load_windows(ds, None, 300, 300, source="triangulated")
    m = gt.arrays["mask"][0] > 0
    d = tri.arrays["dog"][0][m] - gt.arrays["dog"][0][m]
    # a constant world offset of 0.01 m per axis, rotated into the canonical frame: same length
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), np.sqrt(3) * 0.01, atol=2e-3)
    assert np.isfinite(tri.arrays["dog"]).all()
    missing = tmp_path / "missing"
    shutil.copytree(ds, missing, symlinks=True)
    shutil.rmtree(missing / "sessions" / "s0001" / "triangulated")
    try:
        load_windows(missing, None, 300, 300, source="triangulated")
    except FileNotFoundError as e:
        assert "triangulated/dog.npz: missing; run `ipet triangulate" in str(e)
    else:
        raise AssertionError("missing triangulation accepted")
