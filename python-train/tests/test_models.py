"""Model behaviour: the EMA quantizer, the tokenizers' shapes, the GPT's mask and KV cache."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny import tiny_config

from ipmg.config import model_config
from ipmg.models.gpt import IPMG, vocab_layout
from ipmg.models.tokenizer import EMAQuantizer, PetVAE, pet_from_dog_frame, pet_to_dog_frame, rot6d
from ipmg.system import System


def test_rot6d_matches_rodrigues() -> None:
    aa = torch.tensor(
        [[0.0, 0.0, np.pi / 2], [0.3, -0.2, 0.9], [0.0, 0.0, 0.0]], dtype=torch.float64
    )
    out = rot6d(aa)
    for a, o in zip(aa.numpy(), out.numpy()):
        th = np.linalg.norm(a)
        k = a / th if th > 0 else np.zeros(3)
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        r = np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx
        np.testing.assert_allclose(o, np.concatenate([r[:, 0], r[:, 1]]), atol=1e-7)


def test_ema_quantizer_nearest_codes_and_dead_code_reset() -> None:
    torch.manual_seed(0)
    vq = EMAQuantizer(16, 4, decay=0.5, dead_threshold=0.05)
    centres = torch.randn(4, 4) * 3
    vq.train()
    for _ in range(30):
        z = (centres[torch.randint(0, 4, (256,))] + 0.01 * torch.randn(256, 4)).t()[
            None
        ]  # (1, 4, 256)
        q, codes, losses = vq(z)
    # every used code sits on a cluster centre; the straight-through output equals the codebook entry
    used = codes.unique()
    d = torch.cdist(vq.embed[used], centres).min(1).values
    assert float(d.max()) < 0.05
    np.testing.assert_allclose(q.detach().numpy(), vq.lookup(codes).numpy(), atol=1e-6)
    vq.eval()
    _q, codes = vq(z)[:2]
    dist = torch.cdist(z[0].t().double(), vq.embed.double())
    chosen = dist.gather(1, codes[0][:, None])[:, 0]
    # nearest code up to float32 rounding of |z|^2 - 2 z.e + |e|^2 (|z|^2 ~ 30 here; ties between duplicates allowed)
    assert float((chosen**2 - dist.min(1).values ** 2).max()) < 3e-5
    assert float(losses["commit"]) < 1e-3
    # dead codes (never chosen) keep getting reset onto data, so none stays far from the data
    far = torch.cdist(vq.embed, centres).min(1).values
    assert float(far.max()) < 0.5


def test_tokenizer_shapes_and_bone_regressor() -> None:
    cfg = tiny_config()
    pv = PetVAE(model_config(cfg).petvae)
    x = torch.randn(3, 120, 20, 3) * 0.2
    codes = pv.encode({"pet": x})
    assert codes.shape == (3, 30) and codes.dtype == torch.int64
    with torch.no_grad():
        pet, bones = pv.decode(codes)
    assert pet.shape == (3, 120, 20, 3) and bones.shape == (3, 20)
    assert float(bones[:, 7].abs().max()) == 0.0 and float(bones.min()) >= 0.0


def test_dog_frame_round_trip_and_heading_invariance() -> None:
    torch.manual_seed(0)
    pet = torch.randn(2, 50, 20, 3) * 0.3
    pet[..., 7, :2] = 0.0  # the pet pose is relative to the withers ground point
    local, heading = pet_to_dog_frame(pet)
    assert heading.shape == (2, 50, 2)
    assert torch.allclose(heading.norm(dim=-1), torch.ones(2, 50), atol=1e-5)
    assert torch.allclose(
        pet_from_dog_frame(local, 3.0 * heading), pet, atol=1e-5
    )  # any heading length
    # the local pose does not depend on which way the dog faces; TailBase lies on -x
    th = torch.tensor(1.1)
    rot = torch.tensor(
        [[torch.cos(th), -torch.sin(th), 0.0], [torch.sin(th), torch.cos(th), 0.0], [0.0, 0.0, 1.0]]
    )
    local2, _ = pet_to_dog_frame(pet @ rot.T)
    assert torch.allclose(local, local2, atol=1e-5)
    assert float(local[..., 6, 1].abs().max()) < 1e-5 and float(local[..., 6, 0].max()) <= 0.0
    zero_local, zero_heading = pet_to_dog_frame(torch.zeros(1, 4, 20, 3))  # padding stays zero
    assert float(zero_local.abs().max()) == 0.0 and float(zero_heading.abs().max()) == 0.0
    cfg = tiny_config()
    cfg["petvae"]["frame"] = "dog"
    pv = PetVAE(model_config(cfg).petvae)
    assert pv.dims == {"pet": 60, "heading": 2}
    with torch.no_grad():
        out, _ = pv.decode(pv.encode({"pet": pet[:, :48]}))
    assert out.shape == (2, 48, 20, 3)


def _gpt(time_gpt: bool = False, **ab) -> tuple[IPMG, dict]:
    torch.manual_seed(1)
    cfg = tiny_config(time_gpt=time_gpt, **ab)
    g = IPMG(model_config(cfg)).eval()
    return g, cfg


def test_layout_numbers() -> None:
    cfg = tiny_config()
    lay = vocab_layout(cfg)
    assert lay["tokens_per_stream"] == 30 and lay["prefix_len"] == 90 and lay["seq_len"] == 151
    assert (
        lay["offsets"] == {"hand": 0, "body": 32, "transl": 64, "pet": 96}
        and lay["bos"] == 144
        and lay["vocab"] == 145
    )
    assert vocab_layout(tiny_config(body_only=True))["prefix_len"] == 30
    assert vocab_layout(tiny_config(hand_only=True))["prefix_streams"] == [
        "hand_left",
        "hand_right",
    ]


@pytest.mark.parametrize("time_gpt", [False, True], ids=["absolute", "time"])
def test_prefix_bidirectional_generated_causal_and_kv_cache_exact(time_gpt: bool) -> None:
    g, _cfg = _gpt(time_gpt=time_gpt)
    lay = g.layout
    b, p = 2, lay["prefix_len"]
    gen = torch.Generator().manual_seed(0)
    toks = torch.randint(0, lay["vocab"] - 1, (b, lay["seq_len"]), generator=gen)
    mel = torch.randn(b, 401, 80, generator=gen)
    with torch.no_grad():
        lt, lp = g(toks, mel)
        t2 = toks.clone()
        t2[:, p - 1] = (t2[:, p - 1] + 1) % 64  # last prefix token
        lt2, _ = g(t2, mel)
        t3 = toks.clone()
        t3[:, p + 20] = (t3[:, p + 20] + 1) % 64  # a generated token
        lt3, _lp3 = g(t3, mel)
    assert (
        float((lt2[:, 0] - lt[:, 0]).abs().max()) > 1e-4
    )  # the first prefix token sees the last one
    assert (
        float((lt3[:, : p + 20] - lt[:, : p + 20]).abs().max()) == 0.0
    )  # nothing before it changes
    assert float((lt3[:, p + 20 :] - lt[:, p + 20 :]).abs().max()) > 1e-4
    # KV cache: prefix pass, then one token at a time, equals the full forward
    with torch.no_grad():
        ck, cv = g.cross_memory(g.audio(mel))
        pk, pv = g.empty_past(b)
        a_t, a_p, pk, pv = g.step(toks[:, : p + 1], pk, pv, ck, cv)
        outs_t, outs_p = [a_t], [a_p]
        for i in range(p + 1, lay["seq_len"]):
            a_t, a_p, pk, pv = g.step(toks[:, i : i + 1], pk, pv, ck, cv)
            outs_t.append(a_t)
            outs_p.append(a_p)
    np.testing.assert_allclose(torch.cat(outs_t, 1).numpy(), lt.numpy(), atol=1e-5)
    np.testing.assert_allclose(torch.cat(outs_p, 1).numpy(), lp.numpy(), atol=1e-5)
    assert pk.shape == (2, b, 2, lay["seq_len"], 16)


def test_no_audio_ablation_ignores_audio_and_greedy_sampling_is_argmax() -> None:
    g, _cfg = _gpt(no_audio=True)
    assert g.audio is None and all(blk.cross is None for blk in g.blocks)
    n = g.layout["tokens_per_stream"]
    codes = {k: torch.randint(0, 32, (2, n)) for k in ("hand_left", "hand_right", "body")}
    t, p = g.sample(codes, None, top_k=1)
    assert t.shape == (2, n) and p.shape == (2, n)
    full = g.full_tokens({**codes, "transl": t, "pet": p})
    with torch.no_grad():
        lt, lp = g(full)
    pre = g.layout["prefix_len"]
    it = pre + 2 * torch.arange(n)
    assert torch.equal(lt[:, it].argmax(-1), t) and torch.equal(lp[:, it + 1].argmax(-1), p)


def test_seeded_sampling_is_reproducible() -> None:
    cfg = tiny_config()
    torch.manual_seed(0)
    s = System(cfg).eval()
    rng = np.random.default_rng(0)
    arr = {
        "body_rot": rng.normal(0, 0.3, (2, 120, 24, 3)).astype(np.float32),
        "body_pos": rng.normal(0, 0.3, (2, 120, 24, 3)).astype(np.float32),
        "hand_rot": rng.normal(0, 0.3, (2, 120, 2, 15, 3)).astype(np.float32),
        "hand_pos": rng.normal(0, 0.3, (2, 120, 2, 21, 3)).astype(np.float32),
        "mel": rng.normal(-8, 2, (2, 401, 80)).astype(np.float32),
    }
    a = s.generate(arr, samples=3, seed=5)
    b = s.generate(arr, samples=3, seed=5)
    c = s.generate(arr, samples=3, seed=6)
    assert a["pet_codes"].shape == (2, 3, 30) and a["dog"].shape == (2, 3, 120, 20, 3)
    assert np.array_equal(a["pet_codes"], b["pet_codes"]) and not np.array_equal(
        a["pet_codes"], c["pet_codes"]
    )


def test_time_positions_put_each_token_at_its_frames_and_bias_by_time_distance() -> None:
    g, cfg = _gpt(time_gpt=True)
    lay = g.layout
    times, streams = lay.position_times(cfg["data"]["window"])
    p, n, down = lay["prefix_len"], lay["tokens_per_stream"], lay.pet_downsampling
    # prefix streams hand_left, hand_right, body: token k of each covers frames [4k, 4k + 4)
    assert times[0] == times[n] == times[2 * n] == 0.5 * down and times[n - 1] == (n - 0.5) * down
    assert streams[:p] == [0] * n + [1] * n + [2] * n and streams[p] == 3  # BOS
    pt, pp = lay.generated_positions()
    assert [times[i] for i in pt] == [times[i] for i in pp] == times[2 * n : 3 * n]
    assert {streams[i] for i in pt} == {4} and {streams[i] for i in pp} == {5}
    # self-attention bias: 0 for the same time, -slope * frames apart, the last head unbiased
    b_self, b_audio = g.time_bias(0, lay["seq_len"], audio_len=g.config.audio_frames // 4)
    slopes = (g.slopes * 30).tolist()
    assert slopes[0] == pytest.approx(4.0) and slopes[-1] == 0.0 and slopes == sorted(slopes)[::-1]
    q, k = pp[10], 2 * n + 4  # pet_10 and body_4: 6 tokens = 24 frames = 0.8 s apart
    assert float(b_self[0, q, k]) == pytest.approx(-4.0 * 0.8, rel=1e-5)
    assert float(b_self[0, q, 2 * n + 10]) == 0.0 and float(b_self[-1, q, k]) == 0.0
    # audio memory frame a covers window / A frames: the nearest one to pet_10 is unbiased-ish
    a_len = b_audio.shape[-1]
    centre = (torch.arange(a_len) + 0.5) * cfg["data"]["window"] / a_len
    nearest = int((centre - times[q]).abs().argmin())
    assert int(b_audio[0, q].argmax()) == nearest


def test_code_embeddings_follow_the_codebook_and_corruption_spares_prefix_and_targets() -> None:
    g, _cfg = _gpt(time_gpt=True)
    lay = g.layout
    books = {
        k: torch.randn(lay.sizes[k], d)
        for k, d in (("hand", 8), ("body", 8), ("transl", 8), ("pet", 8))
    }
    books["pet"][5] = books["pet"][7]  # two codes with one codebook vector
    with torch.no_grad():
        g.tok.weight.zero_()  # only the code-vector part left
    g.set_code_vectors(books)
    tab = g.embedding_table()
    off = lay.offsets["pet"]
    assert torch.equal(tab[off + 5], tab[off + 7]) and not torch.equal(tab[off + 5], tab[off + 6])
    x = torch.randn(1, 3, g.width)
    _lt, lp = g.logits(x, tab)  # tied heads: equal embeddings, equal logits
    assert torch.equal(lp[..., 5], lp[..., 7])
    toks = torch.arange(lay.seq_len)[None].repeat(64, 1) % (lay.vocab - 1)
    pt, pp = lay.generated_positions()
    torch.manual_seed(3)
    c = g.corrupted(toks, pt, pp, 0.5)
    changed = c != toks
    assert not changed[:, : lay.prefix_len + 1].any()  # human prefix and BOS untouched
    frac = float(changed.float().mean() * lay.seq_len / (len(pt) + len(pp)))
    assert 0.15 < frac < 0.35  # tau ~ U(0, 0.5): a quarter of the generated inputs on average
    for pos, kind in ((pt, "transl"), (pp, "pet")):  # random codes of their own vocabulary
        new = c[:, pos][changed[:, pos]] - lay.offsets[kind]
        assert int(new.min()) >= 0 and int(new.max()) < lay.sizes[kind]


def test_guidance_zero_is_the_null_condition_and_one_is_plain_sampling() -> None:
    """``l_u + w (l_c - l_u)``: w = 1 samples exactly as without guidance; w = 0 is greedy
    decoding of the null condition (prefix all BOS, silent audio), step by step by hand."""
    g, _cfg = _gpt(time_gpt=True)
    n = g.layout["tokens_per_stream"]
    gen = torch.Generator().manual_seed(3)
    codes = {
        k: torch.randint(0, 32, (2, n), generator=gen) for k in ("hand_left", "hand_right", "body")
    }
    mel = torch.randn(2, 401, 80, generator=gen)
    silence = torch.full_like(mel, -23.0)
    t1, p1 = g.sample(codes, mel, top_k=1)
    tw, pw = g.sample(codes, mel, top_k=1, guidance=1.0, null_audio=silence)
    assert torch.equal(t1, tw) and torch.equal(p1, pw)
    t0, p0 = g.sample(codes, mel, top_k=1, guidance=0.0, null_audio=silence)
    lay = g.layout
    off = lay["offsets"]
    with torch.no_grad():
        pre = torch.full((2, lay["prefix_len"] + 1), lay["bos"], dtype=torch.long)
        ck, cv = g.cross_memory(g.audio(silence))
        pk, pv = g.empty_past(2)
        lt, lp, pk, pv = g.step(pre, pk, pv, ck, cv)
        want_t, want_p = [], []
        for _ in range(n):
            c = lt[:, -1].argmax(-1)
            want_t.append(c)
            lt, lp, pk, pv = g.step((c + off["transl"])[:, None], pk, pv, ck, cv)
            c = lp[:, -1].argmax(-1)
            want_p.append(c)
            lt, lp, pk, pv = g.step((c + off["pet"])[:, None], pk, pv, ck, cv)
    assert torch.equal(t0, torch.stack(want_t, 1)) and torch.equal(p0, torch.stack(want_p, 1))
    _t3, p3 = g.sample(codes, mel, top_k=1, guidance=3.0, null_audio=silence)
    assert not torch.equal(p3, p1), "a guidance weight of 3 changes greedy decoding"
    try:
        g.sample(codes, mel, guidance=2.0)
    except ValueError as e:
        assert "null_audio" in str(e)
    else:
        raise AssertionError("guided sampling without the silence features must be refused")


def test_null_prefix_replaces_only_the_human_tokens_of_flagged_windows() -> None:
    g, _cfg = _gpt(time_gpt=True)
    lay = g.layout
    toks = torch.randint(0, lay["vocab"] - 1, (3, lay["seq_len"]))
    out = g.nulled(toks, torch.tensor([False, True, False]))
    p = lay["prefix_len"]
    assert torch.equal(out[0], toks[0]) and torch.equal(out[2], toks[2])
    assert bool((out[1, :p] == lay["bos"]).all()) and torch.equal(out[1, p:], toks[1, p:])


def test_response_weights_cover_each_command_and_its_response(dataset, monkeypatch) -> None:
    """Loss weights from the sessions' commands: ``weight`` on the tokens whose frames meet
    [start, end + 4 s], 1 elsewhere (8 s sessions hold no command: one is given here)."""
    from ipmg.config import ModelConfig
    from ipmg.evaluation import reaction
    from ipmg.train import response_token_weights
    from ipmg.windows import load_windows

    cmds = [{"word": "sit", "start": 1.0, "end": 1.5}]
    monkeypatch.setattr(reaction, "_session_commands", lambda root: cmds)
    cfg = tiny_config()
    w = load_windows(dataset, "train", 120, 60, "gt")
    lay = ModelConfig.from_dict(cfg).layout
    d = lay.pet_downsampling
    n_pet = 120 // d
    tw = response_token_weights(w, dataset, 5.0, lay)
    assert tw["token_weight"].shape == (len(w), n_pet)
    for i, m in enumerate(w.meta):
        a = 30 - m["start"]  # frames [30, 165) of the session: 1 s .. 1.5 s + 4 s
        b = 165 - m["start"]
        want = np.array([5.0 if j * d < b and (j + 1) * d > a else 1.0 for j in range(n_pet)])
        np.testing.assert_array_equal(tw["token_weight"][i], want, err_msg=str(m))
    assert (tw["token_weight"] == 5.0).any()


def test_conv_audio_encoder_starts_as_the_linear_one_and_sees_half_a_second() -> None:
    """``audio.encoder = "conv"``: zero-initialised residual blocks (a fine-tune from a linear
    model starts from its function); once trained, a feature frame moves memory frames within
    the receptive field (32 feature frames = 8 memory frames at pool 4) and none beyond."""
    from ipmg.models.gpt import AudioProjection

    torch.manual_seed(0)
    lin = AudioProjection(80, 32, 4, 200, "linear")
    conv = AudioProjection(80, 32, 4, 200, "conv")
    conv.load_state_dict(lin.state_dict(), strict=False)
    x = torch.randn(2, 400, 80)
    with torch.no_grad():
        np.testing.assert_allclose(conv(x).numpy(), lin(x).numpy(), atol=1e-6)
        for blk in [*conv.temporal, conv.temporal_post]:
            torch.nn.init.normal_(blk.c2.weight, std=0.1)
        y = conv(x)
        x2 = x.clone()
        x2[:, 200] += 5.0  # feature frame 200 -> memory frame 50
        d = (conv(x2) - y).abs().amax(dim=(0, 2))  # (A,)
    assert float(d[50]) > 1e-3 and float(d[46:55].min()) > 0
    assert float(d[:40].max()) == 0.0 and float(d[61:].max()) == 0.0


def test_command_loss_labels_follow_the_conditions_and_train_the_heads(
    dataset, monkeypatch
) -> None:
    """``gpt.command_aux``: per-frame labels from the sessions' commands (voice / gesture /
    every modality, now and over the response window); the loss adds the heads' CE, left out
    for windows with neither human nor audio; a few steps on one batch lower it."""
    from ipmg.evaluation import reaction
    from ipmg.models.gpt import COMMAND_WORDS
    from ipmg.train import command_labels
    from ipmg.windows import load_windows

    cmds = [
        {"word": "sit", "start": 1.0, "end": 1.5, "modality": "voice"},
        {"word": "down", "start": 2.0, "end": 2.5, "modality": "gesture"},
        {"word": "good dog", "start": 3.0, "end": 3.5, "modality": "voice"},
    ]
    monkeypatch.setattr(reaction, "_session_commands", lambda root: cmds)
    w = load_windows(dataset, "train", 120, 60, "gt")
    lab = command_labels(w, dataset)
    i = next(k for k, m in enumerate(w.meta) if m["start"] == 0)
    sit, down = COMMAND_WORDS.index("sit") + 1, COMMAND_WORDS.index("down") + 1
    assert (lab["cmd_now"][i, 30:45] == sit).all() and lab["cmd_now"][i, 29] == 0
    assert lab["cmd_now"][i, 45] == 0 and (lab["cmd_now_voice"][i, 60:75] == 0).all()
    assert (lab["cmd_now_gesture"][i, 60:75] == down).all()
    assert (lab["cmd_now_gesture"][i, 30:45] == 0).all()
    assert (lab["cmd_resp"][i, 30:60] == sit).all()  # 1 s .. 1.5 s + 4 s, later commands win
    assert (lab["cmd_resp"][i, 60:] == down).all()  # 'good dog' is no command word
    from ipmg.config import from_dict

    cfg = tiny_config()
    cfg["gpt"]["command_aux"] = 1.0
    cfg["audio"]["encoder"] = "conv"
    mc = model_config(from_dict(cfg))
    torch.manual_seed(0)
    g = IPMG(mc)
    assert g.command_head is not None and g.audio_command_head is not None
    n = g.layout["tokens_per_stream"]
    b = 4
    codes = {
        k: torch.randint(0, 32, (b, n))
        for k in ("hand_left", "hand_right", "body", "transl", "pet")
    }
    t = 120
    for k, v in lab.items():
        codes[k] = torch.as_tensor(v[[i] * b, :t])
    codes["audio_off"] = torch.tensor([False, True, False, True])
    codes["null_prefix"] = torch.tensor([False, False, True, True])
    mel = torch.randn(b, mc.audio_frames, 80)
    tm = torch.ones(b, n)
    opt = torch.optim.Adam(g.parameters(), lr=3e-3)
    first = None
    for _ in range(30):
        loss, parts = g.loss(codes, mel, tm)
        first = float(parts["ce_command"]) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert {"ce_command", "ce_command_audio", "acc_command_pet"} <= set(parts)
    assert float(parts["ce_command"]) < 0.5 * first
