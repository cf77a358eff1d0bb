"""Run a generation: plan the owed episodes, farm work units out (in-process or Ray), report.

Resuming is the normal path: the plan lists every episode of every (hand, task) and drops those
whose file is complete (crosshand.core.io.completed_episodes: atomic writes mean an existing file is a whole
episode; stale temporary files of killed writers are deleted). For the real profile an episode
also needs its label file. A re-run after a kill at any moment therefore completes the dataset
with no duplicate, partial or corrupt episode.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Optional

from crosshand.core.config import config_to_yaml, decode_config, save_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate.config import GenerateConfig, file_name
from crosshand.sim.generate.envs import THREADS_ENV
from crosshand.sim.generate.seeds import episode_seed
from crosshand.sim.generate.summary import Summary
from crosshand.sim.generate.worker import EpisodeResult, WorkUnit, labels_dir, run_unit

CONFIG_FILE = "generate_config.yaml"
SUMMARY_FILE = "generate_summary.json"


def plan(cfg: GenerateConfig) -> tuple[list[WorkUnit], int, list[Path]]:
    """(work units of owed episodes, number already complete, stale temp files removed).
    With verify_existing, files failing the structural check are owed again (and logged)."""
    from crosshand.core.io import completed_episodes, episode_path, labels_path

    done = completed_episodes(cfg.out, verify=cfg.verify_existing)
    removed = list(done.removed_temp)
    complete = set(done.paths)
    real = cfg.domain.profile == "real"
    if real:
        removed += completed_episodes(labels_dir(cfg)).removed_temp  # stale label temp files
    units, n_done = [], 0
    for hand in cfg.hands:
        for task in cfg.tasks:
            owed = []
            for i in range(cfg.episodes):
                path = episode_path(cfg.out, file_name(hand), task, i)
                if path in complete and (not real or labels_path(labels_dir(cfg), path).is_file()):
                    n_done += 1
                else:
                    owed.append(i)
            for s in range(0, len(owed), cfg.batch):
                idx = owed[s:s + cfg.batch]
                units.append(WorkUnit(hand, task, idx, [episode_seed(cfg.seed, hand, task, i) for i in idx]))
    return units, n_done, removed


def check_envs(cfg: GenerateConfig) -> None:
    """Validate every env section before any work starts (typos fail at once, naming the key)."""
    from crosshand.sim.generate.envs import load_factory

    _, check = load_factory(cfg.env_factory)
    if check is None:
        return
    for task in cfg.tasks:
        for hand in cfg.hands:
            check(task, hand, cfg.batch, dict(cfg.envs.get(task, {})))


def _labels_outside(cfg: GenerateConfig) -> None:
    if cfg.domain.profile != "real":
        return
    out, lab = Path(cfg.out).resolve(), Path(labels_dir(cfg)).resolve()
    if lab == out or out in lab.parents:
        raise ConfigError(f"domain.labels {lab} is inside the data root {out}: labels must never travel with the data")


# ---- backends ------------------------------------------------------------------------------------
def _worker_entry(unit: WorkUnit, cfg_yaml: str, threads: int) -> list[EpisodeResult]:
    """What a Ray worker runs: decode the config once per process, bound the threads, run the unit."""
    cfg = _decoded(cfg_yaml)
    _bound_threads(threads)
    return run_unit(unit, cfg, cfg_key=str(hash(cfg_yaml)))


_DECODED: dict[str, GenerateConfig] = {}


def _decoded(cfg_yaml: str) -> GenerateConfig:
    import yaml

    if cfg_yaml not in _DECODED:
        _DECODED[cfg_yaml] = decode_config(GenerateConfig, yaml.safe_load(cfg_yaml), source="generate config")
    return _DECODED[cfg_yaml]


def _bound_threads(threads: int) -> None:
    """One worker process per core: keep each one's taichi / torch / BLAS thread pools at `threads`
    (read when those libraries start: taichi by crosshand.sim.generate.envs.crosshand_env, torch at import)."""
    if threads <= 0:
        return
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", THREADS_ENV):
        os.environ.setdefault(var, str(threads))


def _run_local(units: list[WorkUnit], cfg: GenerateConfig, on_result: Callable[[list[EpisodeResult]], None]) -> None:
    key = str(hash(config_to_yaml(cfg)))  # per-process caches (the real profile's observer) follow the config
    for unit in units:
        on_result(run_unit(unit, cfg, cfg_key=key))


def _run_ray(units: list[WorkUnit], cfg: GenerateConfig, on_result: Callable[[list[EpisodeResult]], None]) -> int:
    import ray

    started_here = False
    if not ray.is_initialized():
        kw: dict[str, Any] = dict(include_dashboard=False, logging_level="ERROR", log_to_driver=True)
        if cfg.ray_address:
            ray.init(address=cfg.ray_address, **kw)
        else:
            ray.init(num_cpus=cfg.workers or os.cpu_count() or 1, **kw)
        started_here = True
    try:
        cpus = int(ray.available_resources().get("CPU", 1)) or 1
        workers = min(cfg.workers or cpus, cpus)
        threads = max(1, (os.cpu_count() or 1) // max(1, workers)) if not cfg.ray_address else 1
        remote = ray.remote(num_cpus=1, num_gpus=cfg.gpus_per_worker, max_retries=0)(_worker_entry)
        cfg_yaml = config_to_yaml(cfg)
        pending = [remote.remote(u, cfg_yaml, threads) for u in units]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                on_result(ray.get(ref))
        return workers
    finally:
        if started_here:
            ray.shutdown()


def run(cfg: GenerateConfig, console: Any = None) -> Summary:
    """Generate every owed episode of `cfg`; returns (and writes) the summary."""
    from rich.console import Console

    from crosshand.core.progress import progress_bar

    cfg.validate()
    _labels_outside(cfg)
    check_envs(cfg)
    if cfg.domain.profile == "real":
        from crosshand.sim.generate.measured import check_observe_keys

        check_observe_keys(list(cfg.domain.prior))
    console = console or Console(stderr=True)
    units, n_done, removed = plan(cfg)
    Path(cfg.out).mkdir(parents=True, exist_ok=True)
    save_config(cfg, Path(cfg.out) / CONFIG_FILE)
    owed = sum(len(u.indices) for u in units)
    summary = Summary(requested=cfg.episodes * len(cfg.hands) * len(cfg.tasks), already_complete=n_done,
                      removed_temp=[str(p) for p in removed], backend=cfg.backend)
    t0 = time.perf_counter()
    with progress_bar() if cfg.progress else _NoProgress() as bar:
        task_id = bar.add_task(f"generate {cfg.out}", total=owed)

        def on_result(results: list[EpisodeResult]) -> None:
            summary.add(results)
            bar.update(task_id, advance=len(results),
                       description=f"generate {cfg.out} ({len(summary.failures)} failed)" if summary.failures
                       else f"generate {cfg.out}")

        if not units:
            pass
        elif cfg.backend == "local":
            summary.workers = 1
            _run_local(units, cfg, on_result)
        else:
            summary.workers = _run_ray(units, cfg, on_result)
    summary.wall_s = time.perf_counter() - t0
    write_summary(summary, Path(cfg.out) / SUMMARY_FILE)
    return summary


def write_summary(summary: Summary, path: Path) -> None:
    from crosshand.core.atomic import write_bytes_atomic

    write_bytes_atomic(path, (json.dumps(asdict(summary), indent=1, default=str) + "\n").encode())


class _NoProgress:
    def __enter__(self) -> "_NoProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def add_task(self, *a: Any, **k: Any) -> int:
        return 0

    def update(self, *a: Any, **k: Any) -> None:
        return None
