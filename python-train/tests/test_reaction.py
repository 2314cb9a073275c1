"""Command-following evaluation (`ipmg.evaluation.reaction`): predicates, fidelity, classifier."""

from __future__ import annotations

import subprocess
from typing import ClassVar

import numpy as np
import pytest

from ipmg.evaluation import reaction as R
from ipmg.features import FPS

T = int(30 * FPS)


def _dog(t: int = T, x0: float = 1.0) -> np.ndarray:
    """A standing dog facing +x with its withers at (x0, 0, 0.4), (t, 20, 3)."""
    kp = np.zeros((t, 20, 3), np.float32)
    kp[:, :, 2] = 0.2
    kp[:, R.WITHERS] = [x0, 0.0, 0.4]
    kp[:, R.TAIL] = [x0 - 0.4, 0.0, 0.38]
    return kp


def _labels(spans: list[tuple[float, float, str]], t: int = T) -> np.ndarray:
    lab = np.zeros(t, np.int64)
    for a, b, name in spans:
        lab[int(a * FPS) : int(b * FPS)] = R.B[name]
    return lab


PELVIS = np.zeros((T, 3), np.float32)


def test_label_onset_in_the_response_window_is_carried_out():
    dog = _dog()
    assert R.carried_out("sit", 3.0, 3.5, _labels([(4.0, 6.0, "sit")]), dog, PELVIS) is True
    # too short (0.3 s < 0.5 s), too late (after end + 4 s), or already sitting before: not a reaction
    assert R.carried_out("sit", 3.0, 3.5, _labels([(4.0, 4.3, "sit")]), dog, PELVIS) is False
    assert R.carried_out("sit", 3.0, 3.5, _labels([(7.6, 9.0, "sit")]), dog, PELVIS) is False
    assert R.carried_out("sit", 3.0, 3.5, _labels([(1.0, 9.0, "sit")]), dog, PELVIS) is False
    # a jump counts from 0.2 s
    assert R.carried_out("jump", 3.0, 3.5, _labels([(4.0, 4.25, "jump")]), dog, PELVIS) is True
    assert R.carried_out("good dog", 3.0, 3.5, _labels([]), dog, PELVIS) is None


def test_come_needs_the_distance_to_drop():
    dog = _dog()
    t = np.arange(T) / FPS
    dog[:, R.WITHERS, 0] = np.interp(t, [2.0, 6.0], [3.0, 0.8])  # 3 m away, walking in
    assert R.carried_out("come", 2.0, 2.5, _labels([]), dog, PELVIS) is True
    still = _dog(x0=3.0)
    assert R.carried_out("come", 2.0, 2.5, _labels([]), still, PELVIS) is False


def test_stay_means_keeping_the_place():
    dog = _dog()
    assert R.carried_out("stay", 2.0, 2.5, _labels([]), dog, PELVIS) is True
    walking = _dog()
    walking[:, R.WITHERS, 0] = np.linspace(0.0, 4.0, T)
    assert R.carried_out("stay", 2.0, 2.5, _labels([(0.0, 30.0, "walk")]), walking, PELVIS) is False


class _Oracle:
    """Stand-in classifier: labels a dog by its withers height (sit below 0.3 m)."""

    info: ClassVar[dict[str, float]] = {"val_accuracy": 1.0}

    def predict(self, dogs: np.ndarray, fps: float = FPS) -> np.ndarray:
        return np.where(dogs[..., R.WITHERS, 2] < 0.3, R.B["sit"], R.B["stand"]).astype(np.int64)


def _sitting_dog(times: list[float]) -> np.ndarray:
    dog = _dog()
    for t in times:
        dog[int((t + 0.8) * FPS) : int((t + 3.0) * FPS), R.WITHERS, 2] = 0.25
    return dog


def test_fidelity_is_one_for_the_ground_truth_and_zero_for_a_dog_that_ignores_commands():
    cmds = [3.0, 12.0]
    gt = _sitting_dog(cmds)
    events = [R.Event("sit", "voice", s, s + 0.5, True, "s") for s in cmds]
    controls = R.control_moments(30.0, 30.0, cmds)
    assert controls and all(not (c - 4 <= s <= c + 5) for c in controls for s in cmds)
    ignores = np.stack([_dog(), _sitting_dog([7.5])])  # never reacts / sits at a random moment
    obeys = np.stack([gt, gt])
    for gen, want in ((obeys, 1.0), (ignores, 0.0)):
        tr = R.Track("s", gt, gen, PELVIS, np.ones(T, bool), list(events), list(controls))
        rep = R.score_tracks(_Oracle(), [tr])
        assert rep["events"] == 2
        assert rep["per_word"]["sit"]["gt"] == 1.0 and rep["per_word"]["sit"]["gt_control"] == 0.0
        assert rep["fidelity"] == pytest.approx(want, abs=1e-9)
    # half the samples react: fidelity 0.5; the dominant behaviour agrees where it reacts
    half = np.stack([gt, _dog()])
    rep = R.score_tracks(
        _Oracle(), [R.Track("s", gt, half, PELVIS, np.ones(T, bool), list(events), list(controls))]
    )
    assert rep["fidelity"] == pytest.approx(0.5)
    assert "| sit | 2 |" in R.markdown(rep)


def test_features_do_not_depend_on_position_heading_or_size():
    rng = np.random.default_rng(0)
    kp = rng.normal(size=(2, 30, 20, 3)).astype(np.float64)
    kp[..., R.WITHERS, :2] += 0.5
    a = R.dog_frame_features(kp)
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    moved = kp @ rot.T * 1.8
    moved[..., :2] += [3.0, -2.0]
    b = R.dog_frame_features(moved)
    assert np.abs(a[..., :60] - b[..., :60]).max() < 1e-4  # pose
    assert (
        np.abs(a[..., 60:] - b[..., 60:]).max() < 1e-3
    )  # velocities in body lengths / s, yaw rate


def test_classifier_labels_held_out_ground_truth(tmp_path):
    """Trained on one synthetic dataset's ground truth, the classifier labels another seed's
    dogs well above the majority class; gt scored against itself has fidelity 1."""
    from conftest import ipet_bin

    from ipmg.windows import load_windows

    data, other = tmp_path / "ds", tmp_path / "other"
    for out, n, seed in ((data, "26", "21"), (other, "4", "22")):
        subprocess.run(
            [
                ipet_bin(),
                "-q",
                "synth",
                "--out",
                str(out),
                "--sessions",
                n,
                "--seconds",
                "20",
                "--seed",
                seed,
                "--cameras",
                "2",
                "--fps",
                "30",
            ],
            check=True,
        )
    tr = load_windows(data, None, 300, 50)
    va = load_windows(other, None, 300, 150)
    clf = R.fit_classifier(tr, va, R.ClassifierConfig(epochs=20))
    assert clf.info["val_accuracy"] > 0.85, clf.info
    assert clf.info["val_accuracy"] > clf.info["val_majority_rate"] + 0.2, clf.info
    path = tmp_path / "behaviour.pt"
    clf.save(path)
    again = R.BehaviourClassifier.load(path)
    assert np.array_equal(again.predict(va.arrays["dog"][:2]), clf.predict(va.arrays["dog"][:2]))
    all_w = load_windows(other, None, 300, 50)
    tracks = R.window_tracks(all_w, other, np.stack([all_w.arrays["dog"]] * 2))
    rep = R.score_tracks(clf, tracks)
    assert rep["events"] >= 3
    assert rep["fidelity"] == pytest.approx(1.0)
    assert rep["agreement"] == pytest.approx(1.0)
    with pytest.raises(R.ReactionError, match="not a behaviour classifier"):
        (tmp_path / "bad.pt").write_bytes(b"nope")
        R.BehaviourClassifier.load(tmp_path / "bad.pt")


def test_reaction_table_rows_and_ordering():
    """Table R: cells from a report, the 'IPMG has the highest fidelity' check (higher is
    better), and a report without a reaction table says why instead of failing."""
    from ipmg.tables import markdown, orderings, reaction_cells

    def rep(f: list[float]) -> dict:
        return {
            "fidelity": float(np.mean(f)),
            "fidelity_ci95": 0.05,
            "fidelity_per_seed": f,
            "agreement": 0.5,
            "agreement_ci95": 0.1,
            "per_modality": {"voice": {"fidelity": 0.4}, "both": {"fidelity": 0.7}},
        }

    rows = {
        "ipmg": reaction_cells(rep([0.8, 0.9])),
        "ipmg_no_audio": reaction_cells(rep([0.2, 0.3])),
        "dit": reaction_cells(rep([0.85, 0.95])),
    }
    assert rows["ipmg"]["fidelity_voice"]["mean"] == 0.4 and np.isnan(
        rows["ipmg"]["fidelity_gesture"]["mean"]
    )
    checks = {c["worse"]: c for c in orderings(rows, ["R"])}
    assert checks["ipmg_no_audio"]["holds"] and checks["ipmg_no_audio"]["significant"]
    assert not checks["dit"]["holds"]
    base = {
        "data": "d",
        "dogs": 1,
        "train_windows": 1,
        "val_windows": 1,
        "window": 300,
        "config": "c",
        "seeds": 2,
        "rows": rows,
        "tables": {"R": ["dit", "ipmg", "ipmg_no_audio"]},
        "checks": list(checks.values()),
    }
    md = markdown(
        {
            **base,
            "reaction": {
                "events": 9,
                "control_moments": 40,
                "classifier": {"val_accuracy": 0.97, "val_majority_rate": 0.4},
                "gt_per_word": {"sit": {"gt": 0.5, "gt_control": 0.0, "n": 4}},
            },
        }
    )
    assert (
        "| IPMG (Ours) | 0.85 ± 0.05 | 0.40 ± 0.00 | nan ± 0.00 | 0.70 ± 0.00 | 0.50 ± 0.10 |" in md
    )
    assert "ipmg (0.85) > dit (0.90) | **no**" in md
    md = markdown(
        {
            **base,
            "rows": {},
            "checks": [],
            "reaction_note": "reaction table skipped: no scorable command events",
        }
    )
    assert "reaction table skipped: no scorable command events" in md


def test_reports_are_strict_json() -> None:
    """A word the ground-truth dog never carried out has an undefined fidelity (NaN): the
    bundle manifest must still be JSON that serde_json reads (null, not NaN)."""
    import json

    from ipmg.runutil import strict_json

    rep = {"per_word": {"shake": {"n": 1, "fidelity": float("nan")}}, "ci": [0.1, float("inf")]}
    out = json.loads(json.dumps(strict_json(rep), allow_nan=False))
    assert out == {"per_word": {"shake": {"n": 1, "fidelity": None}}, "ci": [0.1, None]}


def test_per_session_events_for_the_timeline():
    """``per_session``: the scored events of each session in time order with what the viewer
    draws (gt and per-sample outcome), from a report's rows."""
    rep = {
        "rows": [
            {
                "session": "s2",
                "track": "s2",
                "word": "sit",
                "modality": "voice",
                "start": 9.0,
                "end": 9.5,
                "complied": True,
                "gt": 1.0,
                "gt_dominant": "sit",
                "gen": [1.0, 0.0],
                "gen_dominant": ["sit", "stand"],
            },
            {
                "session": "s1",
                "track": "s1",
                "word": "come",
                "modality": "both",
                "start": 4.0,
                "end": 4.6,
                "complied": True,
                "gt": 1.0,
                "gt_dominant": "walk",
                "gen": [0.0, 0.0],
                "gen_dominant": ["stand", "stand"],
            },
            {
                "session": "s2",
                "track": "s2",
                "word": "down",
                "modality": "gesture",
                "start": 2.0,
                "end": 2.4,
                "complied": False,
                "gt": 0.0,
                "gt_dominant": "stand",
                "gen": [0.0, 1.0],
                "gen_dominant": ["stand", "down"],
            },
        ]
    }
    ps = R.per_session(rep)
    assert sorted(ps) == ["s1", "s2"]
    assert [e["word"] for e in ps["s2"]] == ["down", "sit"]
    assert ps["s2"][1] == {
        "word": "sit",
        "start": 9.0,
        "end": 9.5,
        "modality": "voice",
        "gt": 1.0,
        "gen": [1.0, 0.0],
        "gt_dominant": "sit",
        "gen_dominant": ["sit", "stand"],
    }
    assert R.per_session({"rows": []}) == {}
