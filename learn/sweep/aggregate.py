"""Aggregate sweep results into tables (CSV, markdown) and the paper's figures.

Embodiment scaling (Fig. 2): per task and target hand, for each x (number of other hands) the mean
over all C(N-1, x) subsets of the target's held-out error, with a 95% CI over subsets; the
target-only model as a dashed line and the all-hands model at x = N (marked N*).
Co-training (Fig. 4): per task, the held-out real error per ratio; the CI over episodes of the
trial's evaluation (over seeds when there are several).

Where the results carry per-episode values, each also gets a table and chart of paired differences from
its reference row (ratio 0, target only; learn/sweep/paired.py), which resolve what the bars hide.

Both tables end with the baselines of the evaluation (nothing moves, constant velocity, follows the
hand, and for rigid objects pushed out of the hand) on the same held-out episodes, and mark each model
row that is below all of them (`beats_baselines`): a scaling curve above constant velocity says nothing about embodiments.
Every trial of a target (of a co-training task) is scored on the same episodes from the same
frame, so the baselines are one value per target; they are taken from its first result.
"""
from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from crosshand.learn.evaluate import mean_ci95


def load_results(out_dir: str | Path) -> list[dict]:
    rows = []
    for f in sorted((Path(out_dir) / "results").glob("*.json")):
        rows.append(json.loads(f.read_text()))
    return rows


def _metric(r: dict, metric: str) -> tuple[float, float, int]:
    m = r["metrics"].get(metric, {})
    return m.get("mean", float("nan")), m.get("ci95", float("nan")), m.get("n", 0)


# every baseline of the evaluation (learn/evaluate/baselines.py); one that does not apply to a task
# (pushed out of the hand, on dough) has no value in its results and so no row and no vote
BASELINE_NAMES = {"nothing_moves": "nothing moves", "constant_velocity": "constant velocity",
                  "follows_hand": "follows the hand", "pushed_out": "pushed out of the hand"}
BASELINE_PREFIX = "baseline: "


def _baselines(first: dict, metric: str) -> dict[str, tuple[float, float, int]]:
    """name -> (mean, ci95, n) of each baseline in one result (empty for results without them)."""
    out = {}
    for key, name in BASELINE_NAMES.items():
        m = first.get("baselines", {}).get(key, {}).get(metric)
        if m is not None and m.get("applicable", 1) and m.get("n", 1):   # n/a (dough): no row, no vote
            out[name] = (m.get("mean", float("nan")), m.get("ci95", float("nan")), m.get("n", 0))
    return out


def _beats(mean: float, base: dict[str, tuple[float, float, int]]) -> str:
    """'yes' when the mean is below every baseline's mean, 'no' when not, '' without baselines."""
    if not base:
        return ""
    return "yes" if all(mean < b[0] for b in base.values()) else "no"


def is_baseline(row: dict) -> bool:
    return str(row.get("train", row.get("ratio", ""))).startswith(BASELINE_PREFIX)


def scaling_table(results: list[dict], metric: str) -> list[dict]:
    groups = defaultdict(list)
    for r in results:
        t = r["trial"]
        if t["kind"] != "embodiment_scaling":
            continue
        label = t["group"] if t["group"] != "others" else str(t["x"])
        groups[(t["task"], t["target"], label, t["x"] if t["group"] == "others" else (0 if t["group"] == "target_only" else t["x"]))].append(_metric(r, metric)[0])
    first: dict = {}
    for r in results:
        if r["trial"]["kind"] == "embodiment_scaling":
            first.setdefault((r["trial"]["task"], r["trial"]["target"]), r)
    base = {k: _baselines(r, metric) for k, r in first.items()}
    rows = []
    for (task, target, label, x), vals in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][3], kv[0][2])):
        m, h, n = mean_ci95(vals)
        rows.append({"task": task, "target": target, "train": label if label in ("target_only", "all") else f"{label} others",
                     "x": x, "metric": metric, "mean": m, "ci95": h, "n_trials": n,
                     "beats_baselines": _beats(m, base[(task, target)])})
    out = []
    for i, r in enumerate(rows):  # each target's baselines after its last model row
        out.append(r)
        nxt = rows[i + 1] if i + 1 < len(rows) else None
        if nxt is None or (nxt["task"], nxt["target"]) != (r["task"], r["target"]):
            for name, (m, h, n) in base[(r["task"], r["target"])].items():
                out.append({"task": r["task"], "target": r["target"], "train": BASELINE_PREFIX + name, "x": "",
                            "metric": metric, "mean": m, "ci95": h, "n_trials": "", "beats_baselines": ""})
    return out


def cotrain_table(results: list[dict], metric: str) -> list[dict]:
    groups = defaultdict(list)
    for r in results:
        t = r["trial"]
        if t["kind"] != "cotrain_ratio":
            continue
        groups[(t["task"], "sim_only" if t["ratio"] is None else t["ratio"])].append(r)
    rows = []
    for (task, ratio), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], np.inf if kv[0][1] == "sim_only" else kv[0][1])):
        if len(rs) == 1:
            m, h, n = _metric(rs[0], metric)
        else:
            m, h, n = mean_ci95([_metric(r, metric)[0] for r in rs])
        rows.append({"task": task, "ratio": ratio, "metric": metric, "mean": m, "ci95": h, "n": n, "trials": len(rs),
                     "beats_baselines": _beats(m, _baselines(rs[0], metric))})
    out = []
    for i, r in enumerate(rows):  # each task's baselines (the held-out real episodes) after its last ratio
        out.append(r)
        if i + 1 == len(rows) or rows[i + 1]["task"] != r["task"]:
            first = next(x for x in results if x["trial"]["kind"] == "cotrain_ratio" and x["trial"]["task"] == r["task"])
            for name, (m, h, n) in _baselines(first, metric).items():
                out.append({"task": r["task"], "ratio": BASELINE_PREFIX + name, "metric": metric, "mean": m, "ci95": h,
                            "n": n, "trials": "", "beats_baselines": ""})
    return out


def write_tables(rows: list[dict], out_dir: str | Path, stem: str) -> tuple[Path, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / f"{stem}.csv", out / f"{stem}.md"
    if not rows:
        csv_path.write_text("")
        md_path.write_text("(no finished trials)\n")
        return csv_path, md_path
    keys = list(rows[0])
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    md_path.write_text("\n".join(lines) + "\n")
    return csv_path, md_path


def plot_scaling(rows: list[dict], out_dir: str | Path, suffix: str = "") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for task in sorted({r["task"] for r in rows}):
        targets = sorted({r["target"] for r in rows if r["task"] == task})
        fig, axes = plt.subplots(1, len(targets), figsize=(3.2 * len(targets), 3.0), squeeze=False)
        for ax, target in zip(axes[0], targets):
            rs = [r for r in rows if r["task"] == task and r["target"] == target and not is_baseline(r)]
            for j, b in enumerate(r for r in rows if r["task"] == task and r["target"] == target and is_baseline(r)):
                ax.axhline(b["mean"], ls=":", lw=1, color=f"C{4 + j}", label=b["train"][len(BASELINE_PREFIX):])
            oth = sorted((r for r in rs if r["train"].endswith("others")), key=lambda r: r["x"])
            if oth:
                x = [r["x"] for r in oth]
                ax.errorbar(x, [r["mean"] for r in oth], yerr=[r["ci95"] for r in oth], marker="o", capsize=3, label="other hands")
            for r in rs:
                if r["train"] == "target_only":
                    ax.axhline(r["mean"], ls="--", color="gray", label="target only")
                if r["train"] == "all":
                    ax.plot([r["x"]], [r["mean"]], marker="*", ms=10, color="C3", ls="none", label=f"all ({r['x']}*)")
            ax.set_title(target)
            ax.set_xticks(sorted({r["x"] for r in rs if r["x"] > 0}))
            ax.set_xlabel("training embodiments x")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(rows[0]["metric"])
        axes[0][-1].legend(fontsize=7)
        fig.suptitle(f"embodiment scaling: {task}")
        fig.tight_layout()
        p = Path(out_dir) / f"scaling_{task}{suffix}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def outlier_top(values: list[float], factor: float = 3.0) -> float | None:
    """The y limit that keeps a chart readable when some bars are more than `factor` x the median
    of all values (a run-away row: Fig. 4's sim-only model at 83 mm beside the others' 6.4 mm
    flattened every other bar): 1.25 x the largest of the rest; None when nothing stands out."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if len(v) < 2:
        return None
    med = float(np.median(v))
    rest = v[v <= factor * med]
    if len(rest) == len(v) or not len(rest) or med <= 0:
        return None
    return 1.25 * float(rest.max())


def plot_cotrain(rows: list[dict], out_dir: str | Path, suffix: str = "") -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for task in sorted({r["task"] for r in rows}):
        rs = [r for r in rows if r["task"] == task and not is_baseline(r)]
        labels = [("sim only" if r["ratio"] == "sim_only" else ("real only" if r["ratio"] == 0 else f"{r['ratio']:g}")) for r in rs]
        fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(rs), 3.2))
        ax.bar(range(len(rs)), [r["mean"] for r in rs], yerr=[r["ci95"] for r in rs], capsize=3,
               color=["C1" if r["ratio"] == "sim_only" else "C0" for r in rs])
        for j, b in enumerate(r for r in rows if r["task"] == task and is_baseline(r)):
            ax.axhline(b["mean"], ls=":", lw=1, color=f"C{4 + j}", label=b["ratio"][len(BASELINE_PREFIX):])
        if any(is_baseline(r) for r in rows if r["task"] == task):
            ax.legend(fontsize=7)
        top = outlier_top([r["mean"] for r in rows if r["task"] == task])
        if top is not None:  # clip the run-away bars and print their value at the top edge
            ax.set_ylim(0, top)
            for j, r in enumerate(rs):
                if r["mean"] > top:
                    ax.annotate(f"{r['mean']:.3g} (clipped)", (j, top), ha="center", va="top", fontsize=7)
        ax.set_xticks(range(len(rs)), labels)
        ax.set_xlabel("simulated data relative to real")
        ax.set_ylabel(f"held-out real {rs[0]['metric']}")
        ax.set_title(f"co-training: {task}")
        ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        p = Path(out_dir) / f"cotrain_{task}{suffix}.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def aggregate(out_dir: str | Path, kind: str, metric: str, suffix: str = "") -> dict:
    """Tables <stem><suffix>.csv/.md and plots of one metric (the sweep's plotted metric: no suffix)."""
    from crosshand.learn.sweep.paired import paired_rows, plot_paired

    results = load_results(out_dir)
    if kind == "embodiment_scaling":
        stem = "scaling"
        rows = scaling_table(results, metric)
        tables = write_tables(rows, out_dir, stem + suffix)
        plots = plot_scaling(rows, out_dir, suffix) if rows else []
    else:
        stem = "cotrain"
        rows = cotrain_table(results, metric)
        tables = write_tables(rows, out_dir, stem + suffix)
        plots = plot_cotrain(rows, out_dir, suffix) if rows else []
    # differences from the reference row per episode (learn/sweep/paired.py), where results carry them
    paired = paired_rows(results, kind, metric)
    if paired:
        tables += write_tables(paired, out_dir, f"{stem}_paired{suffix}")
        plots += plot_paired(paired, out_dir, stem, suffix)
    return {"rows": rows, "paired": paired, "tables": [str(p) for p in tables], "plots": [str(p) for p in plots]}


def wide_markdown(out_dir: str | Path, kind: str, metrics: list[str]) -> str:
    """One markdown table with a column per metric ("mean ± ci95"), bold where the model row is below
    every baseline of that metric; the rows of aggregate's tables (baselines last per target)."""
    results = load_results(out_dir)
    table = scaling_table if kind == "embodiment_scaling" else cotrain_table
    keys = ("task", "target", "train", "x", "n_trials") if kind == "embodiment_scaling" else ("task", "ratio", "trials")
    per = [table(results, m) for m in metrics]
    if not per or not per[0]:
        return "(no finished trials)\n"
    lines = ["| " + " | ".join(keys + tuple(metrics)) + " |", "|" + "---|" * (len(keys) + len(metrics))]
    for i, row in enumerate(per[0]):
        cells = [str(row[k]) if not isinstance(row[k], float) else f"{row[k]:g}" for k in keys]
        for rows in per:
            r = rows[i]
            if [r.get(k) for k in keys] != [row.get(k) for k in keys]:
                raise ValueError(f"the tables of {metrics} do not line up at row {i} (a metric missing from "
                                 f"some results or baselines)")
            v = f"{r['mean']:.3g}" + (f" ± {r['ci95']:.1g}" if r["ci95"] == r["ci95"] and r["ci95"] > 0 else "")
            cells.append(f"**{v}**" if r["beats_baselines"] == "yes" else v)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
