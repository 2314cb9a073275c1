"""The typed model config (``ipmg.config.ModelConfig``): defaults, the token layouts, type errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from tiny import tiny_config

from ipmg.config import (
    CONFIG_DIR,
    DEFAULTS,
    AudioConfig,
    GPTConfig,
    HandConfig,
    PetVAEConfig,
    TokenizerConfig,
    load_config,
    model_config,
)
from ipmg.models.gpt import vocab_layout


def test_dataclass_defaults_are_the_config_defaults() -> None:
    d = DEFAULTS
    assert d["petvae"]["codebook"] == PetVAEConfig().codebook == 1024
    assert d["body"]["codebook"] == TokenizerConfig().codebook == 512
    assert d["hand"]["both"] is HandConfig().both is False
    assert d["petvae"]["mults"] == [1, 2, 4, 4] and d["petvae"]["down"] == [2, 2, 1, 1]
    assert list(d["petvae"]) == [f.name for f in dataclasses.fields(PetVAEConfig)]
    assert list(d["gpt"]) == [f.name for f in dataclasses.fields(GPTConfig)]
    assert list(d["audio"]) == [f.name for f in dataclasses.fields(AudioConfig)]


@pytest.mark.parametrize(
    "name", sorted(p.stem for p in CONFIG_DIR.glob("*.toml") if "_" not in p.stem)
)
def test_every_config_file_has_a_model_config(name: str) -> None:
    cfg = load_config(name)
    mc = model_config(cfg)
    assert mc.name == cfg["name"] and mc.window == cfg["data"]["window"]
    assert mc.gpt.head_dim * mc.gpt.heads == mc.gpt.width
    for t in ("petvae", "body", "hand", "transl"):
        assert list(mc.tokenizer(t).down) == cfg[t]["down"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        mc.gpt.layers = 1  # type: ignore[misc]


def test_the_375_and_525_layouts() -> None:
    lay = model_config(load_config("paper")).layout
    assert (lay.name, lay.prefix_len, lay.seq_len, lay.pet_per_transl) == ("375", 225, 376, 1)
    assert lay.prefix_streams == ["hand_left", "hand_right", "body"] and not lay.joint_hands
    assert (lay.pet_downsampling, lay.transl_downsampling) == (4, 4)
    assert lay.offsets == {"hand": 0, "body": 512, "transl": 1024, "pet": 1536}
    assert lay.bos == 2560 and lay.vocab == 2561
    l525 = model_config(load_config("paper", ["layout=525"])).layout
    assert (l525.name, l525.prefix_len, l525.seq_len, l525.generated) == (
        "525",
        300,
        526,
        ["transl", "pet", "pet"],
    )
    assert l525.joint_hands and (l525.pet_downsampling, l525.transl_downsampling) == (2, 4)
    # the dict view the scripts use, and the manifest section
    assert (
        lay["prefix_len"] == 225 and vocab_layout(load_config("paper")).to_dict() == lay.to_dict()
    )
    man = l525.manifest()
    assert man["name"] == "525" and man["layout"][:2] == ["hands[0..150)", "body[0..150)"]
    assert man["layout"][-1] == "transl_t then pet_2t..pet_2t+1 for t in 0..75"
    with pytest.raises(KeyError):
        lay["joint_hands"]


def test_ablations_shape_the_prefix() -> None:
    assert model_config(tiny_config(body_only=True)).layout.prefix_streams == ["body"]
    assert not model_config(tiny_config(no_audio=True)).use_audio


def test_wrong_types_are_refused_with_the_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[gpt]\nlayers = 2.5\n")
    with pytest.raises(
        ValueError, match=r"bad\.toml: config key `gpt\.layers` must be an integer, got 2\.5"
    ):
        load_config(bad)
    with pytest.raises(ValueError, match="`ablation.no_audio` must be true or false"):
        load_config("small", ["ablation.no_audio=1"])
    with pytest.raises(ValueError, match="`petvae.down` must be a list of integers"):
        load_config("small", ["petvae.down=2"])
    assert load_config("small", ["gpt.lr=1"])["gpt"]["lr"] == 1  # an integer is a number
    assert load_config("small", ["layout=525"])["layout"] == "525"


@pytest.mark.parametrize(
    "name", sorted(p.stem for p in CONFIG_DIR.glob("*.toml") if "_" not in p.stem)
)
def test_every_model_config_has_tables_configs_with_small_keys(name: str) -> None:
    """`ipmg tables --config NAME` finds its evaluator and baseline configs, and they set the
    same keys as small's (a missing one would silently take a default)."""
    from ipmg.config import load_section_config

    for prefix in ("eval", "baseline"):
        got, ref = load_section_config(name, prefix), load_section_config("small", prefix)
        assert sorted(got) == sorted(ref)
        for section in ref:
            assert sorted(got[section]) == sorted(ref[section]), (prefix, name, section)
