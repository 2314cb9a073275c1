"""The window cache of ``load_windows``: equal to a fresh build, invalidated by touching a
session file, rebuilt (with a warning) when damaged, off with ``IPMG_CACHE=0``."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from ipmg import windows
from ipmg.windows import CACHE_DIR, Windows, load_windows


@pytest.fixture()
def data(tmp_path: Path, dataset: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private copy of the synthetic dataset (the tests touch its files), cache on."""
    monkeypatch.delenv("IPMG_CACHE", raising=False)
    out = tmp_path / "ds"
    shutil.copytree(dataset, out, ignore=shutil.ignore_patterns(CACHE_DIR))
    return out


class Builds:
    """Counts the cache misses (calls of the uncached builder)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch):
        self.n = 0
        real = windows._build_windows

        def counted(*a, **k) -> Windows:
            self.n += 1
            return real(*a, **k)

        monkeypatch.setattr(windows, "_build_windows", counted)


def assert_same(a: Windows, b: Windows) -> None:
    assert a.arrays.keys() == b.arrays.keys() == set(windows.ARRAY_KEYS)
    for k in a.arrays:
        assert a.arrays[k].dtype == b.arrays[k].dtype and a.arrays[k].shape == b.arrays[k].shape, k
        assert np.array_equal(a.arrays[k], b.arrays[k]), k
    assert len(a.meta) == len(b.meta) > 0
    for ma, mb in zip(a.meta, b.meta):
        assert ma == mb and [type(v) for v in ma.values()] == [type(v) for v in mb.values()]


def entries(data: Path) -> list[Path]:
    return sorted((data / CACHE_DIR).glob("windows-*.npz"))


def test_second_load_comes_from_the_cache(
    data: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture
) -> None:
    builds = Builds(monkeypatch)
    first = load_windows(data, "train", 120, 60)
    out, err = capfd.readouterr()
    assert (
        out == ""
        and len(err.splitlines()) == 1
        and err.startswith(f"ipmg: built {len(first)} windows (train, ")
    )
    assert builds.n == 1 and len(entries(data)) == 1
    assert (data / CACHE_DIR / ".gitignore").read_text().splitlines()[-1] == "*"
    second = load_windows(data, "train", 120, 60)
    assert builds.n == 1 and capfd.readouterr() == ("", "")
    assert_same(first, second)
    # the cached windows equal a build without the cache, which neither reads nor writes one
    monkeypatch.setenv("IPMG_CACHE", "0")
    fresh = load_windows(data, "train", 120, 60)
    assert builds.n == 2
    assert_same(fresh, second)
    load_windows(data, "train", 120, 30)
    assert builds.n == 3 and len(entries(data)) == 1 and capfd.readouterr() == ("", "")
    monkeypatch.delenv("IPMG_CACHE")
    # other arguments are other entries: a stride, a split, the session list
    other = load_windows(data, "train", 120, 30)
    assert len(other) > len(first) and builds.n == 4 and len(entries(data)) == 2
    sid = first.meta[0]["session"]
    one = load_windows(data, None, 120, 60, sessions=[sid])
    assert builds.n == 5 and len(entries(data)) == 3
    assert [m for m in first.meta if m["session"] == sid] == one.meta
    np.testing.assert_array_equal(first.arrays["pet"][: len(one)], one.arrays["pet"])


@pytest.mark.parametrize("rel", ["session.toml", "gt/dog.npz", "gt/human.npz", "audio.wav"])
def test_touching_a_session_file_invalidates_the_cache(
    data: Path, monkeypatch: pytest.MonkeyPatch, rel: str
) -> None:
    builds = Builds(monkeypatch)
    first = load_windows(data, "train", 120, 60)
    (old,) = entries(data)
    f = data / "sessions" / first.meta[-1]["session"] / rel
    assert f.exists(), f
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    again = load_windows(data, "train", 120, 60)
    assert builds.n == 2
    assert_same(first, again)  # same content, new mtime: rebuilt, equal
    (new,) = entries(data)  # the stale entry of these arguments is gone
    assert new != old and not old.exists()
    load_windows(data, "train", 120, 60)
    assert builds.n == 2


def test_changed_content_is_not_served_from_the_cache(data: Path) -> None:
    first = load_windows(data, "train", 120, 60)
    sid = first.meta[0]["session"]
    path = data / "sessions" / sid / "gt" / "dog.npz"
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["keypoints"] = d["keypoints"] + np.float32(0.25)  # the dog moved 25 cm in x, y and z
    np.savez(path, **d)
    second = load_windows(data, "train", 120, 60)
    i = [j for j, m in enumerate(first.meta) if m["session"] == sid]
    mask = first.arrays["mask"][i] > 0
    moved = second.arrays["dog"][i] - first.arrays["dog"][i]  # (n, T, 20, 3) in the canonical frame
    assert np.allclose(np.linalg.norm(moved[mask], axis=-1), 0.25 * np.sqrt(3), atol=1e-4)


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "empty"])
def test_a_damaged_cache_file_is_rebuilt(
    data: Path, monkeypatch: pytest.MonkeyPatch, damage: str
) -> None:
    builds = Builds(monkeypatch)
    first = load_windows(data, "train", 120, 60)
    (path,) = entries(data)
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "flip":  # a flipped byte inside the stored arrays (zip CRC)
        b = bytearray(raw)
        b[len(b) // 2] ^= 0xFF
        path.write_bytes(bytes(b))
    elif damage == "garbage":
        path.write_bytes(b"not a cache" * 100)
    else:
        path.write_bytes(b"")
    with pytest.warns(RuntimeWarning, match="unreadable window cache"):
        again = load_windows(data, "train", 120, 60)
    assert builds.n == 2
    assert_same(first, again)
    assert path.read_bytes() == raw  # rewritten, byte for byte the first file
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_windows(data, "train", 120, 60)
    assert builds.n == 2


def test_an_entry_with_another_key_is_not_trusted(
    data: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    builds = Builds(monkeypatch)
    first = load_windows(data, "train", 120, 60)
    (path,) = entries(data)
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["__key__"] = np.array(str(d["__key__"]).replace('"stride": 60', '"stride": 61'))
    with open(path, "wb") as f:
        np.savez(f, **d)
    with pytest.warns(RuntimeWarning, match="key does not match"):
        again = load_windows(data, "train", 120, 60)
    assert builds.n == 2
    assert_same(first, again)


def test_a_read_only_dataset_still_loads(data: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if os.geteuid() == 0:
        # root writes into read-only folders; make the cache folder a file instead
        (data / CACHE_DIR).write_text("in the way")
    else:
        data.chmod(0o555)
    try:
        with pytest.warns(RuntimeWarning, match="cannot write the window cache"):
            w = load_windows(data, "train", 120, 60)
    finally:
        data.chmod(0o755)
    monkeypatch.setenv("IPMG_CACHE", "0")
    assert_same(w, load_windows(data, "train", 120, 60))
