"""The co-training preset trains the plasticine preset's network: configs/learn/cotrain.yaml (the
cotrain_ratio sweep's base, the demo's training) and configs/learn/plasticine.yaml (Fig. 2, and
bench/reproduce.py's Fig. 4) once drifted apart (summed relations, exponential decay, no history),
so the README's co-training sweep trained another model than the reproduced figure."""
from __future__ import annotations

from crosshand.core.config import config_to_dict, load_config
from crosshand.core.paths import REPO_ROOT
from crosshand.learn.train.config import TrainConfig


def _load(name: str) -> dict:
    return config_to_dict(load_config(TrainConfig, str(REPO_ROOT / "configs" / "learn" / name), []))


def test_cotrain_preset_has_the_plasticine_presets_model_optimiser_and_inputs():
    co, pl = _load("cotrain.yaml"), _load("plasticine.yaml")
    assert co["model"] == pl["model"]
    assert co["optim"] == pl["optim"]
    for key in ("history", "noise_std", "rotate_z", "val_fraction"):
        assert co["data"][key] == pl["data"][key], key
    # what makes it a co-training preset: measured sources at a ratio, clouds resampled
    assert {s["domain"] for s in co["data"]["sources"]} == {"sim", "real"}
    assert co["data"]["cotrain_ratio"] == 1.0 and co["data"]["resample_points"] > 0
