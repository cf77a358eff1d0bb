"""Checkpoints that describe themselves: a world model loads from the file alone.

Planning with a checkpoint (the API the planner uses; stable):

    model = load_world_model("runs/push/checkpoints/best.pt", device="cuda")   # eval mode
    pred = model.rollout_samples(obj_pos, hand_pos, hand_disps, obj_hist=None)
        obj_pos    [No, 3] m           object particles now
        hand_pos   [Nh, 3] m           hand particles now (forward kinematics of q_t)
        hand_disps [S, H, Nh, 3] m     per candidate sequence and step: Phi(q_{t+k+1}) - Phi(q_{t+k})
        obj_hist   [No, k, 3] m        the last k object displacements, newest first (k =
                                       model.cfg.history; zeros when omitted)
        -> pred    [S, H, No, 3] m     object particles after each step of each candidate

All S candidates are one flat graph (one network call per step, H calls in all); a candidate whose
prediction turns non-finite is NaN from then on while the others go on.

Payload (plain dicts, lists, numbers, strings and tensors, so ``torch.load(weights_only=True)``
reads it without executing code):

    format, format_version        "crosshand.world_model", 1
    model_class, model_config     how to rebuild the network (WorldModelConfig fields)
    feature_spec                  input/output feature names; checked against the code on load
    stats                         normalisation statistics (also inside state_dict as buffers)
    state_dict                    weights
    train_config                  the resolved training config (a dict; no file needed)
    dataset                       schema version(s) of the episode files, sources and proportions;
                                  hand_points: hand particles kept per episode (0: all; absent in
                                  checkpoints written before it was recorded)
    code_version                  crosshand version and git commit (if known)
    training_state (last.pt only) epoch, optimiser/scaler state, best metric, early-stopping count
    parallel (optional)           world size, backend, effective batch and learning rate of the run

The weights are always the unwrapped model's (no DDP ``module.`` prefix): a checkpoint of an
N-process run loads on one device and vice versa; a state dict saved from a wrapper elsewhere
(keys ``module.*``) is accepted too, the prefix stripped on load.

Writes are atomic (temporary file in the same directory, then os.replace), so a kill never
leaves a truncated checkpoint behind.
"""
from __future__ import annotations

import os
import subprocess
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch

from crosshand.core.atomic import atomic_path
from crosshand.core.errors import ConfigError, SchemaError
from crosshand.learn.model.particle_model import ParticleWorldModel, WorldModelConfig, feature_spec

FORMAT = "crosshand.world_model"
FORMAT_VERSION = 1


def code_version() -> dict[str, str]:
    import crosshand

    commit = ""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                             text=True, timeout=5)
        commit = out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        pass
    return {"crosshand": crosshand.__version__, "git_commit": commit}


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """torch.save through crosshand.core.atomic: a kill leaves the old file (and at most a named temp file)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def unwrap(model: torch.nn.Module) -> ParticleWorldModel:
    """The ParticleWorldModel inside a DDP / compiled wrapper."""
    while hasattr(model, "module") and not isinstance(model, ParticleWorldModel):
        model = model.module
    model = getattr(model, "_orig_mod", model)
    return model


def strip_wrapper_prefix(state: dict[str, Any]) -> dict[str, Any]:
    """Keys without the ``module.`` (DDP/DataParallel) and ``_orig_mod.`` (torch.compile) prefixes."""
    out = {}
    for k, v in state.items():
        while k.startswith(("module.", "_orig_mod.")):
            k = k.split(".", 1)[1]
        out[k] = v
    return out


def build_payload(model: torch.nn.Module, train_config: dict | None = None, dataset: dict | None = None,
                  training_state: dict | None = None, parallel: dict | None = None) -> dict:
    m = unwrap(model)
    state = {k: v.detach().cpu() for k, v in m.state_dict().items()}
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION, "model_class": type(m).__name__,
               "model_config": asdict(m.cfg), "feature_spec": feature_spec(m.cfg), "stats": m.stats(),
               "state_dict": state, "train_config": train_config or {}, "dataset": dataset or {},
               "code_version": code_version()}
    if training_state is not None:
        payload["training_state"] = training_state
    if parallel is not None:
        payload["parallel"] = parallel
    return payload


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, train_config: dict | None = None,
                    dataset: dict | None = None, training_state: dict | None = None,
                    parallel: dict | None = None) -> Path:
    return atomic_torch_save(build_payload(model, train_config, dataset, training_state, parallel), path)


def read_checkpoint(path: str | os.PathLike) -> dict:
    """The payload of a checkpoint, read with weights_only=True (plain data: loading runs no code)."""
    p = Path(path)
    if not p.is_file():
        raise SchemaError(f"checkpoint not found: {p}")
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, foreign, or holding objects beyond plain data
        # torch's own message suggests weights_only=False, which would execute whatever the file holds:
        # never pass that on
        raise SchemaError(f"{p}: not a readable checkpoint ({type(e).__name__}; a crosshand checkpoint holds only "
                          f"plain data and tensors, and is never loaded with code execution)") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise SchemaError(f"{p}: not a crosshand world-model checkpoint (format={payload.get('format') if isinstance(payload, dict) else type(payload).__name__!r})")
    if payload.get("format_version") != FORMAT_VERSION:
        raise SchemaError(f"{p}: checkpoint format_version {payload.get('format_version')} not supported "
                          f"(this code reads {FORMAT_VERSION})")
    return payload


def load_weights(model: ParticleWorldModel, state: dict, source: str = "checkpoint") -> None:
    """Load a state dict (wrapper prefixes stripped); SchemaError naming the first mismatch otherwise."""
    state = strip_wrapper_prefix(state)
    mine = model.state_dict()
    missing = sorted(set(mine) - set(state))
    unexpected = sorted(set(state) - set(mine))
    shape = [(k, tuple(state[k].shape), tuple(mine[k].shape)) for k in mine if k in state
             and tuple(state[k].shape) != tuple(mine[k].shape)]
    if missing or unexpected or shape:
        parts = []
        if shape:
            k, a, b = shape[0]
            parts.append(f"{len(shape)} tensor(s) of another shape (first: {k} is {a} in the file, {b} in the model)")
        if missing:
            parts.append(f"{len(missing)} missing (first: {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (first: {unexpected[0]})")
        raise SchemaError(f"{source}: the weights do not fit the model config: " + "; ".join(parts))
    model.load_state_dict(state)


def model_from_payload(payload: dict, source: str = "checkpoint") -> ParticleWorldModel:
    known = {f.name for f in fields(WorldModelConfig)}
    cfg_dict = dict(payload["model_config"])
    unknown = set(cfg_dict) - known
    if unknown:
        raise SchemaError(f"{source}: model_config has keys this code does not know: {sorted(unknown)}")
    cfg = WorldModelConfig(**cfg_dict)
    if payload.get("feature_spec") != feature_spec(cfg):
        raise SchemaError(f"{source}: the checkpoint's feature spec differs from this code's for the same model config; "
                          f"it was written by code version {payload.get('code_version')}")
    model = ParticleWorldModel(cfg)
    load_weights(model, payload["state_dict"], source)
    return model


def resolve_device(name: str | torch.device) -> torch.device:
    """"auto" -> CUDA when available, else the CPU; "cuda"/"cuda:N" without CUDA (or N beyond the
    devices) -> ConfigError."""
    if isinstance(name, torch.device):
        name = str(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device {name!r} but CUDA is not available on this machine (use cpu or auto)")
        index = int(name.split(":", 1)[1]) if ":" in name and name.split(":", 1)[1].isdigit() else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"device {name!r} but this machine has {torch.cuda.device_count()} CUDA device(s)")
    elif name != "cpu":
        raise ConfigError(f"device {name!r}; known: auto, cpu, cuda, cuda:N")
    return torch.device(name)


def load_world_model(path: str | os.PathLike, device: str | torch.device = "cpu",
                     payload: dict | None = None) -> ParticleWorldModel:
    """The world model stored in a checkpoint, in eval mode on `device`. Needs no config file.
    `payload`: the checkpoint already read (read_checkpoint(path)) by a caller that needs its other
    records too, so the file is not read twice."""
    dev = resolve_device(device)
    payload = read_checkpoint(path) if payload is None else payload
    return model_from_payload(payload, str(path)).to(dev).eval()
