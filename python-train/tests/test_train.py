"""Training end to end on a tiny config: the run folder, learning, export of the trained run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from tiny import tiny_config

from ipmg.cli import main as cli_main
from ipmg.config import load_config, parse_override
from ipmg.system import System, load_system
from ipmg.train import set_stats, tokenizer_errors, train
from ipmg.windows import load_windows


def test_configs_load_and_reject_typos(tmp_path: Path) -> None:
    paper = load_config("paper")
    assert (
        paper["gpt"]["layers"] == 6 and paper["gpt"]["width"] == 512 and paper["gpt"]["ffn"] == 2048
    )
    assert (
        paper["petvae"]["codebook"] == 1024
        and paper["petvae"]["mults"] == [1, 2, 4, 4]
        and paper["petvae"]["base"] == 128
    )
    assert load_config("small", ["ablation.no_audio=true"])["ablation"]["no_audio"] is True
    assert parse_override("gpt.layers=3") == {"gpt": {"layers": 3}}
    bad = tmp_path / "bad.toml"
    bad.write_text("[gpt]\nlayrs = 2\n")
    try:
        load_config(bad)
    except ValueError as e:
        assert "bad.toml: unknown config key `gpt.layrs`" in str(e)
    else:
        raise AssertionError("typo accepted")


def test_train_writes_a_run_folder_and_learns(tmp_path: Path, dataset: Path) -> None:
    cfg = tiny_config()
    cfg["petvae"]["epochs"] = 30
    cfg["transl"]["epochs"] = 30
    cfg["train"]["log_every"] = 1
    w = load_windows(dataset, None, 120, 60)
    torch.manual_seed(0)
    untrained = System(cfg)
    set_stats(untrained, w)
    before = tokenizer_errors(untrained, w, "cpu")
    run = tmp_path / "run"
    m = train(cfg, dataset, run, quiet=True)
    for f in (
        "config.toml",
        "run.json",
        "metrics.json",
        "log.jsonl",
        "model.pt",
        "stats.json",
        "checkpoints/petvae.pt",
        "checkpoints/gpt.pt",
    ):
        assert (run / f).exists(), f
    assert json.loads((run / "metrics.json").read_text())["train_windows"] == m["train_windows"] > 0
    after = tokenizer_errors(load_system(run), w, "cpu")
    # training through the quantizer must at least halve the PetVAE and translation errors
    assert after["pet_mpjpe_mm"] < 0.5 * before["pet_mpjpe_mm"], (before, after)
    assert after["transl_mm"] < 0.5 * before["transl_mm"], (before, after)
    assert np.isfinite(m["gpt_val"]["val_ce_pet"]) and m["gpt_val"]["val_ce_pet"] < np.log(48) + 0.5
    # same seed, same result
    a = train(cfg, dataset, tmp_path / "run2", quiet=True, stages=("transl",))
    b = train(cfg, dataset, tmp_path / "run3", quiet=True, stages=("transl",))
    assert (
        a["transl_train"]["loss"] == b["transl_train"]["loss"]
        and a["tokenizers_val"] == b["tokenizers_val"]
    )
    # the CLI exports the trained run
    assert (
        cli_main(
            ["export", "--run", str(run), "--out", str(tmp_path / "bundle"), "--no-torchscript"]
        )
        == 0
    )
    assert (tmp_path / "bundle" / "manifest.json").exists()
    card = (tmp_path / "bundle" / "MODEL_CARD.md").read_text()
    assert (
        f"| PetVAE reconstruction MPJPE (mm) | {m['tokenizers_val']['pet_mpjpe_mm']:.1f} |" in card
    )
    png = (tmp_path / "bundle" / "training.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR"
    assert int.from_bytes(png[16:20], "big") == 5 * 240 and int.from_bytes(png[20:24], "big") == 180
    assert (
        cli_main(
            [
                "train",
                "--config",
                "small",
                "--data",
                str(tmp_path / "nope"),
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )


def test_one_cycle_schedule_survives_tiny_runs() -> None:
    from ipmg.runutil import MIN_SCHEDULE_STEPS, one_cycle

    # torch's OneCycleLR alone divides by zero at exactly 10 steps (pct_start 0.1)
    for steps in (1, 3, 10, 11, 500):
        opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
        sched = one_cycle(opt, 1e-3, steps)
        assert sched.total_steps == max(MIN_SCHEDULE_STEPS, steps)
        lrs = []
        for _ in range(steps):
            opt.step()
            sched.step()
            lrs.append(opt.param_groups[0]["lr"])
        assert all(np.isfinite(lrs)) and max(lrs) <= 1e-3 + 1e-12


def test_translation_in_the_window_frame(tmp_path: Path, dataset: Path) -> None:
    """``transl.frame = "window"``: a dog that stays put is one constant input while the human
    walks; decoding puts the dog back where it was; a pelvis-frame run fine-tunes into it only
    with the translation tokenizer retrained."""
    w = load_windows(dataset, None, 120, 60)
    a = {k: torch.as_tensor(v[:2]) for k, v in w.arrays.items()}
    # a dog standing at (1, 2) m while the pelvis walks 1 m/s along x
    t = a["transl"].shape[1]
    pelvis = torch.zeros(2, t, 2)
    pelvis[..., 0] = torch.arange(t) / 30.0
    a["body_pos"] = a["body_pos"].clone()
    a["body_pos"][:, :, 0, :2] = pelvis
    a["transl"] = torch.tensor([1.0, 2.0]) - pelvis
    stay = System.transl_input(a, "window")["transl"]
    assert torch.allclose(stay, torch.tensor([1.0, 2.0]).expand_as(stay), atol=1e-6)
    assert torch.allclose(System.transl_input(a, "pelvis")["transl"], a["transl"])

    base = tiny_config()
    base["transl"]["epochs"] = 30
    run = tmp_path / "pelvis"
    train(base, dataset, run, quiet=True)
    cfg = tiny_config()
    cfg["transl"]["epochs"] = 30
    cfg["transl"]["frame"] = "window"
    # the init's translation codes mean withers - pelvis: the GPT alone cannot switch frames
    try:
        train(cfg, dataset, tmp_path / "bad", quiet=True, stages=("gpt",), init=run, finetune=True)
    except ValueError as e:
        assert "transl.frame" in str(e) and "--stages transl,gpt" in str(e)
    else:
        raise AssertionError("a pelvis-frame tokenizer accepted for transl.frame = window")
    m = train(
        cfg,
        dataset,
        tmp_path / "window",
        quiet=True,
        stages=("transl", "gpt"),
        init=run,
        finetune=True,
    )
    s = load_system(tmp_path / "window")
    assert s.config.transl.frame == "window"
    # the decoded translation is the canonical withers position, within the tokenizer's error
    full = {k: torch.as_tensor(v) for k, v in w.arrays.items()}
    codes = s.dog_codes(full)
    dec = s.decode(codes["pet"], codes["transl"], full["body_pos"])
    withers = full["transl"] + full["body_pos"][:, :, 0, :2]  # (B,T,2)
    err = (dec["dog"][:, :, 7, :2] - withers).norm(dim=-1)
    mask = full["mask"] > 0
    assert float(err[mask].mean()) * 1000 < 2.0 * m["tokenizers_val"]["transl_mm"] + 60.0
    assert m["tokenizers_val"]["transl_mm"] < 150.0, m["tokenizers_val"]


def test_translation_smoothing_is_inside_the_decoder() -> None:
    """``transl.smooth_frames``: the decoded translation is the raw decoder output convolved
    with a normalised Gaussian (a constant stays constant, a step is spread over +-3 sigma,
    the mean is kept), and the exported decoder module is the same function."""
    from ipmg.export import TranslDecoder
    from ipmg.system import gaussian_smooth

    x = torch.zeros(1, 40, 2)
    x[:, 20:] = 1.0  # a 1 m step at frame 20
    y = gaussian_smooth(x, 2.0)
    assert torch.allclose(gaussian_smooth(torch.ones(1, 40, 2), 2.0), torch.ones(1, 40, 2))
    assert abs(float(y[0, 19, 0]) - 0.4) < 0.1 and abs(float(y[0, 20, 0]) - 0.6) < 0.1
    assert float(y[0, 13, 0]) < 1e-3 and float(y[0, 26, 0]) > 1 - 1e-3
    assert torch.equal(gaussian_smooth(x, 0.0), x)
    cfg = tiny_config()
    cfg["transl"]["smooth_frames"] = 2.0
    s = System(cfg).eval()
    codes = torch.randint(0, 32, (2, 30))
    raw = s.transl.denorm("transl", s.transl.decode_norm(codes)["transl"])
    with torch.no_grad():
        assert torch.allclose(s.decode_transl(codes), gaussian_smooth(raw, 2.0))
        assert torch.allclose(TranslDecoder(s)(codes), gaussian_smooth(raw, 2.0))


def test_along_heading_keeps_travel_along_the_spine_and_drops_the_slide() -> None:
    """``transl.along_heading``: a dog facing +x that the decoder moves 1 cm/frame along x and
    1 cm/frame along y ends 10 cm along x (the sideways slide gone); a dog moving straight
    ahead is left exactly where the decoder put it; the system's decode applies it."""
    from ipmg.system import along_heading

    t = 11
    pet = torch.zeros(1, t, 20, 3)
    pet[..., 6, 0] = -0.3  # TailBase 0.3 m behind the withers: heading +x
    off = torch.zeros(1, t, 2)
    off[0, :, 0] = torch.arange(t) * 0.01
    straight = along_heading(off, pet)
    assert torch.allclose(straight, off, atol=1e-7)
    off[0, :, 1] = torch.arange(t) * 0.01
    moved = along_heading(off, pet)
    assert abs(float(moved[0, -1, 0]) - 0.10) < 1e-6 and abs(float(moved[0, -1, 1])) < 1e-7
    # the heading turns to +y at frame 6: 5 steps keep x, the 5 -> 6 step (heading (1, 1)/sqrt 2)
    # is kept whole, the last 4 keep y
    pet[0, 6:, 6, :2] = torch.tensor([0.0, -0.3])
    turned = along_heading(off, pet)
    assert abs(float(turned[0, -1, 0]) - 0.06) < 1e-6
    assert abs(float(turned[0, -1, 1]) - 0.05) < 1e-6
    cfg = tiny_config()
    cfg["transl"]["frame"] = "window"
    cfg["transl"]["along_heading"] = True
    s = System(cfg).eval()
    codes = (torch.randint(0, 32, (2, 30)), torch.randint(0, 32, (2, 30)))
    dec = s.decode(*codes, torch.zeros(2, 300, 24, 3))
    w = dec["dog"][:, :, 7, :2]  # (2,T,2) withers floor position
    h = torch.nn.functional.normalize(dec["pet"][:, :, 7, :2] - dec["pet"][:, :, 6, :2], dim=-1)
    hm = torch.nn.functional.normalize(h[:, 1:] + h[:, :-1], dim=-1)
    step = w[:, 1:] - w[:, :-1]
    lateral = step[..., 0] * hm[..., 1] - step[..., 1] * hm[..., 0]
    assert float(lateral.abs().max()) < 1e-5
    # the combine contract still holds (window frame: dog = pet + (transl, 0))
    assert torch.allclose(
        dec["dog"][..., :2], dec["pet"][..., :2] + dec["transl"][:, :, None], atol=1e-6
    )
