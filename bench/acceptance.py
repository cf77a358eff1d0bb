"""World-model acceptance, end to end: train on some hands, evaluate on a hand never seen, write the table.

Per task and held-out hand: our model (configs/learn/<task>.yaml), the same without history
features (the velocity-input measurement) and the DPI-Net configuration
(configs/learn/dpi_net_<task>.yaml) are trained on the other hands' episodes with the same
budget (optimiser steps x batch), then every episode of the held-out hand is evaluated with the
baselines (crosshand.learn.evaluate; "pushed out of the hand" on rigid objects only). All
predictors are scored on the same frames (windows and rollouts start at the largest history of
the compared models).

    .venv/bin/python bench/acceptance.py --data runs/acceptance/data --tasks push plasticine \\
        --hands ability xhand allegro --held-out allegro --steps 1500 --batch 32 --device auto \\
        --out docs/results.md --json runs/acceptance/results.json

--data is a `crosshand generate` output root (<data>/<hand>/<task>/*.h5); --eval-data another
root to read the held-out hand from (more held-out episodes than the training root has). The table, the command
that made it, the device and the wall times go to --out; every number with its interval to --json.

Training seeds: `--seeds 0 1 2` trains every model once per seed (rows "LABEL [seed N]"), and
`--merge` of runs made with other --seed values names their rows the same way. The table then gets
a seed section: per model the seed mean, standard deviation and range of each column, the columns
its seed mean wins, and its differences to the best rival (and an ablation's to the preset) paired
by seed with a Student-t interval over the seeds. The per-episode intervals are the uncertainty over
the held-out episodes at one seed; the seed-paired ones the uncertainty over training seeds.

Stopped runs resume: every model trains in its own folder under --work (named by model, training
hands and seed), so the same command again continues each training after its last finished epoch
(the trainer's resume, learn/train/trainer.py; the epoch cut short is lost) and does not train a
finished one again; a folder moved or copied to another --work resumes the same way. A resumed row's
train time is this process's share (the table says so).
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from crosshand.core.config import load_config
from crosshand.core.paths import REPO_ROOT

COLUMNS = (("one_step_mse", "one-step MSE [m²]"), ("rollout10_mse", "10-step MSE [m²]"),
           ("one_step_chamfer", "one-step Chamfer [m]"), ("rollout10_chamfer", "10-step Chamfer [m]"),
           ("rollout10_emd", "10-step EMD [m]"))
MODELS = {  # label -> (preset, extra overrides)
    "ours": ("configs/learn/{task}.yaml", []),
    "ours, no history": ("configs/learn/{task}.yaml", ["model.history=0", "data.history=0"]),
    "DPI-Net config": ("configs/learn/dpi_net_{task}.yaml", []),
}
BASELINE_LABELS = {"nothing_moves": "nothing moves", "constant_velocity": "constant velocity",
                   "follows_hand": "follows the hand in contact", "pushed_out": "pushed out of the hand"}


def load_episodes(a, hand: str, task: str, root: str | None = None) -> list:
    """The episodes of one hand and task under `root` (default --data); with --hand-points N, each keeps N of its hand particles
    (farthest point sampling on the first frame, the same particles in every frame): the reduced
    size for CPUs, applied alike to training and evaluation."""
    from crosshand.learn.data.episodes import expand_paths, load_episode
    from crosshand.learn.sweep.reduce import keep_hand_points  # the sweeps' reduction: one rule for both

    eps = [load_episode(f) for f in expand_paths(str(Path(root or a.data) / hand / task))]
    return keep_hand_points(eps, a.hand_points or 0)


def eval_root(a) -> str:
    """Where the held-out hand's episodes are read: --eval-data, else --data (the training root)."""
    return getattr(a, "eval_data", None) or a.data


def model_table(a) -> dict:
    """label -> (preset, overrides): the chosen standard rows, then every --variant (ablations)."""
    table = {label: MODELS[label] for label in a.models}
    for name, *overrides in a.variant or []:
        table[name] = ("configs/learn/{task}.yaml", overrides)
    return table


def seeds_of(a) -> list[int]:
    """The training seeds of a run: --seeds, else the one --seed."""
    return list(a.seeds) if getattr(a, "seeds", None) else [a.seed]


def seeded(label: str, seed: int) -> str:
    """The row label of one seed's training of a model ("ours [seed 1]")."""
    return f"{label} [seed {seed}]"


SEEDED = re.compile(r"^(?P<label>.*) \[seed (?P<seed>-?\d+)\]$")


def train_one(task: str, label: str, train_hands: list[str], a, work: Path, seed: int | None = None):
    from crosshand.learn.train.config import TrainConfig
    from crosshand.learn.train.trainer import train

    preset, extra = model_table(a)[label]
    seed = a.seed if seed is None else seed
    sources = ", ".join(f"{{path: {Path(a.data) / h / task}, domain: sim, name: {h}}}" for h in train_hands)
    # one folder per seed (seed 0 of a one-seed run keeps the plain name): a folder holds one run, and
    # a run of another seed in it would be resumed, not trained
    tail = f"__seed{seed}" if (getattr(a, "seeds", None) or seed != 0) else ""
    run = work / task / f"{label.replace(' ', '_').replace(',', '')}__{'+'.join(train_hands)}{tail}"
    overrides = [f"data.sources=[{sources}]", f"run_dir={run}", f"device={a.device}", f"optim.batch_size={a.batch}",
                 f"optim.epochs={a.epochs}", f"optim.steps_per_epoch={max(1, a.steps // a.epochs)}",
                 "early_stopping_patience=0", "final_eval=false", "progress=false", f"seed={seed}",
                 f"keep_epoch_checkpoints={str(bool(getattr(a, 'curve', False))).lower()}", *extra]
    cfg = load_config(TrainConfig, str(REPO_ROOT / preset.format(task=task)), overrides)
    t0 = time.perf_counter()
    res = train(cfg, episodes_by_source=[load_episodes(a, h, task) for h in train_hands], hand_points=a.hand_points or 0)
    return res, time.perf_counter() - t0, cfg


def evaluate_models(task: str, held_out: str, trained: dict, a) -> dict:
    from crosshand.learn.checkpoint import load_world_model, resolve_device
    from crosshand.learn.evaluate import evaluate_episodes

    device = resolve_device(a.device)
    root = eval_root(a)
    episodes = load_episodes(a, held_out, task, root)
    if not episodes:
        raise SystemExit(f"no episodes of {held_out}/{task} under {root}")
    models = {label: load_world_model(res.best_checkpoint, device) for label, (res, _, _) in trained.items()}
    first = max([a.first_frame] + [m.cfg.history for m in models.values()])
    out = {"episodes": len(episodes), "first_frame": first, "predictors": {}, "per_episode": {}}
    baselines, baseline_rows = {}, {}
    for label, m in models.items():
        t0 = time.perf_counter()
        ev = evaluate_episodes(m, episodes, horizons=(5, 10), device=device, emd=True, first_frame=first)
        print(f"  evaluated {label} in {time.perf_counter() - t0:.0f} s", flush=True)
        out["predictors"][label] = ev["all"]["model"]
        out["per_episode"][label] = _episode_values(ev["episodes"], "model")
        for b, name in BASELINE_LABELS.items():
            if not any(ev["all"][b][k]["applicable"] for k, _ in COLUMNS):
                continue  # pushed_out on a deformable object: no row rather than a row of n/a
            baselines[name] = ev["all"][b]  # the same frames for every model: the same values
            baseline_rows[name] = _episode_values(ev["episodes"], b)
    out["predictors"].update(baselines)
    out["per_episode"].update(baseline_rows)
    if getattr(a, "curve", False):
        out["curve"] = evaluate_curves(episodes, trained, a, first, device)
    return out


def evaluate_curves(episodes: list, trained: dict, a, first: int, device) -> dict[str, list[dict]]:
    """label -> per kept epoch checkpoint (epoch order): {"epoch", "steps" (optimiser steps done),
    "model": the column stats on the held-out episodes, scored on the same frames as the final rows,
    "per_episode": column -> the episodes' values (for paired comparisons)}."""
    from crosshand.learn.checkpoint import load_world_model
    from crosshand.learn.evaluate import evaluate_episodes
    from crosshand.learn.train.run_dir import RunPaths

    steps_per_epoch = max(1, a.steps // a.epochs)
    curves = {}
    for label, (res, _, _) in trained.items():
        points = []
        for epoch, path in RunPaths(Path(res.run_dir)).epoch_checkpoints():
            ev = evaluate_episodes(load_world_model(path, device), episodes, horizons=(5, 10), device=device,
                                   emd=True, first_frame=first)
            points.append({"epoch": epoch, "steps": (epoch + 1) * steps_per_epoch,
                           "model": {k: ev["all"]["model"][k] for k, _ in COLUMNS},
                           "per_episode": _episode_values(ev["episodes"], "model")})
        print(f"  learning curve of {label}: {len(points)} checkpoints", flush=True)
        curves[label] = points
    return curves


def curve_mean(curves: dict[str, list[dict]], rows: dict[int, str]) -> list[dict]:
    """The seed mean of a model's learning curves at the steps every seed has: [{"steps", column: mean}]."""
    per_seed = [{p["steps"]: p["model"] for p in curves[rows[s]]} for s in sorted(rows) if rows[s] in curves]
    if len(per_seed) < 2:
        return []
    common = sorted(set.intersection(*(set(c) for c in per_seed)))
    return [{"steps": st, **{k: float(np.mean([c[st][k]["mean"] for c in per_seed])) for k, _ in COLUMNS}}
            for st in common]


def curve_lines(r: dict) -> list[str]:
    """Markdown: per model with a learning curve, every column after each epoch against the best baseline
    of the column (bold: below every baseline), and the seed mean where a model has several seeds."""
    ev = r["eval"]
    curves, preds = ev.get("curve") or {}, ev["predictors"]
    if not curves:
        return []
    baselines = [b for b in BASELINE_LABELS.values() if b in preds]
    best = {k: min(baselines, key=lambda b: preds[b][k]["mean"]) for k, _ in COLUMNS}
    head = ["| optimiser steps | " + " | ".join(c for _, c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    foot = "| best baseline | " + " | ".join(f"{preds[best[k]][k]['mean']:.2e} ({best[k]})" for k, _ in COLUMNS) + " |"

    def cell(k, v):
        if v is None or not np.isfinite(v):
            return "n/a"
        return f"**{v:.2e}**" if v < preds[best[k]][k]["mean"] else f"{v:.2e}"

    lines = []
    for label, points in curves.items():
        if not points:
            continue
        lines += [f"Learning curve of {label} (each epoch's weights on the held-out episodes; bold: below every "
                  "baseline):", "", *head]
        lines += [f"| {p['steps']} | " + " | ".join(cell(k, p["model"][k]["mean"]) for k, _ in COLUMNS) + " |"
                  for p in points]
        lines += [foot, ""]
        last, per = points[-1], ev.get("per_episode", {})
        if "per_episode" in last and all(best[k] in per for k, _ in COLUMNS):
            cells = []
            for key, name in COLUMNS:
                d = paired_difference(last["per_episode"][key], per[best[key]][key])
                tag = {"better": " (significant)", "worse": " (significantly worse)"}.get(significance(d), "")
                cells.append(f"{name.split(' [')[0]} {d['mean']:+.2e} ± {d['ci95']:.0e}{tag}")
            lines += [f"After {last['steps']} steps, paired per episode to the best baseline of each column: "
                      + "; ".join(cells) + ".", ""]
    for g, rows in seed_groups(curves).items():
        mean = curve_mean(curves, rows)
        if mean:
            lines += [f"Learning curve of {g}, mean over seeds {', '.join(str(s) for s in sorted(rows))}:", "", *head]
            lines += [f"| {p['steps']} | " + " | ".join(cell(k, p[k]) for k, _ in COLUMNS) + " |" for p in mean]
            lines += [foot, ""]
    return lines


def _episode_values(rows: list[dict], predictor: str) -> dict[str, list]:
    """column -> the per-episode values of one predictor (episode order), for paired comparisons."""
    return {key: [r["values"][predictor].get(key) for r in rows] for key, _ in COLUMNS}


def paired_difference(mine: list, other: list) -> dict:
    """Mean and 95% interval of the per-episode difference mine - other (the same episodes, so the
    episode-to-episode spread that both share cancels): negative with an interval below 0 is a
    significant win."""
    from crosshand.learn.evaluate.stats import mean_ci95

    d = [None if a is None or b is None else a - b for a, b in zip(mine, other)]
    mean, ci, n = mean_ci95(d)
    return {"mean": mean, "ci95": ci, "n": n}


def significance(d: dict) -> str | None:
    """"better" or "worse" where a difference's 95% interval (d: mean, ci95, n) excludes 0, else None."""
    if d["mean"] + d["ci95"] < 0:
        return "better"
    if d["mean"] - d["ci95"] > 0:
        return "worse"
    return None


def paired_lines(r: dict, label: str, against: list[str], what: str = "the best rival of each column") -> list[str]:
    """Markdown lines: per column, the paired difference of `label` to its nearest rival in `against`."""
    per = r["eval"].get("per_episode", {})
    preds = r["eval"]["predictors"]
    if label not in per or not all(o in per for o in against):
        return []
    cells, sig = [], 0
    for key, name in COLUMNS:
        rivals = [o for o in against if preds[o][key]["n"]]
        if not rivals or not preds[label][key]["n"]:
            continue
        best = min(rivals, key=lambda o: preds[o][key]["mean"])
        d = paired_difference(per[label][key], per[best][key])
        won = d["n"] > 1 and significance(d) == "better"
        lost = d["n"] > 1 and significance(d) == "worse"
        sig += won
        cells.append(f"{name.split(' [')[0]} vs {best}: {d['mean']:+.2e} ± {d['ci95']:.0e}"
                     + (" (significant)" if won else " (significantly worse)" if lost else ""))
    return [f"{label}, paired per-episode differences to {what} (negative: lower error; "
            f"significant where the 95% interval excludes 0, {sig} of {len(cells)}): " + "; ".join(cells) + ".", ""]


def _cell(s: dict) -> str:
    if not s["applicable"]:
        return "n/a"
    if s["nonfinite"]:
        return f"NaN/inf in {s['nonfinite']}/{s['applicable']}"
    return f"{s['mean']:.2e} ± {s['ci95']:.0e}"


def wins(preds: dict, label: str, against: list[str]) -> list[str]:
    """Columns where `label` has a lower mean than every predictor in `against`."""
    won = []
    for key, _ in COLUMNS:
        mine = preds[label][key]
        if mine["n"] and not mine["nonfinite"] and all(preds[o][key]["n"] and mine["mean"] < preds[o][key]["mean"]
                                                       for o in against):
            won.append(key)
    return won


def markdown(results: dict, a, argv: list[str]) -> str:
    lines = ["# World-model acceptance", "",
             "Per task, models trained on the other hands' simulated episodes and evaluated on **every episode of "
             "a hand never seen in training**. Means over episodes ± the 95% confidence interval; rollouts are "
             "open loop under the recorded hand motion from the first frame, the contact onset and the middle "
             "of each episode (averaged). **Bold**: the lowest value of the column.", "",
             f"Command: `{' '.join(shlex.quote(x) for x in argv)}`", "",
             f"Machine: {results['machine']}. Budget per model: {a.steps} optimiser steps of batch {a.batch} "
             f"({a.epochs} epochs), the same for every model of a task. Particles: "
             + (f"**reduced size**, {a.hand_points} of each hand's particles (farthest point sampling), all "
                f"object particles." if a.hand_points else "as generated.") , ""]
    for key, r in results["runs"].items():
        task, held = key.split("/")
        preds = r["eval"]["predictors"]
        lines += [f"## {task}: held-out {held} ({r['eval']['episodes']} episodes; trained on "
                  f"{', '.join(r['train_hands'])}; frames from t = {r['eval']['first_frame']})", "",
                  "| predictor | " + " | ".join(c for _, c in COLUMNS) + " | train time |",
                  "|---" * (len(COLUMNS) + 2) + "|"]
        best = {k: min((p[k]["mean"] for p in preds.values() if p[k]["n"] and not p[k]["nonfinite"]), default=None)
                for k, _ in COLUMNS}
        for label, p in preds.items():
            cells = [(f"**{_cell(p[k])}**" if best[k] is not None and p[k]["n"] and p[k]["mean"] == best[k]
                      else _cell(p[k])) for k, _ in COLUMNS]
            t, e = r["train_s"].get(label), r.get("resumed", {}).get(label)
            t = "" if t is None else f"{t:.0f} s" + ("" if e is None else f" (resumed after epoch {e}: this process only)")
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {t} |")
        roots = r.get("train_data", {})
        if len(set(roots.values())) > 1:  # merged rows trained on other episodes of the training hands
            lines += ["", "Training episodes per row: " + "; ".join(f"{k}: {v}" for k, v in roots.items()) + "."]
        lines.append("")
        baselines = list(BASELINE_LABELS.values())
        dpi = ["DPI-Net config"] if "DPI-Net config" in preds else []
        # rows of one seed of a model trained at several: compared in the seed section below
        multi = {row for rows in seed_groups(preds).values() if len(rows) > 1 for row in rows.values()}
        for label in [x for x in preds if x not in baselines + dpi and x not in multi]:
            if label == "ours":
                against, what = [x for x in preds if x != "ours"], "every other row"
            else:  # an ablation variant: against what the acceptance asks for
                against, what = baselines + dpi, "the baselines" + (" and the DPI-Net config" if dpi else "")
            won = wins(preds, label, against)
            lines += [f"{label} beats {what} on {len(won)} of {len(COLUMNS)} columns"
                      + ("" if len(won) == len(COLUMNS) else
                         f" (not on: {', '.join(k for k, _ in COLUMNS if k not in won)})") + ".", ""]
            lines += paired_lines(r, label, against)
            if label != "ours" and "ours" in preds:  # an ablation against the preset it changes
                lines += paired_lines(r, label, ["ours"], "the preset (ours)")
        lines += seed_lines(r)
        lines += curve_lines(r)
        if "ours" in preds and "ours, no history" in preds:
            hist = wins(preds, "ours", ["ours, no history"])
            lines += [f"History (velocity) input: ours with history beats ours without on {len(hist)} of "
                      f"{len(COLUMNS)} columns.", ""]
    return "\n".join(lines) + "\n"


MERGE_KEYS = ("hands", "steps", "epochs", "batch", "hand_points")


def merge_results(runs: list[dict], names: list[str]) -> dict:
    """One results dict from several (bench --merge): the rows of every run, per task and held-out
    hand. Refused unless the runs share the evaluated data, hands, budget and seed (MERGE_KEYS) and,
    per task, the episodes and first evaluated frame; the baselines are then the same numbers. The
    training data may differ (a row trained on more episodes): each row keeps its root in
    `train_data`, listed under the table."""
    first = runs[0]
    for r, name in zip(runs[1:], names[1:]):
        diff = [k for k in MERGE_KEYS if r["args"].get(k) != first["args"].get(k)]
        if eval_root(argparse.Namespace(**r["args"])) != eval_root(argparse.Namespace(**first["args"])):
            diff.insert(0, "evaluated data (--eval-data, else --data)")
        if diff:
            raise SystemExit(f"--merge: {name} differs from {names[0]} in {', '.join(diff)}")
    seeds = sorted({s for r in runs for s in seeds_of(argparse.Namespace(**r["args"]))})
    if len(seeds) > 1:  # runs of other seeds: every plain model row is named by its seed
        runs = [_label_seed(r) for r in runs]
    out = {"machine": first["machine"], "args": {**first["args"], "seeds": seeds if len(seeds) > 1 else None},
           "runs": {}, "merged_from": list(names)}
    for r, name in zip(runs, names):
        if r["machine"] != out["machine"]:
            out["machine"] += f"; {r['machine']}"
        for key, run in r["runs"].items():
            have = out["runs"].get(key)
            if have is None:
                out["runs"][key] = json.loads(json.dumps(run))
                continue
            ev, new = have["eval"], run["eval"]
            if (ev["episodes"], ev["first_frame"]) != (new["episodes"], new["first_frame"]):
                raise SystemExit(f"--merge: {name} evaluated {key} on other frames ({new['episodes']} episodes "
                                 f"from t = {new['first_frame']}, not {ev['episodes']} from t = {ev['first_frame']})")
            baselines = set(BASELINE_LABELS.values())
            models = {k: v for k, v in ev["predictors"].items() if k not in baselines}
            models.update({k: v for k, v in new["predictors"].items() if k not in baselines})
            ev["predictors"] = {**models, **{k: v for k, v in ev["predictors"].items() if k in baselines}}
            ev.setdefault("per_episode", {}).update(new.get("per_episode", {}))
            ev.setdefault("curve", {}).update(new.get("curve", {}))
            have["train_s"].update(run["train_s"])
            have.setdefault("resumed", {}).update(run.get("resumed", {}))
            have.setdefault("train_data", {}).update(run.get("train_data", {}))
    return out


def _label_seed(r: dict) -> dict:
    """A copy of a run whose model rows without a seed in their label get its --seed ("ours" ->
    "ours [seed 1]"); baselines keep their names (they do not depend on a seed)."""
    r = json.loads(json.dumps(r))
    seed = r["args"].get("seed", 0)

    def name(label):
        return label if label in BASELINE_LABELS.values() or SEEDED.match(label) else seeded(label, seed)

    for run in r["runs"].values():
        ev = run["eval"]
        ev["predictors"] = {name(k): v for k, v in ev["predictors"].items()}
        ev["per_episode"] = {name(k): v for k, v in ev.get("per_episode", {}).items()}
        ev["curve"] = {name(k): v for k, v in ev.get("curve", {}).items()}
        run["train_s"] = {name(k): v for k, v in run["train_s"].items()}
        run["resumed"] = {name(k): v for k, v in run.get("resumed", {}).items()}
        run["train_data"] = {name(k): v for k, v in run.get("train_data", {}).items()}
    return r


def seed_groups(labels) -> dict[str, dict[int, str]]:
    """model label -> {seed: row label} for the rows named "LABEL [seed N]"."""
    groups: dict[str, dict[int, str]] = {}
    for row in labels:
        m = SEEDED.match(row)
        if m:
            groups.setdefault(m["label"], {})[int(m["seed"])] = row
    return groups


def seed_summary(preds: dict, rows: dict[int, str]) -> dict[str, dict]:
    """column -> mean over seeds of the column's episode mean, the seeds' standard deviation
    (ddof 1) and range, and the seeds' values."""
    out = {}
    for key, _ in COLUMNS:
        v = np.array([preds[rows[s]][key]["mean"] for s in sorted(rows)], np.float64)
        out[key] = {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else float("nan"),
                    "range": float(v.max() - v.min()), "values": v.tolist()}
    return out


def seed_paired(preds: dict, mine: dict[int, str], other: dict[int, str] | str) -> dict[str, dict]:
    """column -> the difference mine - other of the episode means, paired by seed (the same seed:
    the same batch order, and the same initial weights where the networks match), its mean over
    the common seeds and 95% Student-t interval over them: the training-seed uncertainty of the
    difference (the episodes fixed). `other` a baseline row name: the same value for every seed."""
    from crosshand.core.stats import t_half_width

    seeds = sorted(set(mine) & (set(other) if isinstance(other, dict) else set(mine)))
    out = {}
    for key, _ in COLUMNS:
        d = [preds[mine[s]][key]["mean"] - preds[other[s] if isinstance(other, dict) else other][key]["mean"]
             for s in seeds]
        out[key] = {"mean": float(np.mean(d)), "ci95": t_half_width(d), "n": len(d)}
    return out


def seed_lines(r: dict) -> list[str]:
    """Markdown: per model trained at several seeds, the seed mean and spread of every column, the
    columns its seed mean wins, and its seed-paired differences to the best rival of each column."""
    preds = r["eval"]["predictors"]
    groups = {k: v for k, v in seed_groups(preds).items() if len(v) > 1}
    if not groups:
        return []
    summary = {g: seed_summary(preds, rows) for g, rows in groups.items()}
    lines = ["Seed spread: per model, the mean over its training seeds of each column's episode mean ± the "
             "seeds' standard deviation (range in brackets); seeds " + "; ".join(
                 f"{g}: {', '.join(str(s) for s in sorted(rows))}" for g, rows in groups.items()) + ".", "",
             "| model (seed mean ± sd [range]) | " + " | ".join(c for _, c in COLUMNS) + " |",
             "|---" * (len(COLUMNS) + 1) + "|"]
    for g in groups:
        cells = [f"{summary[g][k]['mean']:.2e} ± {summary[g][k]['sd']:.0e} [{summary[g][k]['range']:.0e}]"
                 for k, _ in COLUMNS]
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    lines.append("")
    baselines = list(BASELINE_LABELS.values())
    for g, rows in groups.items():
        won, cells, sig = [], [], 0
        for key, name in COLUMNS:
            rivals = {b: preds[b][key]["mean"] for b in baselines if b in preds and preds[b][key]["n"]}
            rivals.update({o: summary[o][key]["mean"] for o in groups if o != g})
            best = min(rivals, key=rivals.get)
            if summary[g][key]["mean"] < rivals[best]:
                won.append(key)
            d = seed_paired(preds, rows, groups[best] if best in groups else best)[key]
            ok = d["n"] > 1 and significance(d) == "better"
            bad = d["n"] > 1 and significance(d) == "worse"
            sig += ok
            cells.append(f"{name.split(' [')[0]} vs {best}: {d['mean']:+.2e} ± {d['ci95']:.0e} ({d['n']} seeds"
                         + (", significant" if ok else ", significantly worse" if bad else "") + ")")
        lines += [f"{g}: the seed mean beats every other model's seed mean and the baselines on {len(won)} of "
                  f"{len(COLUMNS)} columns" + ("" if len(won) == len(COLUMNS) else
                                              f" (not on: {', '.join(k for k, _ in COLUMNS if k not in won)})")
                  + f"; seed-paired differences to the best rival of each column ({sig} significant): "
                  + "; ".join(cells) + ".", ""]
        if g != "ours" and "ours" in groups:  # an ablation against the preset it changes, seed by seed
            d = seed_paired(preds, rows, groups["ours"])
            lines += [f"{g} - ours, paired by seed: " + "; ".join(
                f"{name.split(' [')[0]} {d[key]['mean']:+.2e} ± {d[key]['ci95']:.0e} ({d[key]['n']} seeds)"
                for key, name in COLUMNS) + ".", ""]
    return lines


SECTION_BEGIN, SECTION_END = "<!-- bench/acceptance.py: begin -->", "<!-- bench/acceptance.py: end -->"


def write_section(path: Path, md: str) -> None:
    """Write md into `path` between this script's markers: the rest of the file (other sections)
    is kept; a file without the markers gets the section appended, a missing file is created."""
    from crosshand.core.sections import write_section as write_marked

    write_marked(path, SECTION_BEGIN, SECTION_END, md)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="crosshand generate output root: <data>/<hand>/<task>/*.h5")
    p.add_argument("--tasks", nargs="+", default=["push", "plasticine"])
    p.add_argument("--eval-data", default=None,
                   help="read the held-out hand's episodes from this generate root instead of --data (e.g. "
                        "more held-out episodes than the training root has)")
    p.add_argument("--hands", nargs="+", required=True, help="all hands of the data")
    p.add_argument("--held-out", nargs="+", required=True, help="each one in turn is held out (trained on the others)")
    p.add_argument("--models", nargs="*", default=list(MODELS), choices=list(MODELS))
    p.add_argument("--variant", nargs="+", action="append", metavar=("LABEL", "OVERRIDE"),
                   help="an extra row: the task's preset (configs/learn/<task>.yaml) with these dotted "
                        "overrides, e.g. --variant unroll3 loss.unroll=3 (repeatable; for ablations)")
    p.add_argument("--steps", type=int, default=1500, help="optimiser steps per model")
    p.add_argument("--epochs", type=int, default=15)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--device", default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, nargs="+",
                   help="train every model once per seed (rows 'LABEL [seed N]') and add the seed-to-seed "
                        "spread and the seed-paired comparisons to the table")
    p.add_argument("--hand-points", type=int, default=0,
                   help="keep this many hand particles per episode (reduced size for CPUs; 0: all)")
    p.add_argument("--first-frame", type=int, default=0,
                   help="score windows and rollouts from this frame on (at least the largest model history), "
                        "so that runs of models with other history lengths can be merged")
    p.add_argument("--curve", action="store_true",
                   help="keep every epoch's weights and score each on the held-out episodes: the learning "
                        "curve of every column (one evaluation per epoch and model)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--work", default="runs/acceptance/work", help="run folders of the trainings")
    p.add_argument("--out", default="docs/results.md")
    p.add_argument("--json", default="runs/acceptance/results.json")
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="train nothing: one table from the rows of earlier runs' --json files (the same data, "
                        "hands, budget and evaluation frames), written to --out and --json")
    a = p.parse_args(argv)
    if a.merge:
        results = merge_results([json.loads(Path(f).read_text()) for f in a.merge], a.merge)
        merged = argparse.Namespace(**results["args"])
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(results, indent=1))
        md = markdown(results, merged, ["bench/acceptance.py", *argv])
        write_section(Path(a.out), md)
        print(md)
        return 0
    import torch

    from crosshand.learn.checkpoint import resolve_device

    if a.threads:
        torch.set_num_threads(a.threads)
    dev = resolve_device(a.device)
    machine = (f"{torch.cuda.get_device_name(dev)} (CUDA)" if dev.type == "cuda"
               else f"CPU, {torch.get_num_threads()} threads ({platform.processor() or platform.machine()})")
    results = {"machine": machine, "args": vars(a), "runs": {}}
    work = Path(a.work)
    for task in a.tasks:
        for held in a.held_out:
            train_hands = [h for h in a.hands if h != held]
            trained, times, resumed = {}, {}, {}
            for label in model_table(a):
                for seed in seeds_of(a):
                    row = seeded(label, seed) if a.seeds else label
                    print(f"[{task} / held-out {held}] training {row} on {', '.join(train_hands)}", flush=True)
                    res, secs, _ = train_one(task, label, train_hands, a, work, seed)
                    trained[row] = (res, secs, None)
                    times[row] = secs
                    if res.resumed_from_epoch is not None:  # its time is this process's share only
                        resumed[row] = res.resumed_from_epoch
                    print(f"  {secs:.0f} s" + ("" if res.resumed_from_epoch is None else
                                              f" (resumed after epoch {res.resumed_from_epoch})")
                          + f", best validation {res.selection} {res.best_val_loss:.4g}", flush=True)
            ev = evaluate_models(task, held, trained, a)
            results["runs"][f"{task}/{held}"] = {"train_hands": train_hands, "train_s": times, "resumed": resumed, "eval": ev,
                                                 "train_data": {row: a.data for row in times}}
            Path(a.json).parent.mkdir(parents=True, exist_ok=True)
            Path(a.json).write_text(json.dumps(results, indent=1))
            md = markdown(results, a, ["bench/acceptance.py", *argv])  # after every task: a cut-off run keeps it
            write_section(Path(a.out), md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
