"""The demo's order of steps and the checks before any work.

Before anything runs: the free disk at the output folder (`min_free_disk_mb`) and the libraries
the steps import. Each step then runs or is skipped (steps.py: complete, and made with the same
knobs); once a step runs, every step that reads its outputs runs again too.
index.html is rewritten after every step, so a run cut off half way still shows what it finished.
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import time
from pathlib import Path
from typing import Callable

from crosshand.core.errors import ConfigError, CrosshandError
from crosshand.pipeline import data, diagnose, plan, train
from crosshand.pipeline.config import DemoConfig
from crosshand.pipeline.steps import Context, Step, run_step
from crosshand.sim.backend import kernel_build

STEPS = [
    Step("1_data", "1. Data: simulated robot hands, measured human hand with a hidden effect", data.run,
         ("env", "sim", "measured"), taichi=True),
    Step("2_train", "2. World models: co-trained (sim + measured, 1:1) vs measured only", train.run, ("train",),
         ("1_data",)),
    Step("3_plan", "3. Planning on an unseen robot hand toward a letter", plan.run, ("env", "plan"), ("2_train",),
         taichi=True),
    Step("4_diagnose", "4. Diagnosis of the measured data: where, which effect, added, error again", diagnose.run,
         ("diagnose",), ("1_data",), taichi=True),
]
CONFIG_FILE = "demo_config.yaml"
# module -> the distribution to install (what a user types)
REQUIRED = {"taichi": "taichi", "torch": "torch", "sapien": "sapien", "h5py": "h5py", "scipy": "scipy",
            "matplotlib": "matplotlib", "PIL": "pillow", "plotly": "plotly", "geomloss": "geomloss",
            "pytorch_kinematics": "pytorch-kinematics", "rich": "rich", "draccus": "draccus", "yaml": "pyyaml"}


class MissingRequirement(CrosshandError):
    """Something the demo needs is not there (disk space, a library): said in one line, before any work."""


def check_disk(out: Path, need_mb: float) -> float:
    """Free MB where `out` will be written; MissingRequirement below `need_mb`."""
    probe = out.resolve()
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free / 2**20
    if free < need_mb:
        raise MissingRequirement(f"not enough free disk at {probe}: {free:.0f} MB free, the demo needs "
                                 f"{need_mb:.0f} MB (free some space, pick another --out, or lower min_free_disk_mb)")
    return free


def check_dependencies(required: dict[str, str] | None = None) -> None:
    """MissingRequirement naming every library that cannot be imported and how to install it."""
    missing = [(m, dist) for m, dist in (required or REQUIRED).items() if importlib.util.find_spec(m) is None]
    if missing:
        names = ", ".join(m for m, _ in missing)
        pips = " ".join(d for _, d in missing)
        raise MissingRequirement(f"missing dependenc{'y' if len(missing) == 1 else 'ies'}: {names} "
                                 f"(run `make demo`, which installs everything, or pip install -c constraints.txt {pips})")


def record_config(cfg: DemoConfig, out: Path) -> None:
    """The resolved knobs beside the outputs (each step also records the sections it used)."""
    import yaml

    from crosshand.core.atomic import write_bytes_atomic
    from crosshand.core.config import config_to_dict

    write_bytes_atomic(out / CONFIG_FILE, yaml.safe_dump(config_to_dict(cfg), sort_keys=False).encode())


def run_demo(cfg: DemoConfig, force: bool = False, log: Callable[[str], None] = print,
             steps: list[Step] | None = None) -> Path:
    """Run (or resume) the demo into cfg.out; returns the path of index.html."""
    from crosshand.core.config import config_to_yaml
    from crosshand.pipeline.index import render_index

    t0 = time.time()
    cfg.validate()
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder")
    check_dependencies()
    free = check_disk(out, cfg.min_free_disk_mb)
    out.mkdir(parents=True, exist_ok=True)
    record_config(cfg, out)
    cores = os.cpu_count() or 1
    log(f"crosshand demo -> {out} ({free / 1024:.1f} GB free, {cores} CPU cores, load {os.getloadavg()[0]:.1f})")
    ctx = Context(cfg, out)
    done = []
    index = out / "index.html"
    ran: set[str] = set()
    for step in steps or STEPS:
        with kernel_build(step.taichi and step.key in cfg.fast_compile):
            rec = run_step(step, ctx, force=force or bool(ran & set(step.needs)), log=log)
        if not rec["skipped"]:
            ran.add(step.key)
        ctx.records[step.key] = rec
        done.append(rec)
        index = render_index(out, done, config_to_yaml(cfg), cores, time.time() - t0)
    if steps is None:   # the real steps: say what the page lacks, if anything
        from crosshand.pipeline.story import story_gaps

        for gap in story_gaps(out):
            log(f"the index lacks: {gap}")
    total = sum(r["wall_s"] for r in done)
    log(f"open {index} ({total:.0f} s of steps in all, this invocation {time.time() - t0:.0f} s)")
    return index
