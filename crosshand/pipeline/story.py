"""What a finished demo folder must show for its story to be told, checked from the files alone.

The steps can all finish and the page still say nothing: a figure missing, a render not written,
a verdict left out of the page. `story_gaps` lists what is missing, one plain line each; the runner
logs them after the last step and the end-to-end test asserts there are none (and that breaking a
finished folder makes some appear). It checks presence and finiteness, never which way a result
went: a demo whose co-training loses still tells its story.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

REPORT_MIN_BYTES = 10_000   # the diagnosis report with its figures inlined; an empty page is ~2 kB


def _record(out: Path, key: str) -> dict[str, Any] | None:
    p = out / key / "step.json"
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _numbers(v: Any) -> list[float]:
    """Every number in a figure value (nested dicts/lists, numbers inside strings)."""
    if isinstance(v, bool):
        return []
    if isinstance(v, (int, float)):
        return [float(v)]
    if isinstance(v, dict):
        return [x for item in v.values() for x in _numbers(item)]
    if isinstance(v, list):
        return [x for item in v for x in _numbers(item)]
    if isinstance(v, str):
        return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", v)]
    return []


def _figure(rec: dict[str, Any], *words: str) -> tuple[str, Any] | None:
    """The first figure whose name contains every word."""
    for k, v in rec.get("figures", {}).items():
        if all(w in k for w in words):
            return k, v
    return None


def _finite_figure(gaps: list[str], rec: dict[str, Any], what: str, *words: str) -> None:
    hit = _figure(rec, *words)
    if hit is None:
        gaps.append(f"{rec['key']}: no figure for {what}")
    elif not _numbers(hit[1]) or not all(math.isfinite(x) for x in _numbers(hit[1])):
        gaps.append(f"{rec['key']}: the figure for {what} ({hit[0]!r}) has no finite number: {hit[1]!r}")


def story_gaps(out: Path | str) -> list[str]:
    """One line per piece of the story a finished demo folder lacks ([] when all is there)."""
    out = Path(out)
    gaps: list[str] = []
    recs = {k: _record(out, k) for k in ("1_data", "2_train", "3_plan", "4_diagnose")}
    for k, rec in recs.items():
        if rec is None:
            gaps.append(f"{k}: no step record (the step did not finish)")
    index = out / "index.html"
    page = index.read_text(encoding="utf-8") if index.is_file() else ""
    if not page:
        gaps.append("index.html is missing")
    data, trained, planned, diag = (recs[k] for k in ("1_data", "2_train", "3_plan", "4_diagnose"))
    if data:
        _finite_figure(gaps, data, "the measured signal / noise (SNR)", "measured", "observation noise")
    if trained:
        _finite_figure(gaps, trained, "the co-trained model's held-out measured Chamfer", "co-trained", "held-out measured")
        _finite_figure(gaps, trained, "the measured-only model's held-out measured Chamfer", "measured (human) only",
                       "held-out measured")
        paired = _figure(trained, "paired difference")
        if paired is None or not str(paired[1]).startswith("co-trained minus measured-only"):
            gaps.append(f"2_train: no paired co-trained minus measured-only difference ({paired and paired[1]!r})")
    if planned:
        for which in ("cotrain", "human_only"):
            render = planned.get("outputs", {}).get(f"{which} final render")
            if not render or not (out / render).is_file():
                gaps.append(f"3_plan: no final render of the {which} run")
        _finite_figure(gaps, planned, "the co-trained plan's Chamfer start -> end", "co-trained", "start -> end")
        _finite_figure(gaps, planned, "the target's own scale", "target's own scale")
    if diag:
        answer = diag.get("figures", {}).get("answer")
        if not answer:
            gaps.append("4_diagnose: no answer (which effect is missing)")
        _finite_figure(gaps, diag, "the error before and after the effect is added", "RMS error")
        if "scored against the sealed labels" not in diag.get("figures", {}):
            gaps.append("4_diagnose: the answer is not scored against the sealed labels")
        report = out / diag.get("outputs", {}).get("report.html", "4_diagnose/report.html")
        if not report.is_file() or report.stat().st_size < REPORT_MIN_BYTES:
            gaps.append(f"4_diagnose: the report is missing or nearly empty ({report.name})")
    if page:
        import html as _html

        for rec in (r for r in recs.values() if r):
            verdict = rec.get("figures", {}).get("verdict")
            if verdict is not None and _html.escape(str(verdict)) not in page:
                gaps.append(f"{rec['key']}: its verdict is not on the index page")
            for label, rel in rec.get("outputs", {}).items():
                if f"href='{_html.escape(rel)}'" not in page:
                    gaps.append(f"{rec['key']}: its output {label} ({rel}) is not linked from the index")
        for href in re.findall(r"href='([^']+)'", page):
            if not (out / _html.unescape(href)).exists():
                gaps.append(f"index.html links {href}, which does not exist")
    return gaps
