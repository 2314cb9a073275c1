"""The files `ipet synth` writes are readable by NumPy with the documented keys and shapes,
and agree with an independent NumPy implementation of the camera model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomllib

from ipmg.camera import read_calibration
from ipmg.data import load_dataset

SHARED = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "anipose"


def test_dataset_index_and_split(dataset: Path) -> None:
    ds = load_dataset(dataset)
    assert ds.info["version"] == 1
    assert len(ds.info["dogs"]) == 13
    assert len(ds.info["humans"]) == 23
    assert len(ds.session_ids()) == 3
    for sid in ds.session_ids():
        s = ds.session(sid)
        assert s.info["id"] == sid
        assert s.frames == 8 * 60
        assert [c.name for c in s.cameras] == s.info["cameras"]
        assert len(s.cameras) == 12


def test_keypoints2d_shapes_and_nan_convention(dataset: Path) -> None:
    s = load_dataset(dataset).session("s0001")
    for cam in s.info["cameras"]:
        kp = s.keypoints2d(cam)
        for k, a in kp.items():
            assert a.dtype == np.float32, k
            missing = np.isnan(a[..., 0])
            assert np.array_equal(missing, np.isnan(a[..., 1]))
            assert np.all(a[..., 2][missing] == 0.0)
            sc = a[..., 2][~missing]
            assert sc.size == 0 or (sc.min() >= 0.0 and sc.max() <= 1.0)
        m, scale = s.mask(cam)
        assert scale == 8
        assert m.shape == (s.frames, 135, 240) and m.dtype == np.uint8
        assert set(np.unique(m)).issubset({0, 1})


def test_projection_matches_independent_numpy_camera(dataset: Path) -> None:
    s = load_dataset(dataset).session("s0002")
    dog = s.gt("dog")["keypoints"]
    assert dog.shape == (s.frames, 20, 3) and dog.dtype == np.float32
    for cam in s.cameras:
        obs = s.gt(f"observations/{cam.name}")
        ours = cam.project(dog.astype(np.float64))
        theirs = obs["dog_projected"]
        ok = ~np.isnan(theirs[..., 0])
        assert ok.mean() > 0.5
        err = np.abs(ours[ok] - theirs[ok]).max()
        assert err < 5e-3, (cam.name, err)


def test_clean_detections_within_noise(dataset: Path) -> None:
    s = load_dataset(dataset).session("s0001")
    errs = []
    for cam in s.info["cameras"]:
        det = s.keypoints2d(cam)["dog"]
        obs = s.gt(f"observations/{cam}")
        clean = obs["dog_error_kind"] == 0
        e = np.linalg.norm(det[..., :2] - obs["dog_projected"], axis=-1)[clean]
        errs.append(e)
    e = np.concatenate(errs)
    assert np.isfinite(e).all()
    assert 0.5 < np.median(e) < 6.0, np.median(e)
    assert np.percentile(e, 99.9) < 40.0


def test_audio_and_commands(dataset: Path) -> None:
    for sid in load_dataset(dataset).session_ids():
        s = load_dataset(dataset).session(sid)
        x, sr = s.audio()
        assert sr == 16000
        assert len(x) == round(s.frames / s.fps * sr)
        with open(s.root / "gt" / "voice.toml", "rb") as f:
            voice = tomllib.load(f)
        noise = np.sqrt(np.mean(x[: int(0.3 * sr)] ** 2)) + 1e-9
        for w in voice.get("word", []):
            a, b = int(w["start"] * sr), int(w["end"] * sr)
            rms = np.sqrt(np.mean(x[a:b] ** 2))
            assert rms > 3 * noise, (sid, w, rms, noise)
        clap = int(voice["clap"] * sr)
        assert np.abs(x[clap : clap + int(0.01 * sr)]).max() > 5 * noise


def test_real_anipose_file_numeric_order() -> None:
    cams = read_calibration(
        SHARED / "calib__mouse-outdoor__calibration_right_4_10_2026_adjusted.toml"
    )
    assert [c.name for c in cams] == [str(n) for n in range(10, 22)]
