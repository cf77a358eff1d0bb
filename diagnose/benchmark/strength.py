"""How strong a hidden effect is: the strength that moves particles by `level` x the sensor noise,
kept where the diagnosis can bracket it.

A hidden value the fit cannot bracket makes a dataset unanswerable by construction: until session
11 the calibration gave a level it could not reach the candidate's bound (damping 200 /s, floor
friction 1.2, gravity g = 0.6 x 9.81, floor adhesion 5 kPa at every level), the fit then sat at
that bound with the loss still falling ("past bound"), the identifiability gate failed, and the
dataset was scored as if the diagnosis had missed a 10x effect. So a hidden strength lies
strictly inside the candidate's fit range: at most (1 - HIDDEN_MARGIN) of the way from its off
value to the bound, and not on the plateau of an effect that saturates (at most the strength
where the displacement first reaches KNEE_SHARE of the largest it reaches in that range: past it
the data hardly change with the strength, and no fit brackets it from above). A level asked
beyond that is capped there, and the level the capped strength reaches is recorded (in the
dataset's sealed label and its score row): the benchmark then counts the dataset at the level it
has, not the one asked.

The bounds were not widened (session 11: each one is the end of the physically sensible range,
or the response is flat beyond it): damping 200 /s halves the velocity in 3.5 ms, seven
substeps, a dough that stops within a frame; gravity's +-40% is already far beyond any
accelerometer-levelled rig (the bound's own comment); floor friction and adhesion saturate (a
dough that sticks, a bond that no action of the benchmark pulls off).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.diagnose import library as lib

HIDDEN_MARGIN = 0.1   # share of the off-to-bound span a hidden value keeps from the bound, so that a
                      # fit's interval of +-2 s.e. has room inside the range (stats.at_bound: a fit
                      # whose interval reaches the bound is at it)
KNEE_SHARE = 0.9      # a capped strength: where the displacement first reaches this share of the most
                      # the effect reaches inside its admissible range
LOWEST_SHARE = 1e-9   # the calibration grid extends down to this share of the span at most
LEVELS = (1.0, 3.0, 10.0)


@dataclass
class Strength:
    value: float          # the strength (the candidate's first parameter; an out-of-library effect's parameter)
    reached: float        # the level it reaches on the calibration's reference worlds [x sensor noise]
    capped: str | None    # why it is below the level asked (None: it is not)

    def to_json(self) -> dict[str, Any]:
        return {"value": self.value, "reached": self.reached, "capped": self.capped}


def level_bin(reached: float, levels: Sequence[float] = LEVELS) -> float:
    """The benchmark level a dataset counts at: the nearest of `levels` to the level its strength
    reached, in log (a 10x asked and 4x reached is a 3x dataset)."""
    return float(min(levels, key=lambda lv: abs(np.log(max(reached, 1e-12) / lv))))


def admissible_span(cand: lib.Candidate, margin: float = HIDDEN_MARGIN) -> tuple[float, float]:
    """(sign, span): the direction from the candidate's off value (of its first parameter) to its
    farther bound, and the largest distance a hidden value may lie from off that way."""
    return max(admissible_sides(cand, margin), key=lambda x: x[1])


def admissible_sides(cand: lib.Candidate, margin: float = HIDDEN_MARGIN, ratio: float = 2.0
                     ) -> list[tuple[float, float]]:
    """The (sign, span) of each side of off a hidden value may take: the farther bound's side, and
    the other too where its span is within `ratio` of it (calibrate then takes the side where the
    effect moves particles farther: gravity g at +-40% moved them 0.69x the noise at 1.32 g and
    more than 1x at 0.62 g)."""
    p0, off = cand.params[0], float(cand.off[0])
    up, down = (1.0 - margin) * (p0.hi - off), (1.0 - margin) * (off - p0.lo)
    sides = sorted([(1.0, up), (-1.0, down)], key=lambda x: -x[1])
    return [x for x in sides if x[1] > 0 and x[1] * ratio >= sides[0][1]]


def check_inside(cand: lib.Candidate, theta: Sequence[float], margin: float = HIDDEN_MARGIN) -> None:
    """Refuse a hidden value the diagnosis could not bracket: any parameter within `margin` of its
    span (off to bound, on that side) from a bound, or beyond it."""
    theta = np.asarray(theta, float)
    for p, off, t in zip(cand.params, np.asarray(cand.off, float), theta):
        lo = p.lo + margin * (off - p.lo)
        hi = p.hi - margin * (p.hi - off)
        if not lo - 1e-12 * abs(lo) <= t <= hi + 1e-12 * abs(hi):
            raise ConfigError(f"hidden {cand.name}: {p.name} = {t:.6g} lies outside [{lo:.6g}, {hi:.6g}], its fit "
                              f"range [{p.lo:g}, {p.hi:g}] less a {margin:.0%} margin: the diagnosis could not "
                              f"bracket it (a strength clipped to the bound?)")


def invert(grid: np.ndarray, d: np.ndarray, levels: Sequence[float], sigma: float,
           knee_share: float = KNEE_SHARE) -> dict[float, Strength | None]:
    """Per level, the strength (a magnitude from off, on `grid`'s scale) whose displacement is
    level x sigma, from displacements `d` at the ascending strengths `grid` (log-log interpolation
    of the running maximum: the inversion needs a monotone curve). A level above what the grid
    reaches is capped at the knee (the first strength at knee_share of the largest displacement)
    and reached says what it reaches; a level below the grid's first displacement is None (extend
    the grid down)."""
    grid, d = np.asarray(grid, float), np.asarray(d, float)
    if len(grid) < 2 or np.any(np.diff(grid) <= 0):
        raise ValueError("calibration grid must hold two or more ascending strengths")
    dm = np.maximum.accumulate(np.maximum(d, 1e-12))
    knee_d = knee_share * dm[-1]
    out: dict[float, Strength | None] = {}
    for level in levels:
        target = level * sigma
        if target < dm[0]:
            out[level] = None
        elif target < knee_d:
            s = float(np.exp(np.interp(np.log(target), np.log(dm), np.log(grid))))
            out[level] = Strength(s, float(level), None)
        else:
            s = float(np.exp(np.interp(np.log(knee_d), np.log(dm), np.log(grid))))
            why = ("saturates" if s < 0.5 * grid[-1] else "range")
            out[level] = Strength(s, float(knee_d / sigma), why)
    return out


def calibrate(model, name: str, worlds: list[dict], frame_dt: float, sigma: float, levels: Sequence[float],
              base: dict[str, Any], n_grid: int = 10, margin: float = HIDDEN_MARGIN) -> dict[float, Strength]:
    """Strength per level (the candidate's first parameter, or an out-of-library effect's), moving
    particles by level x sigma on `worlds`, inside the admissible range (module docstring).

    One batched run over a geometric grid between 1e-3 of the admissible span and all of it;
    where a level lies below the grid's first displacement, the grid extends down a factor 1e3 at
    a time (one more batched run each; an effect whose natural scale is far below its range, such
    as rate-dependent yield: 50 Pa s, 1e-3 of its span, moved particles by more than 3x the noise)."""
    from crosshand.diagnose.benchmark import generate as G
    from crosshand.diagnose.benchmark.hidden_effects import OUT_OF_LIBRARY

    if name in G.RIG_EFFECTS:
        # they move every measured point by their magnitude (a cloud offset |d|, a depth bias |b|
        # along the rays): no simulation needed
        cand = {c.name: c for c in lib.library(model)}[name]
        _, span = admissible_span(cand, margin)
        return {lv: (Strength(float(lv * sigma), float(lv), None) if lv * sigma <= span else
                     Strength(float(span), float(span / sigma), "range")) for lv in levels}
    extra = None
    if name in OUT_OF_LIBRARY:
        key, pname, lo, hi = OUT_OF_LIBRARY[name]
        extra = {name: G._outside_effect(key)}
        sign, off, span, lowest = 1.0, 0.0, float(hi), float(lo) / float(hi)

        def sets_of(g, sign):
            return [dict(base, **{pname: 0.0})] + [dict(base, **{pname: float(s)}) for s in g]
    else:
        cand = {c.name: c for c in lib.library(model)}[name]
        off = float(cand.off[0])
        lowest = 1e-3

        def sets_of(g, sign):
            out = [dict(base, **cand.apply(cand.off.astype(float), {}))]
            for s in g:
                th = cand.off.astype(float).copy()
                th[0] = off + sign * s
                out.append(dict(base, **cand.apply(th, {})))
            return out

    def displacements(g: np.ndarray, sign: float) -> np.ndarray:
        if name == "time_offset":
            _, traj = G.simulate_worlds(model, worlds, frame_dt, [base])
            return np.array([G.displacement([G.shifted(x, sign * s, frame_dt) for x in traj[0]], traj[0]) for s in g])
        _, traj = G.simulate_worlds(model, worlds, frame_dt, sets_of(g, sign), extra)
        return np.array([G.displacement(traj[i + 1], traj[0]) for i in range(len(g))])

    sides = [(1.0, span)] if name in OUT_OF_LIBRARY else admissible_sides(cand, margin)
    tried = []
    for sg, sp in sides:
        g = np.geomspace(sp * lowest, sp, n_grid)
        dg = displacements(g, sg)
        tried.append((float(np.max(dg)), sg, sp, g, dg))
    _, sign, span, grid, d = max(tried, key=lambda x: x[0])   # the side where the effect moves particles farther
    got = invert(grid, d, levels, sigma)
    while any(v is None for v in got.values()) and grid[0] > span * LOWEST_SHARE * 1.0001 and name not in OUT_OF_LIBRARY:
        low = np.geomspace(max(grid[0] * 1e-3, span * LOWEST_SHARE), grid[0], 5)[:-1]
        grid, d = np.concatenate([low, grid]), np.concatenate([displacements(low, sign), d])
        got = invert(grid, d, levels, sigma)
    out = {}
    for lv, st in got.items():
        if st is None:   # below what even the lowest strength moves: the lowest, reaching more than asked
            st = Strength(float(grid[0]), float(np.maximum(d[0], 1e-12) / sigma), "floor of the grid")
        out[lv] = Strength(float(st.value if name in OUT_OF_LIBRARY else off + sign * st.value), st.reached, st.capped)
    return out
