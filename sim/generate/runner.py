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
from typing import Any, Callable

from crosshand.core.config import config_to_yaml, decode_config
from crosshand.core.errors import ConfigError
from crosshand.sim.generate.config import GenerateConfig, file_name
from crosshand.sim.generate.envs import THREADS_ENV
from crosshand.sim.generate.seeds import episode_seed
from crosshand.sim.generate.summary import Summary
from crosshand.sim.generate.worker import EpisodeResult, WorkUnit, labels_dir, run_unit

CONFIG_FILE = "generate_config.yaml"
SUMMARY_FILE = "generate_summary.json"


def plan(cfg: GenerateConfig, remove_stale: bool = True) -> tuple[list[WorkUnit], int, list[Path]]:
    """(work units of owed episodes, number already complete, stale temp files removed; with
    remove_stale=False nothing is deleted). With verify_existing, files failing the structural
    check are owed again (and logged)."""
    from crosshand.core.io import completed_episodes, episode_path, labels_path

    done = completed_episodes(cfg.out, remove_stale=remove_stale, verify=cfg.verify_existing)
    removed = list(done.removed_temp)
    complete = set(done.paths)
    real = cfg.domain.profile == "real"
    if real and remove_stale:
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


def check_envs(cfg: GenerateConfig) -> dict[str, dict[str, Any]]:
    """Validate every env section before any work starts (typos fail at once, naming the key).
    Returns {task: {hand: resolved env config}} for the sections the factory's check decodes into a
    config dataclass (the project's envs: preset file, overrides and the code's defaults resolved,
    the generator's own `hand` and `batch` left out), which the run folder records."""
    from dataclasses import is_dataclass

    import yaml

    from crosshand.core.config import config_to_dict
    from crosshand.sim.generate.envs import load_factory

    _, check = load_factory(cfg.env_factory)
    resolved: dict[str, dict[str, Any]] = {}
    if check is None:
        return resolved
    for task in cfg.tasks:
        for hand in cfg.hands:
            decoded = check(task, hand, cfg.batch, dict(cfg.envs.get(task, {})))
            if is_dataclass(decoded) and not isinstance(decoded, type):
                data = yaml.safe_load(yaml.safe_dump(config_to_dict(decoded)))  # as the record reads back
                data.pop("hand", None)
                data.pop("batch", None)
                resolved.setdefault(task, {})[hand] = data
    return resolved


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


EXECUTION_KEYS = ("backend", "workers", "ray_address", "arch", "gpus_per_worker", "compression", "verify_existing",
                  "progress", "episodes")  # may differ between runs into one dataset root (how, not what)
HINT = "use another `out` (and domain.labels) for a dataset of another config"


def _recorded_configs(cfg: GenerateConfig) -> list[tuple[Path, str, bool]]:
    """(file, its YAML text, whether values may be shown) of the configs a run records: the public
    one in the data root (hidden keys removed), and for the real profile the full one (hidden keys
    included, never the secret) next to the labels."""
    from crosshand.sim.generate.sealed import CONFIG_FILE as LABELS_CONFIG
    from crosshand.sim.generate.sealed import config_text

    real = cfg.domain.profile == "real"
    out = [(Path(cfg.out) / CONFIG_FILE, config_text(cfg, cfg.domain.hide if real else ()), True)]
    if real:
        out.append((Path(labels_dir(cfg)) / LABELS_CONFIG, config_text(cfg), False))
    return out


def env_configs_file(cfg: GenerateConfig) -> tuple[Path, bool]:
    """(where the resolved env configs are recorded, whether their values may be shown): beside the
    full config, i.e. next to the labels for the measured profile (which effects an env has can
    say which one is hidden), in the data root otherwise."""
    from crosshand.sim.generate.run_folder import ENV_CONFIGS_FILE

    if cfg.domain.profile == "real":
        return Path(labels_dir(cfg)) / ENV_CONFIGS_FILE, False
    return Path(cfg.out) / ENV_CONFIGS_FILE, True


def check_run_folder(cfg: GenerateConfig, digests: dict[str, str] | None = None,
                     env_configs: dict[str, dict[str, Any]] | None = None) -> None:
    """Refuse (ConfigError naming the differing keys) a dataset root or labels folder written by
    another resolved config, a root holding episodes without a recorded config, one written with
    other models of its hands (`digests`: hand_digests(cfg), computed here when not given), or with
    other resolved env configs (`env_configs`: check_envs(cfg); a preset file edited or an env
    default changed since: the generate config alone names only the preset's path).
    Writes nothing."""
    import yaml

    from crosshand.core.io import completed_episodes
    from crosshand.sim.generate.run_folder import (HAND_MODELS_FILE, refuse_changed_envs, refuse_changed_hands,
                                                   refuse_other_config, refuse_unrecorded)

    recorded = _recorded_configs(cfg)
    has_episodes = bool(completed_episodes(cfg.out, remove_stale=False).paths)
    refuse_unrecorded(Path(cfg.out), recorded[0][0], has_episodes, HINT)
    for path, text, show in recorded:
        refuse_other_config(path, yaml.safe_load(text), path.parent, EXECUTION_KEYS, HINT, show_values=show)
    refuse_changed_hands(Path(cfg.out) / HAND_MODELS_FILE, hand_digests(cfg) if digests is None else digests,
                         Path(cfg.out), HINT)
    env_file, show = env_configs_file(cfg)
    refuse_changed_envs(env_file, check_envs(cfg) if env_configs is None else env_configs, Path(cfg.out), HINT,
                        show_values=show)


def hand_digests(cfg: GenerateConfig) -> dict[str, str]:
    """{hand uid: digest of its model} for the run's hands the hand registry knows
    (robots/fingerprint.py); a hand only a custom env factory knows is that factory's business."""
    from crosshand.core.errors import RegistryError
    from crosshand.robots.fingerprint import hand_digest

    out = {}
    for uid in cfg.hands:
        try:
            out[uid] = hand_digest(uid)
        except RegistryError:
            continue
    return out


def run(cfg: GenerateConfig, console: Any = None) -> Summary:
    """Generate every owed episode of `cfg`; returns (and writes) the summary. Every check (config,
    env sections, the run folder's own config, the labels' secret) happens before anything is
    written or deleted."""
    from dataclasses import replace

    from rich.console import Console

    from crosshand.core.atomic import write_bytes_atomic
    from crosshand.core.progress import progress_bar
    from crosshand.sim.generate.run_folder import HAND_MODELS_FILE, env_configs_text, hand_models_text
    from crosshand.sim.generate.sealed import SUMMARY_FILE as LABELS_SUMMARY
    from crosshand.sim.generate.sealed import resolve_secret, write_secret

    cfg.validate()
    _labels_outside(cfg)
    env_configs = check_envs(cfg)
    real = cfg.domain.profile == "real"
    if real:
        from crosshand.sim.generate.measured import check_observe_keys

        check_observe_keys(list(cfg.domain.prior))
    digests = hand_digests(cfg)   # the hands' models, checked against the folder's record and then recorded
    check_run_folder(cfg, digests, env_configs)
    secret, new_secret = resolve_secret(labels_dir(cfg), cfg.domain.secret) if real else ("", False)
    console = console or Console(stderr=True)
    # the run is sure to start: from here on it writes
    recorded = _recorded_configs(cfg)
    units, n_done, removed = plan(cfg)
    if real:
        Path(labels_dir(cfg)).mkdir(parents=True, exist_ok=True)
        if new_secret:
            write_secret(labels_dir(cfg), secret)
        cfg = replace(cfg, domain=replace(cfg.domain, secret=secret))  # the workers' key of the hidden draws
    for path, text, _ in recorded:
        write_bytes_atomic(path, text.encode())
    hands_file = Path(cfg.out) / HAND_MODELS_FILE
    write_bytes_atomic(hands_file, hand_models_text(hands_file, digests).encode())
    env_file, _ = env_configs_file(cfg)
    write_bytes_atomic(env_file, env_configs_text(env_file, env_configs).encode())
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
    if not real:  # the whole dataset's contact tally from the files (real files record no contact)
        summary.contact_all = dataset_contact(cfg)
    if real:  # the data root gets what a real capture would know; the full summary goes with the labels
        write_summary(summary, Path(labels_dir(cfg)) / LABELS_SUMMARY)
        write_summary(summary.public(), Path(cfg.out) / SUMMARY_FILE)
    else:
        write_summary(summary, Path(cfg.out) / SUMMARY_FILE)
    return summary


def dataset_contact(cfg: GenerateConfig) -> dict[str, list[int]]:
    """"<hand>/<task>": [episodes with any contact frame, complete episodes] over every complete
    episode of the config (this run's and earlier runs')."""
    import h5py
    import numpy as np

    from crosshand.core.io import episode_path

    out: dict[str, list[int]] = {}
    for hand in cfg.hands:
        for task in cfg.tasks:
            tally = [0, 0]
            for i in range(cfg.episodes):
                p = episode_path(cfg.out, file_name(hand), task, i)
                if not p.is_file():
                    continue
                try:
                    with h5py.File(p, "r") as f:
                        tally[0] += int(np.any(f["contact"][()]))
                except (OSError, KeyError):  # a damaged file is no complete episode (verify_existing redoes it)
                    continue
                tally[1] += 1
            out[f"{hand}/{task}"] = tally
    return out


def write_summary(summary: Summary, path: Path) -> None:
    from crosshand.core.atomic import write_bytes_atomic

    d = asdict(summary)
    d.pop("_signals", None)  # per-episode values: the means are in signal_noise
    write_bytes_atomic(path, (json.dumps(d, indent=1, default=str) + "\n").encode())


class _NoProgress:
    def __enter__(self) -> "_NoProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def add_task(self, *a: Any, **k: Any) -> int:
        return 0

    def update(self, *a: Any, **k: Any) -> None:
        return None
