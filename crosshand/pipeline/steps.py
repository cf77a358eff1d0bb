"""A demo step: a folder of outputs and, written last and atomically, a record of what it made.

A step is complete when its record (`<out>/<folder>/step.json`) exists, every output it lists is
still there, and the config sections it depends on (`Step.sections`) are the ones it ran with; a
re-run skips complete steps and reruns the others (the tools underneath resume their own partial
work: `generate` skips finished episodes, `train` continues from last.pt). A step whose knobs
changed, and every step that reads the outputs of one that ran (`Step.needs`), starts again
from an empty folder (its tools would refuse a folder made by other settings, or mix old outputs
with new). `--force` redoes every step. The record holds the step's figures,
the wall time and CPU time it took and the machine's load around it, so the index can show how
long each step took and under what load it was measured.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from crosshand.core.atomic import write_bytes_atomic
from crosshand.core.paths import REPO_ROOT

RECORD = "step.json"
STARTED = "step_started.json"   # the knobs a step started with: a cut-off step made with others starts afresh


@dataclass
class StepResult:
    """What a step hands back: figures for the summary table, outputs (paths relative to the demo
    folder) to link and to check on resume, and plain-language notes (what the figures mean, what
    is weak)."""
    figures: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)   # label -> path relative to the demo folder
    notes: list[str] = field(default_factory=list)


@dataclass
class Step:
    key: str            # folder name, e.g. "1_data"
    title: str
    run: Callable[["Context"], StepResult]
    sections: tuple[str, ...] = ()   # config sections whose values the step's outputs depend on
    needs: tuple[str, ...] = ()      # the steps whose outputs it reads: when one of them runs, it runs again
    taichi: bool = False             # builds Taichi kernels (DemoConfig.fast_compile may apply to it)


@dataclass
class Context:
    """What every step sees: the config, the demo folder, and the records of the steps before."""
    cfg: Any
    out: Path
    records: dict[str, dict[str, Any]] = field(default_factory=dict)

    def folder(self, key: str) -> Path:
        return self.out / key

    def rel(self, path: Path | str) -> str:
        return os.path.relpath(Path(path), self.out)

    def path(self, rel: str) -> Path:
        return self.out / rel


def fingerprint(cfg: Any, sections: tuple[str, ...]) -> dict[str, Any]:
    """The config sections a step depends on, as plain data (compared with the recorded ones)."""
    from crosshand.core.config import config_to_dict

    d = config_to_dict(cfg)
    return {k: d.get(k) for k in sections}


def preset_digests(value: Any) -> dict[str, str]:
    """sha256 of the content of every YAML file a config value names (a step's preset, env,
    diagnosis model), and of the YAML files those name, transitively: editing a preset changes what
    the step makes although the demo config's text stays the same. Paths as written (relative to the
    working directory, else to the repository); names of files that do not exist are left to the
    step to refuse."""
    found: dict[str, str] = {}
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, dict):
            todo.extend(v.values())
        elif isinstance(v, (list, tuple)):
            todo.extend(v)
        elif isinstance(v, str) and v.endswith((".yaml", ".yml")) and v not in found:
            path = next((p for p in (Path(v), REPO_ROOT / v) if p.is_file()), None)
            if path is None:
                continue
            data = path.read_bytes()
            try:   # the parsed content: an edited comment or layout changes nothing the step makes
                content = yaml.safe_load(data)
                data = json.dumps(content, sort_keys=True, default=str).encode()
                todo.append(content)
            except yaml.YAMLError:
                pass   # a malformed preset is the step's to refuse, with its own message
            found[v] = hashlib.sha256(data).hexdigest()
    return dict(sorted(found.items()))


def step_knobs(step: Step, cfg: Any) -> dict[str, Any]:
    """Everything a step's outputs depend on: its config sections, the contents of the presets they
    name (preset_digests) and, for a step that builds Taichi kernels, whether they build fast
    (DemoConfig.fast_compile: the unoptimised kernels round differently, so the outputs differ at
    float level)."""
    knobs = fingerprint(cfg, step.sections)
    digests = preset_digests(knobs)
    if digests:
        knobs["preset files"] = digests
    if step.taichi:
        knobs["fast_compile"] = step.key in getattr(cfg, "fast_compile", ())
    return knobs


def read_record(folder: Path) -> dict[str, Any] | None:
    """The step's record if the step is complete (record present, every output present), else None."""
    p = folder / RECORD
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text())
    except (json.JSONDecodeError, OSError):
        return None
    root = folder.parent
    if not all((root / rel).exists() for rel in rec.get("outputs", {}).values()):
        return None
    return rec


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def run_step(step: Step, ctx: Context, force: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run one step (or skip it when complete and made with the same knobs); returns its record.
    force: start it again from an empty folder (the runner forces every step after one that ran)."""
    folder = ctx.folder(step.key)
    knobs = step_knobs(step, ctx.cfg)
    plain = json.loads(json.dumps(knobs, default=_plain))
    rec = read_record(folder)
    started = folder / STARTED
    made_with = rec.get("config") if rec is not None else (
        json.loads(started.read_text()) if started.is_file() else plain)
    if made_with != plain:
        changed = [k for k in plain if k not in (made_with or {}) or made_with[k] != plain[k]] or list(plain)
        log(f"[{step.key}] {step.title}: made with other {', '.join(changed) or 'settings'} knobs, redoing it")
        force = True
    if force and folder.exists():
        shutil.rmtree(folder)
        rec = None
    if rec is not None:
        rec["skipped"] = True
        log(f"[{step.key}] {step.title}: complete ({rec['wall_s']:.0f} s when it ran), skipped "
            f"(--force to redo)")
        return rec
    folder.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(started, json.dumps(plain).encode())
    log(f"[{step.key}] {step.title} ...")
    load0, t0, c0 = _load(), time.time(), _cpu()
    res = step.run(ctx)
    rec = {"key": step.key, "title": step.title, "wall_s": time.time() - t0,
           "cpu_s": _cpu() - c0, "load_before": load0, "load_after": _load(),
           "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "figures": res.figures, "outputs": res.outputs,
           "notes": res.notes, "config": knobs}
    write_bytes_atomic(folder / RECORD, json.dumps(rec, indent=1, default=_plain).encode())
    rec["skipped"] = False
    log(f"[{step.key}] done in {rec['wall_s']:.0f} s")
    return rec


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (Ray workers, subprocesses)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _plain(x: Any) -> Any:
    """JSON for numpy scalars and paths in figures."""
    if hasattr(x, "item"):
        return x.item()
    return str(x)
