"""eval.md: per group, the model against the baselines on every metric, losing cells marked."""
from __future__ import annotations

import math

from crosshand.learn.evaluate.baselines import PREDICTORS

LOSS_MARK = "✗"
UNITS = "MSE in m², Chamfer and EMD in m; ± is the 95% CI over episodes."


def _cell(s: dict, marked: bool) -> str:
    if not s["applicable"]:
        return "n/a"
    if s["n"] == 0:
        text = "non-finite"
    else:
        text = f"{s['mean']:.3e} ± {s['ci95']:.1e}" if math.isfinite(s["mean"]) else f"{s['mean']}"
    if s["nonfinite"]:
        text += f" (NaN/inf in {s['nonfinite']}/{s['applicable']})"
    return text + (f" {LOSS_MARK}" if marked else "")


def verdict_line(v: dict) -> str:
    if v["ok"]:
        return "model beats every baseline on every metric"
    parts = []
    if v["nonfinite"]:
        parts.append("FAIL: non-finite errors in " + ", ".join(f"{m} ({n} episodes)" for m, n in v["nonfinite"].items()))
    if v["loses_to"]:
        parts.append("LOSES on " + ", ".join(f"{m} (to {', '.join(b)})" for m, b in v["loses_to"].items()))
    return "; ".join(parts)


def group_table(summary: dict, metrics: list[str], v: dict) -> list[str]:
    lines = ["| predictor | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
    for p in PREDICTORS:
        marks = {m: p == "model" and (m in v["loses_to"] or m in v["nonfinite"]) for m in metrics}
        name = p + (f" {LOSS_MARK}" if p == "model" and not v["ok"] else "")
        lines.append(f"| {name} | " + " | ".join(_cell(summary[p][m], marks[m]) for m in metrics) + " |")
    return lines


def format_markdown(result: dict, title: str = "Evaluation") -> str:
    metrics = result["metrics"]
    counts = result.get("episodes_per_group", {})
    names = list(result["groups"]) + ["all"]
    lines = [f"# {title}", "",
             f"Rollouts of {', '.join(map(str, result['horizons']))} steps from the first frame, the contact onset and "
             f"the middle of each episode (averaged); one-step errors over every window. Baselines: nothing moves, "
             f"constant velocity, the object follows the hand in contact "
             f"(contact distance {result['contact_distance'] * 1000:g} mm), the object is pushed out of the hand "
             f"(rigid objects: the part of the hand's step into a shell of that thickness around the object's hull; "
             f"n/a for deformable ones). {UNITS}", "",
             f"Rows marked {LOSS_MARK}: the model loses to a baseline (or diverges) on the marked metrics.", "",
             "| group | episodes | verdict |", "|---|---|---|"]
    for g in names:
        n = counts.get(g, sum(counts.values()))
        lines.append(f"| {g} | {n} | {verdict_line(result['verdict'][g])} |")
    for g in names:
        s = result["groups"][g] if g != "all" else result["all"]
        lines += ["", f"## {g}", ""] + group_table(s, metrics, result["verdict"][g])
    return "\n".join(lines) + "\n"
