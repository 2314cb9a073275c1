"""A tiny config for fast tests (same code paths as `small` / `paper`)."""

from ipmg.config import from_dict

_TOK = {
    "base": 8,
    "mults": [1, 2],
    "down": [2, 2],
    "res_blocks": 1,
    "code_dim": 8,
    "codebook": 32,
    "epochs": 2,
    "batch": 4,
    "lr": 3e-3,
    "beta_warmup_epochs": 1,
}


def tiny_config(time_gpt: bool = False, **ablation) -> dict:
    """The tiny config; ``time_gpt``: the GPT of small / medium / paper (time positions, code
    embeddings, input corruption)."""
    gpt_time = {"positions": "time", "code_embeddings": True, "corrupt": 0.5} if time_gpt else {}
    return from_dict(
        {
            "name": "tiny",
            "data": {"window": 120, "stride": 60},
            "petvae": dict(_TOK, codebook=48),
            "body": dict(_TOK),
            "hand": dict(_TOK),
            "transl": dict(_TOK),
            "gpt": {
                "layers": 2,
                "heads": 2,
                "width": 32,
                "ffn": 64,
                "epochs": 2,
                "batch": 4,
                "dropout": 0.0,
                **gpt_time,
            },
            "ablation": {k: bool(v) for k, v in ablation.items()},
            "train": {"log_every": 1000},
        }
    )
