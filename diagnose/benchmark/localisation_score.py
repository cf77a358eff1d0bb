"""Localisation figures that a constant answer cannot pass (session 15).

The benchmark's localisation figure (run.localised: the top flagged region is one of the regions
where the hidden effect acts, run.acting_regions) was passed 7/7 on size small's first rows by the
constant answer "near floor": most effects move the whole dough (they act in every region), and
there any answer is right. Two figures beside it, computed from what every row stores (its
`effect_regions`: the RMS displacement per surface region of the effect, simulated with and
without it; its `acting_regions`; its `flagged` region), each printed with what the best constant
answer and a random region score on the same rows:

* where the effect does not act everywhere: the old figure on the rows whose acting regions are
  one or two of the three (only there can an answer be wrong); chance is the mean share of acting
  regions, the best constant answer the region (chosen with hindsight) right on most of the rows.
* the rank score: on every row where the effect moved particles, the share of the other regions
  whose RMS displacement the flagged region's exceeds (ties count half): 1 when the flagged region
  is where the effect moved the surface most, 0 when it moved it least. A region drawn at random
  scores 0.5 on average, exactly; the best constant answer is the region with the highest mean.

A localisation that does not beat the best constant answer says nothing about where the effect
acts, whatever its own score.
"""
from __future__ import annotations

from typing import Any

import numpy as np

REGIONS = ("near hand", "near floor", "free surface")   # the surface regions of run.region_displacements
TIE_RTOL = 1e-9   # RMS displacements this close (relative) are a tie (rank_score)


def rank_score(region: str | None, stats: dict[str, dict[str, float]] | None) -> float | None:
    """The flagged region's rank score among the regions holding surface particles (module doc);
    None where there is nothing to rank (no flagged region, no stats, nothing moved, fewer than two
    regions with particles). A flagged region without surface particles scores 0."""
    if region is None or not stats or sum(v["moved"] for v in stats.values()) == 0:
        return None
    present = {r: v["rms_displacement"] for r, v in stats.items() if v["n"]}
    if len(present) < 2:
        return None
    if region not in present:
        return 0.0
    mine = present[region]
    others = [d for r, d in present.items() if r != region]
    # an effect that moves every region alike gives RMS values equal up to the rounding of their sums
    # of squares (~1e4 terms: relative ~1e-12): those are ties, not a rank
    tie = [bool(np.isclose(d, mine, rtol=TIE_RTOL, atol=0.0)) for d in others]
    below = [d < mine and not t for d, t in zip(others, tie)]
    return float((sum(below) + 0.5 * sum(tie)) / len(others))


def _flagged(r: dict[str, Any]) -> str | None:
    return (r.get("flagged") or {}).get("region")


def _best_constant(rows: list[dict[str, Any]], score) -> tuple[str, float]:
    """The region that, answered on every row, scores highest on average (the first such region in
    REGIONS order on a tie), and its mean score."""
    means = {reg: float(np.mean([score(reg, r) for r in rows])) for reg in REGIONS}
    best = max(REGIONS, key=lambda reg: means[reg])
    return best, means[best]


def where_not_everywhere(rows: list[dict[str, Any]]) -> str:
    """The overlap figure on the rows whose effect acts in one or two regions, with the best
    constant answer's and chance's scores on them (module doc). rows: finished single-effect rows."""
    rows = [r for r in rows if r.get("acting_regions") and len(r["acting_regions"]) < len(REGIONS) and _flagged(r)]
    if not rows:
        return "n/a (no dataset whose effect acts in only some regions)"
    hits = [_flagged(r) in r["acting_regions"] for r in rows]
    best, frac = _best_constant(rows, lambda reg, r: float(reg in r["acting_regions"]))
    chance = float(np.mean([len(r["acting_regions"]) / len(REGIONS) for r in rows]))
    return (f"{np.mean(hits):.2f} ({sum(hits)}/{len(hits)}); best constant answer {frac:.2f} (always \"{best}\"); "
            f"chance {chance:.2f}")


def rank_figure(rows: list[dict[str, Any]]) -> str:
    """The mean rank score over the rows that have one, with the best constant answer's and a random
    region's (0.50) on the same rows (module doc). rows: finished single-effect rows."""
    rows = [r for r in rows if rank_score(_flagged(r), r.get("effect_regions")) is not None]
    if not rows:
        return "n/a (no dataset whose effect moved particles)"
    mean = float(np.mean([rank_score(_flagged(r), r["effect_regions"]) for r in rows]))
    best, cmean = _best_constant(rows, lambda reg, r: rank_score(reg, r["effect_regions"]))
    return (f"{mean:.2f} (n={len(rows)}); best constant answer {cmean:.2f} (always \"{best}\"); "
            f"chance 0.50")
