"""Paired differences of a sweep's rows against a reference row, per held-out episode.

The tables' intervals are over trials (or episodes) of one row alone; rows scored on the same episodes
differ by much less than the spread between episodes (Fig. 4's ratios by 0.1-0.3 mm on a 6 mm error whose
episodes spread by +-0.3 mm), so the bars of the tables' charts hide them. Here each trial is compared
with the reference trial of the same seed on the same episodes:

- co-training (Fig. 4): a ratio's trial minus the ratio-0 (measured only) trial of its seed, per task;
- embodiment scaling (Fig. 2): a subset's trial minus the target-only trial of its seed, per task and target.

Per row and seed: d_e = the mean over the row's trials of that seed (Fig. 2's subsets) of the difference
on episode e; over seeds: d_e averaged over the seeds that have both trials. The row's value is the mean of
d_e over the episodes with a finite value in every trial, its interval the 95% Student-t interval over those
episodes (learn/evaluate/stats.py), "lower" how many d_e are below zero. The values come from the results'
episode_values (run_trial stores them; learn/sweep/episodes.py backfills older results).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from crosshand.learn.evaluate import mean_ci95

POOLED = "all"  # the seed column of a row pooled over its seeds


def episode_key(name: str) -> str:
    """An episode's identity across results: its file name. The stored names are paths as each process
    saw them (relative in one, absolute in another, another checkout's), and the generator's file names
    (<hand>-<task>-<index>.h5) are unique within a sweep's data."""
    return Path(name).name


def _episode_map(result: dict, metric: str) -> dict[str, float] | None:
    """episode key -> the model's finite value of `metric`; None without per-episode values."""
    ev = result.get("episode_values")
    if not ev or not ev.get("episodes"):
        return None
    vals = ev.get("model", {}).get(metric, [])
    keys = [episode_key(e) for e in ev["episodes"]]
    if len(set(keys)) != len(keys):
        raise ValueError(f"trial {result['trial']['id']}: two held-out episodes share a file name, so they cannot "
                         f"be paired with other trials' by name")
    return {k: float(v) for k, v in zip(keys, vals) if v is not None and math.isfinite(v)}


def _ratio_key(r: dict):
    t = r["trial"]
    return "sim_only" if t["ratio"] is None else float(t["ratio"])


def _label_order(label) -> float:
    if label == "sim_only":
        return math.inf
    return float(label)


def _groups(results: list[dict], kind: str):
    """(panel, label, seed) -> [results], the reference label, and a sort key for labels.
    panel: (task,) for co-training, (task, target) for scaling; label: the ratio ('sim_only') or the
    table's train label ('1 others', 'all'); x for the scaling labels (the chart's position)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    xs: dict[tuple, float] = {}
    for r in results:
        t = r["trial"]
        if t.get("kind") != kind:
            continue
        if kind == "cotrain_ratio":
            panel, label = (t["task"],), _ratio_key(r)
            xs[(panel, label)] = _label_order(label)
        else:
            panel = (t["task"], t["target"])
            label = t["group"] if t["group"] in ("target_only", "all") else f"{t['x']} others"
            xs[(panel, label)] = 0 if t["group"] == "target_only" else t["x"]
        groups[(panel, label, int(t.get("seed", 0)))].append(r)
    reference = 0.0 if kind == "cotrain_ratio" else "target_only"
    return groups, reference, xs


def _differences(trials: list[dict], ref: dict, metric: str) -> dict[str, float] | None:
    """episode -> mean over `trials` of (trial - ref) on that episode, over the episodes every one of
    them and the reference have; None when a result lacks per-episode values."""
    r_map = _episode_map(ref, metric)
    maps = [_episode_map(t, metric) for t in trials]
    if r_map is None or any(m is None for m in maps):
        return None
    common = set(r_map).intersection(*maps)
    return {e: float(np.mean([m[e] - r_map[e] for m in maps])) for e in sorted(common)}


def _row(panel_keys: dict, label, seed, metric: str, reference, d: dict[str, float], n_trials: int, x) -> dict:
    v = list(d.values())
    m, h, n = mean_ci95(v)
    if n == 1:
        h = float("nan")  # one episode: no interval (mean_ci95's 0.0 would read as certainty)
    return {**panel_keys, "row": label, "x": x, "seed": seed, "metric": metric, "reference": reference,
            "mean": m, "ci95": h, "n_episodes": n, "n_lower": int(sum(x_ < 0 for x_ in v)), "n_trials": n_trials,
            "significant": "yes" if n > 1 and math.isfinite(h) and abs(m) > h else "no"}


def paired_rows(results: list[dict], kind: str, metric: str) -> list[dict]:
    """One row per (panel, label != reference, seed) and, with two or more seeds, one pooled over them
    (seed 'all'); [] when no result of the kind has per-episode values. Rows whose trials lack them are
    left out (a sweep partly backfilled shows what it can)."""
    groups, reference, xs = _groups(results, kind)
    keys = ("task",) if kind == "cotrain_ratio" else ("task", "target")
    by_panel_label: dict[tuple, dict[int, dict[str, float]]] = defaultdict(dict)
    trials_of: dict[tuple, int] = defaultdict(int)
    for (panel, label, seed), trials in groups.items():
        if label == reference:
            continue
        refs = groups.get((panel, reference, seed))
        if not refs:
            continue
        d = _differences(trials, refs[0], metric)
        if d is None:
            continue
        by_panel_label[(panel, label)][seed] = d
        trials_of[(panel, label, seed)] = len(trials)
    rows = []
    for (panel, label), per_seed in sorted(by_panel_label.items(), key=lambda kv: (kv[0][0], xs[kv[0]], str(kv[0][1]))):
        pk = dict(zip(keys, panel))
        for seed in sorted(per_seed):
            rows.append(_row(pk, label, seed, metric, reference, per_seed[seed], trials_of[(panel, label, seed)],
                             xs[(panel, label)]))
        if len(per_seed) > 1:
            common = set.intersection(*(set(d) for d in per_seed.values()))
            pooled = {e: float(np.mean([d[e] for d in per_seed.values()])) for e in sorted(common)}
            rows.append(_row(pk, label, POOLED, metric, reference, pooled,
                             sum(trials_of[(panel, label, s)] for s in per_seed), xs[(panel, label)]))
    return rows


def unit_scale(metric: str) -> tuple[float, str]:
    """(factor, unit) of a metric's chart: set distances in mm, squared errors in m^2."""
    if "chamfer" in metric or "emd" in metric:
        return 1e3, "mm"
    return 1.0, "m^2"


def _shown(rows: list[dict]) -> list[dict]:
    """The rows a chart plots: pooled where a label has several seeds, else its one seed."""
    pooled = {(r.get("target"), r["row"]) for r in rows if r["seed"] == POOLED}
    return [r for r in rows if r["seed"] == POOLED or (r.get("target"), r["row"]) not in pooled]


def chart_series(rows: list[dict]) -> dict:
    """What one panel of plot_paired draws, in the chart's unit: {"labels", "means", "errs" (0 where there
    is no interval), "seed_means" (each seed's mean beside a pooled point, else []), "unit"}."""
    shown = _shown(rows)
    k, unit = unit_scale(rows[0]["metric"])
    seed_means = [[k * s["mean"] for s in rows if s["row"] == r["row"] and s["seed"] != POOLED]
                  if r["seed"] == POOLED else [] for r in shown]
    return {"labels": [r["row"] for r in shown], "means": np.array([k * r["mean"] for r in shown]),
            "errs": np.array([k * r["ci95"] if math.isfinite(r["ci95"]) else 0.0 for r in shown]),
            "seed_means": seed_means, "unit": unit}


def plot_paired(rows: list[dict], out_dir: str | Path, stem: str, suffix: str = "") -> list[Path]:
    """Per task a chart `<stem>_paired_<task><suffix>.png`: each row's mean difference from the reference
    with its 95% interval over episodes, the zero line (= the reference), each seed's mean as a dot where
    the point is pooled over seeds; one panel per target for scaling. A row far off the others (Fig. 4's
    run-away sim-only model) is clipped at the edge with its value printed, as in the tables' charts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crosshand.learn.sweep.aggregate import outlier_top

    paths = []
    for task in sorted({r["task"] for r in rows}):
        trs = [r for r in rows if r["task"] == task]
        panels = sorted({r.get("target") for r in trs}, key=str)
        fig, axes = plt.subplots(1, len(panels), figsize=(max(3.2, 1.0 + 0.7 * len({r["row"] for r in trs}))
                                                           * (1 if len(panels) == 1 else 0.9) * len(panels), 3.2),
                                 squeeze=False)
        for ax, target in zip(axes[0], panels):
            rs = [r for r in trs if r.get("target") == target]
            ch = chart_series(rs)
            labels, means, errs, unit = ch["labels"], ch["means"], ch["errs"], ch["unit"]
            pos = list(range(len(labels)))
            ax.axhline(0.0, color="k", lw=1)
            ax.errorbar(pos, means, yerr=errs, fmt="o", capsize=4, color="C0", label="mean, 95% interval over episodes")
            labelled = False
            for p, dots in zip(pos, ch["seed_means"]):
                if dots:
                    ax.plot([p + 0.15] * len(dots), dots, ".", color="gray", label=None if labelled else "each seed's mean")
                    labelled = True
            top = outlier_top(list(np.abs(means) + errs))
            if top is not None:
                ax.set_ylim(-top, top)
                for p, m in zip(pos, means):
                    if abs(m) > top:
                        ax.annotate(f"{m:+.3g} (clipped)", (p, math.copysign(top, m)), ha="center",
                                    va="top" if m > 0 else "bottom", fontsize=7)
            ax.set_xticks(pos, [("sim only" if lb == "sim_only" else (f"{lb:g}" if isinstance(lb, float) else str(lb)))
                                for lb in labels], fontsize=8)
            ref = rs[0]["reference"]
            ref_name = "ratio 0 (measured only)" if ref == 0.0 else "target only"
            ax.set_ylabel(f"{rs[0]['metric']} - {ref_name} ({unit})", fontsize=8)
            ax.set_title(target if target is not None else f"paired differences: {task}", fontsize=9)
            ax.grid(alpha=0.3, axis="y")
        axes[0][0].legend(fontsize=7)
        if len(panels) > 1:
            fig.suptitle(f"paired differences from target only: {task}", fontsize=10)
        fig.tight_layout()
        p = Path(out_dir) / f"{stem}_paired_{task}{suffix}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def paired_markdown(results: list[dict], kind: str, metrics: list[str]) -> str:
    """One markdown table of the paired rows with a column per metric: 'mean ± ci95 (lower/n)' in the
    chart's unit, '*' where the interval excludes zero; '' when no result has per-episode values."""
    def key(r: dict) -> tuple:  # a row's identity across metrics: co-training rows of two tasks share the rest
        return r["task"], r.get("target"), r["row"], r["seed"]

    rows_of = {m: paired_rows(results, kind, m) for m in metrics}
    first = rows_of[metrics[0]] if metrics else []
    if not first:
        return ""
    per = {m: {key(r): r for r in rows} for m, rows in rows_of.items()}
    keys = ("task", "row", "seed") if kind == "cotrain_ratio" else ("task", "target", "row", "seed")
    head = [f"{m} - ref ({unit_scale(m)[1]})" for m in metrics]
    lines = ["| " + " | ".join(keys + ("trials", "episodes")) + " | " + " | ".join(head) + " |",
             "|" + "---|" * (len(keys) + 2 + len(metrics))]
    for row in first:
        cells = [("sim only" if row[k] == "sim_only" else f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]))
                 for k in keys] + [str(row["n_trials"]), str(row["n_episodes"])]
        for m in metrics:
            r = per[m].get(key(row))
            if r is None:
                cells.append("")
                continue
            k, _ = unit_scale(m)
            h = f" ± {k * r['ci95']:.3g}" if math.isfinite(r["ci95"]) else ""
            cells.append(f"{k * r['mean']:+.3g}{h} ({r['n_lower']}/{r['n_episodes']})" + (" *" if r["significant"] == "yes" else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
