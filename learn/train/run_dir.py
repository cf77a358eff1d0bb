"""A run folder belongs to one resolved config and one dataset.

Layout:
    config.yaml              the resolved config (written once the run is sure to start)
    metrics.jsonl            one JSON line per epoch (train/val loss, SI metrics, timing)
    loss_curves.png
    checkpoints/last.pt      every epoch, with the training state (resume point)
    checkpoints/best.pt      best validation error so far on the selection metric (model only)
    checkpoints/epoch_NNN.pt each epoch's weights (model only), with keep_epoch_checkpoints
    eval.json, eval.md       final evaluation of best.pt on the validation episodes
    summary.json             written last: the run finished

A re-run into a folder that holds a run is a resume only when it is the same run: the same
config except for the keys a resume may change (RESUMABLE_KEYS: more epochs, the device, output
options, the final evaluation's settings, the folder's own path) and the same episodes (the dataset fingerprint of the
checkpoint). Anything else is refused with the differing keys named, before a file is touched.
With resume=false the folder's earlier run is replaced, but only once the new one is sure to
start (data loaded, model built): `clear` is called right before the first epoch.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crosshand.core.errors import ConfigError

# dotted keys (or prefixes, ending in '.') a resumed run may change
# (optim.batch_size is per process: a resume under another number of processes changes it; what must
# stay is the effective batch, checked against the checkpoint)
# (run_dir: the folder is the run, so a run folder moved or copied elsewhere resumes there)
RESUMABLE_KEYS = ("run_dir", "optim.epochs", "early_stopping_patience", "resume", "progress", "final_eval",
                  "keep_epoch_checkpoints", "device",
                  "cpu_threads", "data.num_workers", "eval.", "optim.batch_size")


@dataclass(frozen=True)
class RunPaths:
    root: Path

    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def metrics(self) -> Path:
        return self.root / "metrics.jsonl"

    @property
    def checkpoints(self) -> Path:
        return self.root / "checkpoints"

    @property
    def last(self) -> Path:
        return self.checkpoints / "last.pt"

    @property
    def best(self) -> Path:
        return self.checkpoints / "best.pt"

    def epoch(self, epoch: int) -> Path:
        """The weights after epoch `epoch` (0-based), kept with keep_epoch_checkpoints."""
        return self.checkpoints / f"epoch_{epoch:03d}.pt"

    def epoch_checkpoints(self) -> list[tuple[int, Path]]:
        """(epoch, path) of every kept epoch checkpoint, in epoch order."""
        found = [(int(p.stem.split("_")[1]), p) for p in self.checkpoints.glob("epoch_*.pt")
                 if p.stem.split("_")[1].isdigit()]
        return sorted(found)

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"

    @property
    def plot(self) -> Path:
        return self.root / "loss_curves.png"

    def clear(self) -> None:
        """Remove an earlier run's outputs (resume=false), keeping anything else in the folder."""
        for p in (self.metrics, self.last, self.best, self.summary, self.plot, self.root / "eval.json",
                  self.root / "eval.md"):
            p.unlink(missing_ok=True)
        for _, p in self.epoch_checkpoints():
            p.unlink()


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}} -> {"a.b": 1}; lists stay values."""
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(flatten(v, f"{prefix}{k}."))
    return out


def _resumable(key: str) -> bool:
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in RESUMABLE_KEYS)


def differing_keys(old: dict, new: dict, defaults: dict | None = None) -> list[str]:
    """Dotted keys whose values differ between two config dicts, leaving out RESUMABLE_KEYS. A key
    the old config lacks (it was written before the option existed) takes its value from
    `defaults`: a run folder of an older version stays resumable while the option is left at its default."""
    a, b = flatten(old), flatten(new)
    for k, v in flatten(defaults or {}).items():
        a.setdefault(k, v)
    return sorted(k for k in set(a) | set(b) if not _resumable(k) and a.get(k) != b.get(k))


def check_same_run(paths: RunPaths, cfg_dict: dict, fingerprint: str, checkpoint: dict | None,
                   effective_batch: int | None = None) -> None:
    """ConfigError unless the folder is empty of runs or holds this same run (module docstring)."""
    if paths.config.is_file():
        from crosshand.core.config import read_yaml

        from dataclasses import asdict

        from crosshand.learn.train.config import TrainConfig

        diff = differing_keys(read_yaml(paths.config), cfg_dict, defaults=asdict(TrainConfig()))
        if diff:
            shown = ", ".join(diff[:8]) + (f" and {len(diff) - 8} more" if len(diff) > 8 else "")
            raise ConfigError(f"{paths.root} holds a run with another config (differs in {shown}): use a new "
                              f"run_dir, or resume=false to replace that run")
    if checkpoint is not None:
        was = checkpoint.get("parallel", {}).get("effective_batch_size")
        if effective_batch is not None and was is not None and was != effective_batch:
            raise ConfigError(f"{paths.root} holds a run with effective batch {was} (optim.batch_size x processes), "
                              f"this one has {effective_batch}: use a new run_dir, or resume=false to replace that run")
        old = checkpoint.get("dataset", {}).get("fingerprint")
        if old is not None and old != fingerprint:
            n_old = len(checkpoint["dataset"].get("train_episode_names", []))
            raise ConfigError(f"{paths.root} holds a run trained on other episodes ({n_old} training episodes, "
                              f"fingerprint {old[:12]} vs {fingerprint[:12]} now): use a new run_dir, or "
                              f"resume=false to replace that run")
