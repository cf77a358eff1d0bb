"""Step 2: two world models on the same budget. One co-trained on the simulated robot hands and the
measured human data at `train.cotrain_ratio` (1:1 by default, the paper's best), one on the
measured data alone (`crosshand train` on configs/learn/cotrain.yaml).

Both validate on the same held-out measured episodes (the split hashes episode names), and the
final evaluation scores them there against the simple-physics baselines (eval.md). The comparison
the index shows is the measured domain's rollout Chamfer distance with its 95% interval.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from crosshand.pipeline.data import MEASURED, SIM
from crosshand.pipeline.steps import Context, StepResult

MODELS = {"cotrain": "co-trained (sim + measured)", "human_only": "measured (human) only"}


def train_config(cfg: Any, data: Path, run_dir: Path, which: str):
    from crosshand.core.config import load_config
    from crosshand.core.paths import REPO_ROOT
    from crosshand.learn.train.config import TrainConfig

    t = cfg.train
    real = {"path": str(data / MEASURED / "*" / "plasticine"), "domain": "real", "weight": 1.0}
    sim = {"path": str(data / SIM / "*" / "plasticine"), "domain": "sim", "weight": 1.0}
    sources = [sim, real] if which == "cotrain" else [real]
    over = [f"data.sources={_flow(sources)}",
            f"data.cotrain_ratio={t.cotrain_ratio if which == 'cotrain' else 'null'}",
            f"data.val_fraction={t.val_fraction}", f"data.split_seed={t.split_seed}", f"data.resample_points={t.resample_points}",
            f"model.hidden={t.hidden}", f"model.n_clusters={t.n_clusters}", f"model.max_neighbors={t.max_neighbors}",
            f"optim.epochs={t.epochs}", f"optim.steps_per_epoch={t.steps_per_epoch}",
            f"optim.batch_size={t.batch_size}", f"eval.horizons={_flow(list(t.horizons))}",
            f"run_dir={run_dir}", "device=cpu", f"cpu_threads={t.cpu_threads}", f"progress={str(bool(cfg.progress)).lower()}",
            "early_stopping_patience=0", *t.overrides]
    preset = Path(t.preset)
    return load_config(TrainConfig, preset if preset.exists() else REPO_ROOT / preset, over)


def _flow(x: Any) -> str:
    import json

    return json.dumps(x)   # JSON is YAML flow syntax: one override value


def measured_row(eval_json: dict, horizon: int) -> dict[str, Any]:
    """The measured domain's rollout Chamfer (model and baselines) of a final evaluation."""
    groups = {k: v for k, v in eval_json["groups"].items() if k.endswith("/real")}
    if not groups:
        return {}
    g = next(iter(groups.values()))
    key = f"rollout{horizon}_chamfer"
    row = {}
    for pred in ("model", "nothing_moves", "constant_velocity", "follows_hand"):
        m = g.get(pred, {}).get(key, {})
        row[pred] = (m.get("mean"), m.get("ci95"))
    row["episodes"] = next(iter(eval_json["episodes_per_group"][k] for k in groups))
    return row


def per_episode(eval_json: dict, horizon: int) -> dict[str, float]:
    """episode file -> the model's measured-domain rollout Chamfer [m] (its value over the episode's
    rollout starts, as the evaluation averages them) of a final evaluation."""
    key = f"rollout{horizon}_chamfer"
    out = {}
    for ep in eval_json.get("episodes", []):
        if ep.get("domain") == "real":
            v = ep.get("values", {}).get("model", {}).get(key)
            if v is not None and math.isfinite(v):
                out[Path(ep["episode"]).name] = float(v)
    return out


def paired_difference(a: dict[str, float], b: dict[str, float]) -> tuple[float, float, int]:
    """(mean of a - b over the episodes both scored, 95% half-width (Student t, n - 1 dof; nan for
    n < 2), n). Both models are scored on the same held-out episodes, so the difference per episode
    removes what the episodes share (how much each one moves): a tighter test than two intervals."""
    import numpy as np

    from crosshand.core.stats import t_half_width

    common = sorted(set(a) & set(b))
    d = np.array([a[k] - b[k] for k in common], np.float64)
    if len(d) == 0:
        return math.nan, math.nan, 0
    if len(d) < 2:
        return float(d.mean()), math.nan, 1
    return float(d.mean()), t_half_width(d), len(d)


def paired_sentence(diff: tuple[float, float, int], horizon: int) -> str:
    """The paired difference in plain words: which way, and whether its interval excludes zero."""
    m, hw, n = diff
    if n == 0:
        return "no held-out measured episode scored by both models"
    if n < 2 or math.isnan(hw):
        return f"co-trained minus measured-only {m * 1e3:+.2f} mm on {n} episode (no interval from one)"
    sig = ("significant: the interval excludes zero" if abs(m) > hw else
           "not significant: the interval contains zero")
    return (f"co-trained minus measured-only, paired over {n} held-out episodes: {m * 1e3:+.2f} +- {hw * 1e3:.2f} mm "
            f"{horizon}-step Chamfer ({sig})")


def compare_models(rows: dict[str, dict[str, Any]], horizon: int) -> str:
    """One plain sentence: did the co-trained model beat the measured-only one on held-out measured
    data, and is the difference outside both 95% intervals."""
    co, hu = rows.get("cotrain", {}).get("model"), rows.get("human_only", {}).get("model")
    if not co or not hu or co[0] is None or hu[0] is None:
        return "no measured-domain evaluation to compare (no held-out measured episode)"
    (a, ca), (b, cb) = co, hu
    ca, cb = (0.0 if c is None or math.isnan(c) else c for c in (ca, cb))
    if abs(a - b) <= ca + cb:  # a lower mean inside both intervals is no win: say so first
        return (f"co-trained and measured-only do not differ on held-out measured data: {horizon}-step rollout "
                f"Chamfer {a * 1e3:.2f} vs {b * 1e3:.2f} mm (the 95% intervals overlap: not significant at this scale)")
    word = "beats" if a < b else "does not beat"
    return (f"co-trained {word} measured-only on held-out measured data: {horizon}-step rollout Chamfer "
            f"{a * 1e3:.2f} vs {b * 1e3:.2f} mm (the 95% intervals do not overlap)")


def horizon_room(signal: dict[str, float] | None, horizon: int, rows: dict[str, dict[str, Any]],
                 resample: int, points: int) -> str:
    """How much a perfect model could beat nothing-moves by at the scored horizon, in plain words:
    the dough's motion over `horizon` steps (at most horizon x the mean step motion) against the
    Chamfer of two observations of one unmoved state (the data step's noise, at the data's point
    count; at fewer resampled points the floor only rises). signal: {"motion", "step", "noise"} [mm]."""
    if not signal or not signal.get("noise"):
        return ""
    moved, noise = horizon * float(signal["step"]), float(signal["noise"])
    nm = [r["nothing_moves"][0] for r in rows.values() if r and r.get("nothing_moves", (None,))[0] is not None]
    text = (f"over {horizon} steps the measured dough moves at most {moved:.2f} mm ({horizon} x {signal['step']:.2f} mm "
            f"per step) against an observation floor of {noise:.2f} mm (two observations of one unmoved state, "
            f"{points} points"
            + (f"; the models see {resample} of them, where the floor is higher" if 0 < resample < points else "")
            + f"): signal / noise at this horizon {moved / noise:.2f}")
    if nm:
        text += (f"; nothing-moves scores {nm[0] * 1e3:.2f} mm, so even a perfect prediction gains at most "
                 f"{max(0.0, nm[0] * 1e3 - noise):.2f} mm")
    return text


def run(ctx: Context) -> StepResult:
    import json

    from crosshand.learn.train.trainer import train

    folder = ctx.folder("2_train")
    data = ctx.folder("1_data")
    res = StepResult()
    horizon = max(ctx.cfg.train.horizons)
    rows, episodes = {}, {}
    for which, title in MODELS.items():
        run_dir = folder / which
        result = train(train_config(ctx.cfg, data, run_dir, which))
        ev = json.loads((run_dir / "eval.json").read_text())
        rows[which] = measured_row(ev, horizon)
        episodes[which] = per_episode(ev, horizon)
        row = rows[which]
        if row:
            cells = {p: f"{v[0] * 1e3:.2f} ± {(v[1] or 0) * 1e3:.2f} mm" for p, v in row.items() if p != "episodes"}
            res.figures[f"{title}: held-out measured {horizon}-step Chamfer ({row['episodes']} episodes)"] = cells
        res.figures[f"{title}: epochs, best {result.selection}"] = f"{result.epochs_run}, {result.best_val_loss:.4g}"
        res.outputs[f"{which} checkpoint"] = ctx.rel(result.best_checkpoint)
        res.outputs[f"{which} eval.md"] = ctx.rel(run_dir / "eval.md")
        if (run_dir / "loss_curves.png").is_file():
            res.outputs[f"{which} loss plot"] = ctx.rel(run_dir / "loss_curves.png")
    paired = paired_sentence(paired_difference(episodes.get("cotrain", {}), episodes.get("human_only", {})), horizon)
    res.figures["paired difference (the same held-out episodes)"] = paired
    verdict = compare_models(rows, horizon) + "; " + paired
    res.figures["verdict"] = verdict
    res.notes.append(verdict + ".")
    signal = ctx.records.get("1_data", {}).get("figures", {}).get(
        f"{MEASURED} motion per episode / per step / observation noise [mm]") or {}
    room = horizon_room(next(iter(signal.values()), None), horizon, rows, ctx.cfg.train.resample_points,
                        ctx.cfg.measured.points)
    if room:
        res.figures[f"what a {horizon}-step prediction can gain on measured data"] = room
        res.notes.append(room + ".")
    for which, row in rows.items():
        if row and row["model"][0] is not None and row["follows_hand"][0] is not None \
                and row["model"][0] >= min(row["nothing_moves"][0], row["follows_hand"][0]):
            res.notes.append(f"The {MODELS[which]} model does not beat the simplest baseline (nothing moves / "
                             f"follows the hand) on measured data at this budget: see its eval.md.")
    return res
