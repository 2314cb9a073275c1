"""Tokenizer features version 2 (pelvis-relative body + root trajectory, wrist-relative hands)
and precomputed audio features (`audio.features = "precomputed"`, e.g. MERT embeddings)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import torch
from tiny import tiny_config

from ipmg.config import from_dict
from ipmg.features import Motion, human_local, make_window, precomputed_window, root_to_pelvis
from ipmg.system import body_features, body_world, hand_features, load_system
from ipmg.train import train
from ipmg.windows import load_windows


def _motion(frames: int = 50) -> Motion:
    rng = np.random.default_rng(2)
    t = np.arange(frames, dtype=np.float32)
    body = rng.normal(0, 0.3, (frames, 24, 3)).astype(np.float32)
    body[:, 0] = np.stack(
        [0.02 * t + 1.0, 0.01 * t**1.2 - 2.0, 0.9 + 0.02 * np.sin(t)], 1
    )  # walking pelvis
    body[:, 1] = body[:, 0] + [0.0, 0.1, 0.0]
    body[:, 2] = body[:, 0] - [0.0, 0.1, 0.0]
    body[:, 16] = body[:, 0] + [0.0, 0.2, 0.5]
    body[:, 17] = body[:, 0] + [0.0, -0.2, 0.5]
    hands = body[:, None, [20, 21]].transpose(0, 2, 1, 3) + rng.normal(
        0, 0.05, (frames, 2, 21, 3)
    ).astype(np.float32)
    hands[:, :, 0] = body[:, [20, 21]]  # MANO wrist = SMPL wrist
    return Motion(
        rng.normal(0, 0.5, (frames, 24, 3)).astype(np.float32),
        body,
        rng.normal(0, 0.5, (frames, 2, 15, 3)).astype(np.float32),
        hands.astype(np.float32),
    )


def test_local_features_numpy_equal_the_exported_torch_transform_and_invert() -> None:
    w = make_window(_motion(), 0, 64)  # 50 real frames + 14 padding
    loc = human_local(w["body_pos"], w["hand_pos"], w["mask"])
    for k in ("body_local", "root", "hand_local"):
        np.testing.assert_array_equal(w[k], loc[k], err_msg=k)
    np.testing.assert_array_equal(w["body_local"][:, 0], 0.0)
    np.testing.assert_array_equal(w["hand_local"][:, :, 0], 0.0)
    assert np.all(w["root"][50:] == 0.0) and np.abs(w["root"][1:50, :2]).max() > 0.01
    # the pelvis trajectory comes back exactly from the root channel (canonical origin at frame 0)
    pel = root_to_pelvis(w["root"])[:50]
    np.testing.assert_allclose(pel, w["body_pos"][:50, 0], atol=1e-5)
    assert abs(float(w["root"][0, 0])) < 1e-6 and abs(float(w["root"][0, 1])) < 1e-6
    tb = body_features(torch.as_tensor(w["body_rot"])[None], torch.as_tensor(w["body_pos"])[None])
    np.testing.assert_allclose(tb["pos"][0].numpy(), w["body_local"][:, 1:], atol=1e-6)
    np.testing.assert_allclose(tb["root"][0].numpy(), w["root"], atol=1e-6)
    np.testing.assert_array_equal(tb["rot"][0].numpy(), w["body_rot"][:, 1:])
    back = body_world(tb["pos"], tb["root"])[0].numpy()
    np.testing.assert_allclose(back[:50], w["body_pos"][:50], atol=1e-5)
    th = hand_features(
        torch.as_tensor(w["hand_rot"][:, 1])[None], torch.as_tensor(w["hand_pos"][:, 1])[None]
    )
    assert th["pos"].shape == (1, 64, 20, 3)
    np.testing.assert_allclose(th["pos"][0].numpy(), w["hand_local"][:, 1, 1:], atol=1e-6)
    both = hand_features(torch.as_tensor(w["hand_rot"])[None], torch.as_tensor(w["hand_pos"])[None])
    assert both["rot"].shape == (1, 64, 30, 3) and both["pos"].shape == (1, 64, 40, 3)
    np.testing.assert_allclose(both["pos"][0, :, 20:].numpy(), th["pos"][0].numpy())


def test_precomputed_window_resamples_linearly_and_pads_with_zeros() -> None:
    f = np.stack(
        [np.arange(10, dtype=np.float32), -np.arange(10, dtype=np.float32)], 1
    )  # 10 frames at 5 Hz = 2 s
    a = precomputed_window(
        f, 5.0, 15, 30
    )  # motion frames 15..45 = 0.5 s .. 1.5 s -> 5 frames at 5 Hz
    np.testing.assert_allclose(a[:, 0], [2.5, 3.5, 4.5, 5.5, 6.5])
    np.testing.assert_allclose(a[:, 1], -a[:, 0])
    b = precomputed_window(f, 5.0, 45, 30, out_rate=10.0)  # 1.5 s .. 2.5 s at 10 Hz
    np.testing.assert_allclose(b[:, 0], [7.5, 8.0, 8.5, 9.0, 0, 0, 0, 0, 0, 0])
    assert precomputed_window(f[:0], 5.0, 0, 30).shape == (5, 2)


def _small_copy(src: Path, dst: Path) -> Path:
    shutil.copytree(
        src, dst, ignore=shutil.ignore_patterns("keypoints2d", "masks", "videos", "observations")
    )
    return dst


def test_training_with_precomputed_audio_features(tmp_path: Path, dataset: Path) -> None:
    data = _small_copy(dataset, tmp_path / "ds")
    rng = np.random.default_rng(0)
    for s in sorted((data / "sessions").iterdir()):
        np.save(
            s / "emb.npy", rng.normal(0, 1, (8 * 50, 12)).astype(np.float32)
        )  # 8 s at 50 Hz, D = 12
    w = load_windows(
        data,
        None,
        120,
        60,
        audio_features="precomputed",
        feature_file="emb.npy",
        feature_rate=50.0,
        window_rate=25.0,
    )
    assert w.arrays["mel"].shape == (len(w), 100, 12)  # 4 s windows at 25 Hz
    emb = np.load(data / "sessions" / w.meta[1]["session"] / "emb.npy")
    st = w.meta[1]["start"]  # 30 fps frame -> 50 Hz feature frame st / 30 * 50, every 2nd
    np.testing.assert_allclose(w.arrays["mel"][1, :10], emb[int(st / 30 * 50) :][:20:2], atol=1e-5)
    c = tiny_config()
    c["audio"] = {
        "features": "precomputed",
        "feature_file": "emb.npy",
        "feature_rate": 50.0,
        "window_rate": 25.0,
        "feature_dim": 12,
        "pool": 2,
    }
    cfg = from_dict(c)
    m = train(
        cfg, data, tmp_path / "run", stages=("petvae", "body", "hand", "transl", "gpt"), quiet=True
    )
    assert np.isfinite(m["gpt_val"]["val_ce_pet"])
    s = load_system(tmp_path / "run")
    assert s.gpt.audio.linear.in_features == 12 and s.gpt.audio.pos.shape[0] >= 50
    out = s.generate(w.arrays, samples=1, top_k=1)
    silent = s.generate(w.arrays, samples=1, top_k=1, audio=False)
    assert out["dog"].shape == silent["dog"].shape == (len(w), 1, 120, 20, 3)
    # a config whose dimension does not match the files is refused with the fix in the message
    bad = from_dict({**c, "audio": {**c["audio"], "feature_dim": 7}})
    try:
        train(bad, data, tmp_path / "bad", quiet=True)
    except ValueError as e:
        assert "audio.feature_dim=12" in str(e)
    else:
        raise AssertionError("feature_dim mismatch was accepted")
    (data / "sessions" / w.meta[0]["session"] / "emb.npy").unlink()
    try:
        load_windows(data, None, 120, 60, audio_features="precomputed", feature_file="emb.npy")
    except FileNotFoundError as e:
        assert "emb.npy: missing" in str(e)
    else:
        raise AssertionError("a missing feature file was accepted")
