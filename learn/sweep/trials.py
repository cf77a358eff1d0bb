"""Enumerate the trials of a sweep and run one trial (train, then evaluate on the target data).

Embodiment scaling, per task and target hand t among N hands: every subset S of the other hands
with |S| = x for x = 1..N-1 (all C(N-1, x) of them), plus "target_only" ({t}) and "all" (every
hand, t included; the paper's x = N*). With subset_sizes (the sampled mode, for tens of hands),
the subsets are K per listed size drawn from the hands that are not targets plus the
training-only train_pool, the same for every target (learn/sweep/subsets.py); "all" also holds
train_pool. Every trial of a target is evaluated on the same held-out
episodes of t: the validation split is by episode hash (learn/data/mixture.py), so t's held-out
episodes never enter training even in the trials that train on t.

Co-training ratio, per task: one trial per ratio r (sim:real amount; 0 = real only), plus
"sim_only" if asked, all evaluated on the held-out real episodes.

A trial is a plain dict (JSON-able, so it crosses Ray process boundaries and names its result
file); its id is a readable, filesystem-safe string.
"""
from __future__ import annotations

import itertools
import json
import os
from pathlib import Path
from typing import Any

from crosshand.core.atomic import write_bytes_atomic
from crosshand.core.config import config_to_dict, deep_merge, load_config, parse_overrides, read_yaml
from crosshand.learn.sweep.config import SweepConfig
from crosshand.learn.sweep.reduce import keep_hand_points, subsample_measured
from crosshand.sim.generate.config import file_name


def _ratio_label(r: float) -> str:
    return f"{r:g}".replace(".", "p")


# a trial id names its result file (results/<id>.json, at most 255 bytes): the hands' part stays below
# this (the every-subset mode's robot hands, 6 of them, are ~60 characters: their ids are unchanged)
MAX_HANDS_LABEL = 160


def _hands_label(train_hands: list[str]) -> str:
    """The training hands in a trial id: their folder names (procedural/7 -> procedural_7, the
    generator's mapping) joined by '+'; a set too long for a file name (tens of procedural hands) as
    its size and a digest of the names instead (the trial's train_hands keep them all)."""
    import hashlib

    joined = '+'.join(map(file_name, train_hands))
    if len(joined) <= MAX_HANDS_LABEL:
        return joined
    return f"{len(train_hands)}hands-{hashlib.sha256(joined.encode()).hexdigest()[:12]}"


def _sampled_subsets(cfg: SweepConfig) -> list[list[str]]:
    """The sampled mode's training subsets, one list for every target (learn/sweep/subsets.py)."""
    from crosshand.learn.sweep.subsets import draw_subsets, subset_pool

    pool = subset_pool(cfg)
    return [s for x in cfg.subset_sizes for s in draw_subsets(pool, x, cfg.subsets_per_size, cfg.subset_seed)]


def enumerate_trials(cfg: SweepConfig) -> list[dict[str, Any]]:
    cfg.validate()
    trials = []
    for task, seed in itertools.product(cfg.tasks, cfg.seeds):
        if cfg.kind == "embodiment_scaling":
            targets = cfg.targets or cfg.hands
            sampled = _sampled_subsets(cfg) if cfg.subset_sizes else None
            for target in targets:
                if sampled is None:
                    N = len(cfg.hands)
                    max_x = min(cfg.max_subset_size or N - 1, N - 1)
                    others = [h for h in cfg.hands if h != target]
                    subsets = [list(s) for x in range(1, max_x + 1) for s in itertools.combinations(others, x)]
                else:
                    subsets = sampled
                plans = [("others", s) for s in subsets]
                plans += [("target_only", [target]), ("all", list(cfg.hands) + list(cfg.train_pool))]
                for group, train_hands in plans:
                    hands = _hands_label(train_hands)
                    tid = f"emb__{task}__{file_name(target)}__{group}__{hands}__s{seed}"
                    trial = {"id": tid, "kind": cfg.kind, "task": task, "seed": seed, "target": target,
                             "group": group, "x": len(train_hands), "train_hands": train_hands,
                             "sources": [{"path": cfg.data_path.format(task=task, hand=file_name(h)),
                                          "domain": "sim", "name": h} for h in train_hands],
                             "eval": {"path": cfg.data_path.format(task=task, hand=file_name(target)),
                                      "domain": "sim"}}
                    if cfg.share_training:  # train_hands keep the order of hands + train_pool: one set, one name
                        trial["train_id"] = f"emb__{task}__train__{hands}__s{seed}"
                    trials.append(trial)
        else:
            sim = {"path": cfg.sim_path.format(task=task), "domain": "sim", "name": "sim"}
            real = {"path": cfg.real_path.format(task=task), "domain": "real", "name": "real"}
            plans = [(_ratio_label(r), float(r), [sim, real] if r > 0 else [real]) for r in cfg.ratios]
            if cfg.include_sim_only:
                plans.append(("sim_only", None, [sim]))
            for label, ratio, sources in plans:
                trials.append({"id": f"cot__{task}__r{label}__s{seed}", "kind": cfg.kind, "task": task, "seed": seed,
                               "ratio": ratio, "group": "sim_only" if ratio is None else "ratio", "sources": sources,
                               "eval": {"path": real["path"], "domain": "real"}})
    ids = [t["id"] for t in trials]
    if len(set(ids)) != len(ids):
        raise ValueError("duplicate trial ids: check hands/tasks/seeds for repeats")
    return trials


def trial_train_config(cfg: SweepConfig, trial: dict[str, Any]) -> dict[str, Any]:
    """The trial's training config as a dict: base preset <- base overrides <- the trial's data and run_dir."""
    data = read_yaml(cfg.base_config) if cfg.base_config else {}
    data = deep_merge(data, parse_overrides(cfg.base_overrides))
    sources = [dict(s, weight=1.0) for s in trial["sources"]]
    ratio = trial.get("ratio")
    cotrain = ratio if (trial["kind"] == "cotrain_ratio" and ratio is not None) else None
    top = {"data": {"sources": sources, "cotrain_ratio": cotrain},
           "run_dir": str(Path(cfg.out_dir) / "trials" / trial.get("train_id", trial["id"])), "seed": int(trial["seed"]),
           "progress": False, "final_eval": False}
    return deep_merge(data, top)


def check_trial_devices(cfg: SweepConfig, trials: list[dict[str, Any]]) -> None:
    """GPU trials must train on CUDA: Ray gives each its GPU, a device=cpu config would leave it idle.
    The serial backend reserves nothing (resources are Ray's), so there is nothing to check."""
    if cfg.resources.gpus <= 0 or not trials or cfg.backend == "local":
        return
    from crosshand.core.config import decode_config
    from crosshand.learn.train.config import TrainConfig

    device = decode_config(TrainConfig, trial_train_config(cfg, trials[0]), "sweep trial").device
    if device == "cpu" or device.startswith("cuda:"):
        from crosshand.core.errors import ConfigError

        raise ConfigError(f"sweep resources.gpus={cfg.resources.gpus:g} but the trials' training config says "
                          f"device={device}: add device=auto (or cuda) to base_overrides; inside a trial Ray "
                          f"makes its GPU the only visible one (cuda:0)")


def run_trial(trial: dict[str, Any], sweep: dict[str, Any]) -> dict[str, Any]:
    """Train and evaluate one trial; returns its result (the runner writes it). Resumes a killed trial."""
    from crosshand.core.config import decode_config
    from crosshand.learn.evaluate import BASELINES, format_markdown
    from crosshand.learn.sweep.config import SweepConfig
    from crosshand.learn.train.config import TrainConfig
    from crosshand.learn.train.trainer import train

    cfg = decode_config(SweepConfig, sweep, "sweep")
    tc = decode_config(TrainConfig, trial_train_config(cfg, trial), f"trial {trial['id']}")
    # a shared training run (share_training) is trained by its first trial; the others resume it finished
    if cfg.hand_points:
        from crosshand.learn.data.mixture import load_source

        res = train(tc, episodes_by_source=[keep_hand_points(load_source(s, i), cfg.hand_points)
                                            for i, s in enumerate(tc.data.sources)], hand_points=cfg.hand_points)
    else:
        res = train(tc)
    ev, held_out, first = evaluate_trial(cfg, tc, trial, res.best_checkpoint)
    name = f"eval__{file_name(trial['target'])}.md" if "train_id" in trial else "eval.md"
    write_text_atomic(Path(tc.run_dir) / name, format_markdown(ev, f"Trial {trial['id']}: held-out episodes"))
    return {"trial": trial, "metrics": ev["all"]["model"], "baselines": {p: ev["all"][p] for p in BASELINES},
            "verdict": ev["verdict"]["all"], "groups": ev["groups"], "eval_episodes": [e.name for e in held_out],
            "episode_values": episode_values(ev), "eval_first_frame": first, "best_val_loss": res.best_val_loss,
            "epochs_run": res.epochs_run, "checkpoint": str(res.best_checkpoint)}


def evaluate_trial(cfg: SweepConfig, tc, trial: dict[str, Any], checkpoint) -> tuple[dict, list, int]:
    """The sweep's evaluation of one trial's checkpoint: (evaluate_episodes' result, the held-out episodes,
    the first frame). The held-out split of the target data by the training config's val_fraction and
    split_seed, the sweep's hand points and measured-cloud points; run_trial and the per-episode backfill
    (learn/sweep/episodes.py) share it, so a backfilled value is the one the trial would have stored."""
    from crosshand.learn.checkpoint import load_world_model, resolve_device
    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.data.mixture import split_episodes
    from crosshand.learn.evaluate import evaluate_episodes

    files = expand_paths(trial["eval"]["path"])
    eps = [e for e in (load_episode(f) for f in files) if e.domain == trial["eval"]["domain"]]
    _, held_out = split_episodes(keep_hand_points(eps, cfg.hand_points), tc.data.val_fraction, tc.data.split_seed)
    held_out = subsample_measured(held_out, cfg.eval_points)
    if not held_out:
        raise ValueError(f"trial {trial['id']}: no held-out episodes in {trial['eval']['path']} "
                         f"(val_fraction={tc.data.val_fraction})")
    device = resolve_device(tc.device)
    model = load_world_model(checkpoint, device)
    first = max(cfg.eval_first_frame, model.cfg.history)
    ev = evaluate_episodes(model, held_out, cfg.eval_horizons, device, emd=cfg.eval_emd, first_frame=first)
    return ev, held_out, first


def episode_values(ev: dict) -> dict[str, Any]:
    """Per-episode values of an evaluation, for paired comparisons between trials scored on the same
    episodes (learn/sweep/paired.py): {"episodes": [names], predictor: {metric: [value or None per episode]}}
    for the model and each baseline."""
    rows = ev["episodes"]
    predictors = list(rows[0]["values"]) if rows else []  # the model and whichever baselines the evaluation ran
    return {"episodes": [r["episode"] for r in rows],
            **{p: {m: [r["values"][p].get(m) for r in rows] for m in ev["metrics"]} for p in predictors}}


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    return write_bytes_atomic(path, json.dumps(obj, indent=1, default=float).encode())


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_bytes_atomic(path, text.encode())


def absolutize_paths(cfg: SweepConfig) -> SweepConfig:
    """Make every path of the sweep absolute (against the driver's working directory): Ray workers
    may run elsewhere. On a multi-host cluster the paths must name shared storage."""
    import dataclasses

    def ab(p: str) -> str:
        return os.path.abspath(os.path.expanduser(p)) if p else p

    return dataclasses.replace(cfg, base_config=ab(cfg.base_config), out_dir=ab(cfg.out_dir), data_path=ab(cfg.data_path),
                               sim_path=ab(cfg.sim_path), real_path=ab(cfg.real_path))


def sweep_dict(cfg: SweepConfig) -> dict[str, Any]:
    return config_to_dict(cfg)


def load_sweep_config(path: str | None, overrides=()) -> SweepConfig:
    return load_config(SweepConfig, path, overrides)


# sweep keys that say how to run, not what: a re-run may change them
EXECUTION_KEYS = ("backend", "ray_address", "num_cpus", "num_gpus", "resources.")
# keys added after sweeps were first written, with their defaults: left out of the identity at the
# default, so a folder written before they existed is still the same sweep
LATER_KEYS = {"eval_first_frame": 0, "hand_points": 0, "share_training": False, "eval_points": 0,
              "subset_sizes": [], "subsets_per_size": 3, "subset_seed": 0, "train_pool": []}


# sweep keys that only list which trials to run: a trial of seed s (or ratio r, or the sim-only row)
# is trained and scored alike whatever else the lists hold (its id names them), so a re-run may add
# seeds or ratios to a folder and its finished trials are reused (the tables read every result there)
GROWABLE_KEYS = ("seeds", "ratios", "include_sim_only")


def sweep_identity(cfg: SweepConfig) -> dict[str, Any]:
    """What a sweep's results depend on: its config (less EXECUTION_KEYS and GROWABLE_KEYS) and the
    base preset's text."""
    import hashlib

    from crosshand.learn.train.run_dir import flatten

    keys = {k: v for k, v in flatten(config_to_dict(cfg)).items()
            if not any(k == e or (e.endswith(".") and k.startswith(e)) for e in EXECUTION_KEYS)
            and not (k in LATER_KEYS and v == LATER_KEYS[k]) and k not in GROWABLE_KEYS}
    base = Path(cfg.base_config)
    keys["base_config_sha256"] = hashlib.sha256(base.read_bytes()).hexdigest() if base.is_file() else ""
    return keys


def check_same_sweep(cfg: SweepConfig) -> None:
    """ConfigError when out_dir holds a sweep of another config or base preset (its results would be
    reported as this one's): the differing keys are named. Writes the identity of a new sweep."""
    from crosshand.core.errors import ConfigError

    path = Path(cfg.out_dir) / "sweep_identity.json"
    mine = sweep_identity(cfg)
    if path.is_file():
        # folders written before GROWABLE_KEYS left the identity still carry them: not compared
        old = {k: v for k, v in json.loads(path.read_text()).items() if k not in GROWABLE_KEYS}
        diff = sorted(k for k in set(old) | set(mine) if old.get(k) != mine.get(k))
        if diff:
            raise ConfigError(f"{cfg.out_dir} holds a sweep with another config (differs in {', '.join(diff[:8])}): "
                              f"use a new out_dir (its finished trials would be reported as this sweep's)")
        return
    write_json_atomic(path, mine)
