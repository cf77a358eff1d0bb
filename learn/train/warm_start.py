"""Warm start: a new run that begins from the weights of a checkpoint (`init_from`).

    crosshand train --config configs/learn/push.yaml init_from=runs/push/checkpoints/best.pt \
        run_dir=runs/push_finetune data.sources='[...]'

A fine-tune, not a resume: the network's weights and its normalisation statistics (the RMS
displacements it was trained to read, stored as buffers in the state dict) come from the
checkpoint; the optimiser, learning-rate schedule, epoch counter and early stopping start afresh,
on this run's data. The statistics are kept rather than recomputed on the new data because the
weights only make sense in the units they were trained in.

The model config must be the checkpoint's (a different architecture has other weights, and a
different base or radius would silently change what the weights mean): anything else is refused in
one line naming the differing keys, before the run folder is touched. Once the run has written its
own last.pt, a re-run resumes from that (init_from is part of the run's config, so a re-run with
another init_from is another run and refused like any config change).
"""
from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.learn.checkpoint import read_checkpoint
from crosshand.learn.model.particle_model import WorldModelConfig, feature_spec


def model_config_differences(checkpoint_config: dict, cfg: WorldModelConfig) -> list[str]:
    """`key (checkpoint value -> config value)` for every model key that differs, sorted by key; a
    key the checkpoint lacks (written before the option existed) counts as its default."""
    old = {**asdict(WorldModelConfig()), **checkpoint_config}
    new = asdict(cfg)
    return [f"model.{k} ({old.get(k)!r} in the checkpoint, {new.get(k)!r} here)"
            for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def model_config_of(path: str) -> WorldModelConfig:
    """The model config of a checkpoint, to set as a fine-tune's `model` (cfg.model = ...), so that
    init_from=path is accepted whatever preset the rest of the config comes from."""
    stored = dict(read_checkpoint(path)["model_config"])
    unknown = sorted(set(stored) - set(asdict(WorldModelConfig())))
    if unknown:
        raise SchemaError(f"{path}: model_config has keys this code does not know: {unknown}")
    return WorldModelConfig(**stored)


def read_initial_weights(path: str, cfg: WorldModelConfig) -> dict:
    """The payload of the checkpoint a run starts from; ConfigError when its model is not `cfg`."""
    payload = read_checkpoint(path)  # SchemaError (one line) for a missing or foreign file
    diff = model_config_differences(payload["model_config"], cfg)
    if diff:
        shown = "; ".join(diff[:4]) + (f" and {len(diff) - 4} more" if len(diff) > 4 else "")
        raise ConfigError(f"init_from {path}: the checkpoint's model differs from this run's: {shown}; set the "
                          f"model keys as in the checkpoint (its config.yaml), or init_from='' to train from scratch")
    if payload.get("feature_spec") != feature_spec(cfg):
        raise ConfigError(f"init_from {path}: the checkpoint's input features differ from this code's for the same "
                          f"model config (written by {payload.get('code_version')}): retrain it with this code")
    return payload


def describe(path: str, payload: dict) -> dict:
    """What summary.json records about the warm start."""
    ts = payload.get("training_state") or {}
    return {"path": str(Path(path)), "stats": payload.get("stats"), "epoch": ts.get("epoch"),
            "code_version": payload.get("code_version")}
