"""Attribute: which missing effect explains the residual, decided with a penalty.

Rounds, greedy: (1) refit the current model (base material parameters and the effects accepted so
far) on the calibration episodes; (2) one batched solve gives the sensitivity of the residual to
every parameter of every candidate at its off value, and a bounded linear fit per candidate ranks
them (the cheap first pass); (3) the shortlist is fitted together with the base parameters
(Gauss-Newton or CMA-ES, all candidates side by side); (4) every fit is scored on the held-out
episodes and passes DIAGNOSE.md's gates or not (stats.decide); (5) the best passing candidate is
accepted and the next round starts from it. No candidate passes: stop, and if the residual is still
structured say where and when ("unexplained residual, near the floor, during load, measured
outside the prediction") instead of naming an effect.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from crosshand.core.errors import CrosshandError
from crosshand.diagnose import final_refit
from crosshand.diagnose import library as lib
from crosshand.diagnose import stats
from crosshand.diagnose.bootstrap import BootstrapConfig, bias_corrected_estimate
from crosshand.diagnose.compare import Comparison, from_distances
from crosshand.diagnose.evaluate import Evaluator
from crosshand.diagnose.fit import FitResult, Parts, cma_es, gauss_newton
from crosshand.diagnose.localise import localise
from crosshand.diagnose.noise_floor import NoiseFloor
from crosshand.diagnose.replay import Replay


SCREEN_SCALES = (1.0 / 16.0, 0.25, 1.0)   # probe sizes of the screen, as shares of each parameter's probe


@dataclass
class AttributeConfig:
    shortlist: int = 3              # candidates fully fitted per round (ranked by the linear pass)
    iterations: int = 2             # Gauss-Newton iterations per fit
    polish: int = 0                 # further iterations of the accepted fit alone (its parameters and
                                    # interval; the gates were passed at `iterations`). Off: measured
                                    # on floor friction it overfits the one push of the calibration split
    fitter: str = "gauss_newton"    # gauss_newton | cma
    cma_generations: int = 8
    max_rounds: int = 3
    kind_gate: bool = True          # gate "no action kind worse" (stats.kind_gains): a fit that trades one
                                    # kind of action for another is a compensating misfit
    defer_to_unidentifiable: bool = True  # accept nothing in a round whose largest held-out gain fails only
                                          # identifiability (a weaker candidate would be a wrong name)
    screen_scales: tuple[float, ...] = SCREEN_SCALES  # probe sizes of the sensitivity screen (shares of each probe)
    line_search: bool = True        # start each fit at the best point along the screen's step (effects
                                    # saturate: see line_search_starts); screen_rank "linear" only
    screen_rank: str = "realised"   # realised: rank every candidate by the calibration loss reached along
                                    # its screen step, the current parameters moving with it (one batched
                                    # solve; fits start at the line's best); linear: by the linearised
                                    # prediction, the line searched for the shortlist with the base held
    all_episodes: bool = True       # once decided, refit the accepted model on every episode and give
                                    # jackknife-over-episodes intervals (diagnose.estimate)
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)  # bias correction of that
                                    # all-episode estimate (diagnose.bootstrap; refits=0: off)
    numerical: bool = True          # test the numerical pseudo-effects (substeps, grid)
    numerical_grid: bool = False    # ... the grid one too (a second compiled engine, 16x a replay's work)
    candidates: list[str] | None = None  # restrict the library to these (None: every missing effect)
    unexplained_coherent: float = 0.25  # coherent part's mean square [floor^2] after the hand acts, over its value
                                        # at rest, above which a residual counts as structured (structured())
    unexplained_z: float = 4.0      # ... and its sign-flip z at least this (diagnose.structure)
    unexplained_contrast: float = 1.5  # flagged cells: this many times the median cell's excess
    gates: stats.GateConfig = field(default_factory=stats.GateConfig)


@dataclass
class Attribution:
    accepted: list[dict[str, Any]]
    split: dict[str, Any]               # calibration / held-out episodes and their action kinds
    ranking: list[dict[str, Any]]       # first round, best held-out gain first
    log: list[dict[str, Any]]           # every decision with its statistics
    answer: str
    base_fit: dict[str, Any]
    final_overrides: dict[str, Any]
    localisation_before: dict[str, Any]
    localisation_after: dict[str, Any]
    held_out_before: float
    held_out_after: float
    n_eff: dict[str, float]
    cost: dict[str, float]
    numerical: list[dict[str, Any]]
    all_episodes: dict[str, Any] | None = None   # the accepted model refitted on every episode
    dropped: list[dict[str, Any]] = field(default_factory=list)  # accepted on the calibration episodes,
                                                                 # not identifiable over all (final_refit)

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def split(kinds: Sequence[str]) -> tuple[list[int], list[int]]:
    """Calibration and held-out episodes, stratified by action kind: the first episode of every
    kind calibrates, the others are held out (a kind seen once: that episode does both)."""
    cal, held = [], []
    for k in dict.fromkeys(kinds):
        idx = [i for i, x in enumerate(kinds) if x == k]
        cal.append(idx[0])
        held += idx[1:]
    return sorted(cal), sorted(held) or sorted(cal)


def flagged_excess(loc: dict[str, Any], cells: list[str]) -> float | None:
    """Root sum of squared excess over the flagged cells (None if none)."""
    vals = [loc["table"][c]["excess"] for c in cells if loc["table"][c]["excess"] is not None]
    return float(np.sqrt(np.sum(np.square(vals)))) if vals else None


def flagged_cells(loc: dict[str, Any], contrast: float = 1.5, min_points: int = 30) -> list[str]:
    """Region x phase cells whose excess is `contrast` times the median cell's (the top one at least)."""
    cells = {k: v["excess"] for k, v in loc["table"].items()
             if v["excess"] is not None and v["n"] >= min_points and not k.endswith("approach")}
    if not cells:
        return []
    med = float(np.median(list(cells.values())))
    out = [k for k, v in cells.items() if v >= contrast * med]
    return out or [max(cells, key=cells.get)]


def _comparison(replay: Replay, episodes: list[int], dists: list, floor: NoiseFloor) -> Comparison:
    eps = [from_distances(replay.measurements[e], d, floor.sigma) for e, d in zip(episodes, dists)]
    return Comparison(eps, floor, 0)


def _cell(loc: dict[str, Any], top: dict[str, Any] | None) -> float | None:
    if top is None:
        return None
    v = loc["table"].get(f"{top['region']}|{top['phase']}")
    return None if v is None else v["excess"]


def screen_sets(cands: Sequence[lib.Candidate], base_over: dict[str, Any], scales: Sequence[float] = SCREEN_SCALES
                ) -> tuple[list[dict[str, Any]], dict[tuple[str, float], list[int]], np.ndarray]:
    """The screen's parameter sets: every parameter of every candidate at off + s x probe for each
    share s in `scales` (the others at off, the current model's values beneath). Returns the sets,
    the columns of each (candidate, share) and every column's step.

    Why several sizes: an effect's residual is far from linear in its strength (measured on the
    benchmark's reference worlds, the 90th-percentile displacement of floor friction: 2.7 mm at mu
    0.026, 6.3 at 0.12, 8.0 at 0.56; damping 2.5 mm at 4.3 /s, 6.0 at 20; hardening 3.4 mm at 500
    Pa, 8.3 at 5000). One secant sized for the 10x datasets (mu 0.3) describes a saturated, sticking
    dough, and a 3x friction (mu 0.023) only slows the slide: its residual lies along another
    direction, and the screen shortlisted other candidates on every 3x dataset."""
    sets, cols, steps = [], {}, []
    for c in cands:
        for s in scales:
            idx = []
            for j, p in enumerate(c.params):
                th = c.off.astype(float).copy()
                h = s * (p.probe or p.step)
                th[j] += h
                sets.append({**base_over, **c.apply(th, base_over)})
                idx.append(len(steps))
                steps.append(h)
            cols[(c.name, float(s))] = idx
    return sets, cols, np.array(steps)


def _linear_screen(fit0: FitResult, J_extra: np.ndarray, cols: dict[tuple[str, float], list[int]],
                   cands: dict[str, lib.Candidate], theta0: np.ndarray, parts0: Parts,
                   base_steps: dict[str, np.ndarray] | None = None
                   ) -> tuple[dict[str, float], dict[str, np.ndarray], dict[str, float]]:
    """Predicted calibration loss of each candidate from the linearised residual (bounded LS), the
    candidate's part of that step (natural units, from its off value) and the probe share it came
    from. Of a candidate's secants (one per probe size) the one that spans the step it predicts:
    the smallest |ln rho|, rho = |d / (s probe)| (the step in units of that secant's probes; a
    secant is exact at its own probe, and its linear prediction degrades away from it). Not the
    lowest predicted loss: a small secant's straight line extrapolated far past its probe
    promises more than the curved response gives (measured on the fast benchmark's tilt).

    `base_steps`, where given, receives per candidate the same step's part in the current model's
    parameters (the base and the effects accepted so far move with the candidate in the fit)."""
    from scipy.optimize import lsq_linear

    lo0, hi0 = parts0.bounds()
    h0 = parts0.steps()
    per: dict[str, list[tuple[float, float, np.ndarray, float]]] = {}
    for (name, s), idx in cols.items():
        c = cands[name]
        h = np.concatenate([h0, [p.step for p in c.params]])
        lo = np.concatenate([lo0 - theta0, [p.lo for p in c.params] - c.off])
        hi = np.concatenate([hi0 - theta0, [p.hi for p in c.params] - c.off])
        J = np.concatenate([fit0.J, J_extra[:, idx]], axis=1) * h
        res = lsq_linear(J, -fit0.r, bounds=(lo / h, hi / h), method="bvls")
        loss = float(np.mean((fit0.r + J @ res.x) ** 2))
        d = (res.x * h)[len(h0):]
        probes = s * np.array([p.probe or p.step for p in c.params])
        rho = float(np.linalg.norm(d / probes))
        per.setdefault(name, []).append((abs(np.log(rho)) if rho > 0 else np.inf, loss, d, s, (res.x * h)[:len(h0)]))
    out, steps, scale = {}, {}, {}
    for name, rows in per.items():
        _, loss, d, s, db = min(rows, key=lambda x: (x[0], x[1]))
        out[name], steps[name], scale[name] = loss, d, s
        if base_steps is not None:
            base_steps[name] = db
    return out, steps, scale


LINE_SEARCH = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)   # multiples of the screen's linearised step


def line_search_starts(ev: Evaluator, fit0: FitResult, parts0: Parts, cands: Sequence[lib.Candidate],
                       steps: dict[str, np.ndarray], episodes: Sequence[int],
                       multiples: Sequence[float] = LINE_SEARCH, flat: float = 0.02,
                       base_steps: dict[str, np.ndarray] | None = None
                       ) -> tuple[list[np.ndarray], list[dict[str, Any]]]:
    """Where each candidate's fit starts: the best calibration loss along its screen step
    (off + s d, s in `multiples`, clipped to the bounds; the base and accepted parameters held at
    the current fit), all candidates and multiples in one batched solve; off itself when nothing
    along the line beats the current fit. Of the points within `flat` x the line's best improvement
    of its best loss, the one nearest the off value.

    Effects saturate: floor friction stops mattering once the dough sticks (measured on the demo's
    data: the loss falls 28.9 -> 11.3 from mu 0 to 0.7, then 11.3 -> 11.1 to 1.2). A Gauss-Newton
    step from the off value follows the steep start of such a curve and two iterations stopped at
    mu 0.08-0.10 for a truth of 0.98, with an interval of a point that was not the minimum.

    `base_steps` (the screen's step of the current model's parameters per candidate,
    _linear_screen's): the line moves them too, theta_cur + s db (clipped), and a fit starts there.
    An effect that trades with a base parameter needs it: measured on the benchmark's hardening 3x
    (truth 1342 Pa with a yield stress 18% below the base refit's), along the screen's step the
    calibration loss goes 0.8036, 0.8006, 0.7966 at s = 0.5, 1, 2 with the yield stress moving
    with it, and rises 0.8072, 0.8123, 0.8362 with the base held.
    Each note holds the line's losses and `best_loss` (the current fit's loss where nothing along
    the line beats it): what the realised screen ranks by."""
    starts, notes, sets, meta = [], [], [], []
    lo0, hi0 = parts0.bounds()
    for c in cands:
        d = steps.get(c.name)
        db = None if base_steps is None else base_steps.get(c.name)
        lo = np.array([p.lo for p in c.params])
        hi = np.array([p.hi for p in c.params])
        points: list[tuple[np.ndarray, np.ndarray]] = []
        if d is not None and np.any(d != 0):
            for m in multiples:
                th = np.clip(c.off + m * d, lo, hi)
                cur = fit0.theta if db is None else np.clip(fit0.theta + m * db, lo0, hi0)
                if not any(np.allclose(th, t) and np.allclose(cur, u) for u, t in points):
                    points.append((cur, th))
        meta.append((c, len(sets), points))
        full = Parts(parts0.cands + [c])
        sets += [full.overrides(np.concatenate([cur, th])) for cur, th in points]
    vecs = ev.vectors(sets, episodes) if sets else []
    for c, a, points in meta:
        losses = [float(np.mean(v ** 2)) for v in vecs[a:a + len(points)]]
        best, cur = c.off.astype(float), fit0.theta
        if losses and min(losses) < fit0.loss:
            # the point nearest the off value that reaches all but `flat` of the line's best
            # improvement: on a saturated plateau the far end (often the bound) is no better
            # supported than its start, and a fit at a bound fails the identifiability gate
            lo_loss = min(losses)
            near = [k for k, v in enumerate(losses) if v <= lo_loss + flat * (fit0.loss - lo_loss)]
            scale = np.array([p.step for p in c.params])
            cur, best = points[min(near, key=lambda k: np.linalg.norm((points[k][1] - c.off) / scale))]
        starts.append(np.concatenate([cur, best]))
        notes.append({"candidate": c.name, "line": [t.tolist() for _, t in points], "losses": losses,
                      "line_current": [u.tolist() for u, _ in points] if base_steps is not None else None,
                      "start": best.tolist(), "best_loss": min([fit0.loss] + losses)})
    return starts, notes


def _bound_verdicts(ev: Evaluator, fits: Sequence[FitResult], cands: Sequence[lib.Candidate], p_cur: int,
                    episodes: Sequence[int], n_eff: float, gates: stats.GateConfig) -> list[list[dict[str, Any] | None]]:
    """Per fit, per effect parameter: estimate.bound_verdict of its profile over its range on the
    calibration episodes where the fit ended at a bound (None elsewhere; one batched solve per fit
    with a parameter at a bound, none otherwise)."""
    from crosshand.diagnose.estimate import bound_verdict, profile_losses

    out = []
    for f, c in zip(fits, cands):
        lo, hi = f.parts.bounds()
        idx = list(range(p_cur, p_cur + c.k))
        at = stats.wald_at_bound(f.theta, f.covariance(n_eff), idx, c.off, lo, hi, gates)   # as decide tests it
        row: list[dict[str, Any] | None] = [None] * c.k
        if np.any(at):
            prof = profile_losses(ev, f.parts, f.theta, [j for j, a in zip(idx, at) if a], episodes)
            for i, j in enumerate(idx):
                if at[i]:
                    g, L = prof[j]
                    row[i] = {**bound_verdict(g, L, float(f.theta[j]), float(lo[j]), float(hi[j]), n_eff),
                              "grid": g.tolist(), "losses": L.tolist()}
        out.append(row)
    return out


def stronger_unidentifiable(decisions: list[stats.Decision]) -> list[stats.Decision]:
    """The rejected candidates that fail only the identifiability gate with a larger held-out gain
    than every accepted one ([] when none is accepted)."""
    accepted = [d.figures["held_out_gain"] for d in decisions if d.accepted]
    if not accepted:
        return []
    return [d for d in decisions if not d.accepted and d.figures["held_out_gain"] > max(accepted)
            and [k for k, v in d.gates.items() if not v] == ["identifiable"]]


def attribute(replay: Replay, floor: NoiseFloor, cfg: AttributeConfig | None = None,
              calibration: list[int] | None = None, held_out: list[int] | None = None) -> Attribution:
    cfg = cfg or AttributeConfig()
    cfg.bootstrap.validate()      # a bad refit count is refused before anything is simulated
    model = replay.model
    from crosshand.diagnose.measured import action_kind

    kinds = [action_kind(m) for m in replay.measurements]
    cal0, held0 = split(kinds)
    cal = calibration or cal0
    held = held_out or held0
    ev = Evaluator(replay, floor.sigma)
    base = lib.base_parameters(model)
    library = {c.name: c for c in lib.library(model) if cfg.candidates is None or c.name in cfg.candidates}
    if any(not len(m.camera_eyes) for m in replay.measurements):
        library.pop("depth_bias", None)   # the rays of the points are unknown without the cameras
    accepted: list[tuple[lib.Candidate, np.ndarray]] = []
    before_accept: list[tuple | None] = []   # the current model, held-out losses, localisation before each
    log: list[dict[str, Any]] = []
    ranking: list[dict[str, Any]] = []
    numerical: list[dict[str, Any]] = []
    theta_cur = base.off.copy()
    parts_cur = Parts([base])
    fit_cur = gauss_newton(ev, [parts_cur], [theta_cur], cal, cfg.iterations)[0]
    first_base = fit_cur
    held_raw = ev.per_frame([parts_cur.overrides(fit_cur.theta)], held)[0]
    loc_before = localise(_comparison(replay, held, held_raw, floor), replay.floor_z)
    loss_held_cur = ev.episode_losses(held_raw)
    held_before = float(np.sum(loss_held_cur))
    cal_raw = ev.per_frame([parts_cur.overrides(fit_cur.theta)], cal)[0]
    neff = stats.effective_sample_size([[(replay.measurements[e].points(t), d[t]) for t in range(1, len(d))]
                                        for e, d in zip(cal, cal_raw)])
    loc_cur = loc_before
    for rnd in range(cfg.max_rounds):
        remaining = [c for name, c in library.items() if name not in {a.name for a, _ in accepted}]
        if not remaining:
            break
        # (2) sensitivities of every remaining candidate at its off value, secants at several
        # probe sizes (screen_sets): one batched solve
        sets, cols, steps = screen_sets(remaining, parts_cur.overrides(fit_cur.theta), cfg.screen_scales)
        vecs = ev.vectors(sets, cal)
        J_extra = np.stack([(v - fit_cur.r) for v in vecs], axis=1) / steps
        base_steps: dict[str, np.ndarray] = {}
        predicted, screen_steps, screen_scale = _linear_screen(fit_cur, J_extra, cols, {c.name: c for c in remaining},
                                                               fit_cur.theta, parts_cur, base_steps)
        realised: dict[str, float] = {}
        if cfg.screen_rank == "realised":
            # every candidate's line (its step with the current parameters moving along, one batched
            # solve), ranked by the loss it reaches: the linear prediction is wrong both ways for a
            # curved response (measured on hardening 3x: hardening predicted 0.8050, reached 0.7966;
            # rate-dependent yield predicted 0.7988, the screen's best, reached 0.865 at half its
            # step and 1.02 at it)
            starts_all, notes_all = line_search_starts(ev, fit_cur, parts_cur, remaining, screen_steps, cal,
                                                       base_steps=base_steps)
            realised = {n["candidate"]: n["best_loss"] for n in notes_all}
            order = sorted(realised, key=lambda n: (realised[n], predicted[n]))
            short = order[:cfg.shortlist]
            by_name = {n["candidate"]: (st, n) for st, n in zip(starts_all, notes_all)}
            cand_starts = [by_name[n][0] for n in short]
            line_notes = [by_name[n][1] for n in short]
        else:
            order = sorted(predicted, key=predicted.get)
            short = order[:cfg.shortlist]
            if cfg.line_search:
                cand_starts, line_notes = line_search_starts(ev, fit_cur, parts_cur, [library[n] for n in short],
                                                             screen_steps, cal)
            else:
                cand_starts = [np.concatenate([fit_cur.theta, library[n].off.astype(float)]) for n in short]
                line_notes = [None] * len(short)
        # (3) full fits of the shortlist with the base (and accepted) parameters, and beside them
        # the current model itself refitted from the same start with the same effort: a
        # candidate is compared with that, not with the fit it started from, or the further
        # iterations of the base (and accepted) parameters would count as the candidate's gain
        # (measured: 8% held-out "gain" of candidates stuck at their off values after a round)
        parts_list, starts = [parts_cur], [fit_cur.theta.copy()]
        for name, st in zip(short, cand_starts):
            parts_list.append(Parts(parts_cur.cands + [library[name]]))
            starts.append(st)
        if cfg.fitter == "cma":
            fits = [cma_es(ev, p, s, cal, cfg.cma_generations) for p, s in zip(parts_list, starts)]
        else:
            fits = gauss_newton(ev, parts_list, starts, cal, cfg.iterations)
        null_fit, fits = fits[0], fits[1:]
        # (4) held-out scores and gates
        held_raws = ev.per_frame([f.parts.overrides(f.theta) for f in [null_fit] + fits], held)
        null_raw, held_raws = held_raws[0], held_raws[1:]
        if null_fit.loss < fit_cur.loss:
            fit_cur = null_fit
            loss_held_cur = ev.episode_losses(null_raw)
            loc_cur = localise(_comparison(replay, held, null_raw, floor), replay.floor_z)
            if rnd == 0:   # the base refit: the "before" of the whole attribution
                first_base, held_before, loc_before = fit_cur, float(np.sum(loss_held_cur)), loc_cur
        verdicts = _bound_verdicts(ev, fits, [library[n] for n in short], len(fit_cur.theta), cal, neff["n_eff"],
                                   cfg.gates)
        decisions = []
        for name, f, hr, line, bv in zip(short, fits, held_raws, line_notes, verdicts):
            loss_h = ev.episode_losses(hr)
            strata = [kinds[e] for e in held]
            gain, se = stats.held_out_gain(loss_h, loss_held_cur, strata)
            dof = stats.gain_degrees_of_freedom(len(held), strata)
            c = library[name]
            dbic = stats.delta_bic(f.loss, fit_cur.loss, c.k, neff["n_eff"])
            cov = f.covariance(neff["n_eff"])
            lo, hi = f.parts.bounds()
            p_cur = len(fit_cur.theta)
            eff_idx = list(range(p_cur, p_cur + c.k))
            loc_c = localise(_comparison(replay, held, hr, floor), replay.floor_z)
            flagged = flagged_cells(loc_cur, cfg.unexplained_contrast)
            d = stats.decide(name, gain, se, dof, dbic, f.theta, cov, eff_idx, list(range(base.k)), c.off, lo, hi,
                             flagged_excess(loc_cur, flagged), flagged_excess(loc_c, flagged), cfg.gates,
                             lr_off=stats.off_likelihood_ratio(f.loss, fit_cur.loss, neff["n_eff"]),
                             bound_verdicts=bv, names=[p.name for p in f.parts.params],
                             kinds=stats.kind_gains(loss_h, loss_held_cur, strata) if cfg.kind_gate else None)
            d.figures["flagged_cells"] = flagged
            d.figures["line_search"] = line
            d.figures.update({"calibration_loss": f.loss, "calibration_loss_before": fit_cur.loss,
                              "held_out_loss": float(np.sum(loss_h)), "held_out_loss_before": float(np.sum(loss_held_cur)),
                              "held_out_episode_losses": loss_h.tolist(),
                              "held_out_episode_losses_before": np.asarray(loss_held_cur).tolist(),
                              "linear_prediction": predicted[name], "screen_probe_share": screen_scale[name],
                              "screen_realised": realised.get(name),
                              "round": rnd + 1, "kind": c.kind,
                              "parameters": {p.name: float(t) for p, t in zip(c.params, f.theta[p_cur:])},
                              "base": {p.name: float(np.exp(t) if p.log else t) for p, t in zip(base.params, f.theta[:base.k])}})
            decisions.append((d, f, loss_h, loc_c))
            log.append({"candidate": name, "accepted": d.accepted, "reason": d.reason, "gates": d.gates, **d.figures})
        for name in order[cfg.shortlist:]:
            log.append({"candidate": name, "accepted": False,
                        "reason": ("not shortlisted by the screen" if realised else "not shortlisted by the linear pass"),
                        "round": rnd + 1, "linear_prediction": predicted[name], "screen_realised": realised.get(name),
                        "gates": {}})
        if rnd == 0:
            ranking = sorted([{"candidate": d.candidate, "held_out_gain": d.figures["held_out_gain"],
                               "accepted": d.accepted} for d, *_ in decisions], key=lambda x: -x["held_out_gain"])
            ranking += [{"candidate": nm, "held_out_gain": None, "accepted": False} for nm in order[cfg.shortlist:]]
            if cfg.numerical:
                numerical = _numerical(ev, replay, parts_cur, fit_cur, held, loss_held_cur, [kinds[e] for e in held],
                                       cfg.gates, cfg.numerical_grid)
        passing = [x for x in decisions if x[0].accepted]
        if passing and cfg.defer_to_unidentifiable:
            # a candidate that explains more of the held-out error than the best passing one and fails
            # only identifiability (a saturated effect whose fit ran to its bound) says the residual
            # is most likely its effect: accepting the weaker one would name a wrong effect, which is
            # worse than no confident answer (DIAGNOSE.md). So nothing is accepted this round.
            shadow = stronger_unidentifiable([d for d, *_ in decisions])
            if shadow:
                names = ", ".join(f"{d.candidate} (gain {d.figures['held_out_gain']:.3f})" for d in shadow)
                for d, *_ in passing:
                    entry = next(e for e in reversed(log) if e["candidate"] == d.candidate and e.get("round") == rnd + 1)
                    entry["accepted"] = d.accepted = False
                    entry["reason"] = d.reason = (f"held back: {names} explains more of the held-out error but "
                                                  f"is not identifiable")
                    for r in ranking if rnd == 0 else []:
                        if r["candidate"] == d.candidate:
                            r["accepted"] = False
                passing = []
        if not passing:
            break
        d, f, loss_h, loc_c = max(passing, key=lambda x: x[0].figures["held_out_gain"])
        c = library[d.candidate]
        if cfg.polish > 0 and cfg.fitter == "gauss_newton":
            f, loss_h, loc_c = _polish(ev, replay, f, loss_h, loc_c, cal, held, floor, cfg, neff["n_eff"],
                                       len(fit_cur.theta), c, log, rnd + 1)
        before_accept.append((parts_cur, fit_cur, loss_held_cur, loc_cur))
        accepted.append((c, f.theta[len(fit_cur.theta):]))
        parts_cur, fit_cur, loss_held_cur, loc_cur = f.parts, f, loss_h, loc_c
    dropped: list[dict[str, Any]] = []
    all_eps = None
    if accepted and cfg.all_episodes:
        everything = list(range(len(replay.measurements)))
        # n_eff of all episodes: the calibration's per residual, times all episodes' residual count
        n_all = sum(sum(len(replay.measurements[e].points(t)) for t in range(1, replay.measurements[e].n_frames))
                    for e in everything)
        neff_all = neff["n_eff"] * n_all / max(neff["n"], 1)

        def drop(k: int, record: dict[str, Any]) -> tuple[Parts, np.ndarray]:
            # the calibration model without accepted effect k, and its held-out figures: the state
            # before it was accepted where it was the last one, else refitted without it
            nonlocal parts_cur, fit_cur, loss_held_cur, loc_cur
            name = accepted[k][0].name
            if k == len(accepted) - 1 and before_accept[k] is not None:
                parts_cur, fit_cur, loss_held_cur, loc_cur = before_accept[k]
            else:
                p, th = final_refit.without(parts_cur, fit_cur.theta, k)
                fit_cur = gauss_newton(ev, [p], [th], cal, cfg.iterations)[0]
                parts_cur = p
                raw = ev.per_frame([p.overrides(fit_cur.theta)], held)[0]
                loss_held_cur = ev.episode_losses(raw)
                loc_cur = localise(_comparison(replay, held, raw, floor), replay.floor_z)
                for j in range(k + 1, len(before_accept)):
                    before_accept[j] = None      # those states held the dropped effect
            accepted.pop(k)
            before_accept.pop(k)
            entry = next(e for e in log if e["candidate"] == name and e["accepted"])
            entry["accepted"] = False
            entry["reason"] = "dropped after the refit over all episodes: " + "; ".join(record["failed"])
            entry["all_episodes_dropped"] = record
            for r in ranking:
                if r["candidate"] == name:
                    r["accepted"] = False
            return parts_cur, fit_cur.theta

        est, parts_cur, dropped = final_refit.settle(ev, parts_cur, fit_cur.theta, everything,
                                                     max(cfg.iterations, 4), neff_all, cfg.gates, drop)
        if est is not None and cfg.bootstrap.refits:
            # the decision stands on the estimate as fitted; the reported parameters are corrected
            # for the estimator's bias under the sensor noise (diagnose.bootstrap)
            try:
                est = bias_corrected_estimate(ev, est, cfg.bootstrap)
            except CrosshandError as e:
                # a copy the model cannot replay (its refill beyond the capacity, an unstable refit)
                # leaves the estimate as fitted, and says so
                est.bias_correction = {"error": f"{type(e).__name__}: {e}", "refits": cfg.bootstrap.refits}
        if est is not None:
            all_eps = {"base": {p.name: float(np.exp(t) if p.log else t)
                                for p, t in zip(base.params, est.theta[:base.k])}, **est.to_json()}
    final = parts_cur.overrides(fit_cur.theta if all_eps is None else est.theta)
    acc = [{"candidate": c.name, "parameters": {p.name: float(t) for p, t in zip(c.params, th)},
            **next(x for x in log if x["candidate"] == c.name and x["accepted"])} for c, th in accepted]
    if all_eps is not None:
        a0 = base.k
        for entry, (c, _) in zip(acc, accepted):
            sl = slice(a0, a0 + c.k)
            a0 += c.k
            # the decision's figures stay in the log; the answer's parameters are the all-episode ones
            entry.update({"theta_calibration": entry.get("theta"), "interval_calibration": entry.get("interval"),
                          "theta": est.theta[sl].tolist(),
                          "interval": [est.interval[0][sl].tolist(), est.interval[1][sl].tolist()],
                          "se": est.se[sl].tolist(),
                          "estimate": "all episodes; jackknife over episodes united with the profile interval" +
                                      ("; bias-corrected (parametric bootstrap)"
                                       if (est.bias_correction or {}).get("theta_uncorrected") else ""),
                          "parameters": {p.name: float(t) for p, t in zip(c.params, est.theta[sl])}})
            verdicts = [(est.profile or {}).get(str(j), {}).get("bound") for j in range(sl.start, sl.stop)]
            entry["one_sided"] = [v.get("one_sided") if v else None for v in verdicts]
            entry["bound_verdicts_all_episodes"] = verdicts
    answer = _answer(accepted, loc_cur, cfg, numerical, acc, dropped)
    return Attribution(
        accepted=acc, split={"calibration": cal, "held_out": held, "kinds": kinds}, ranking=ranking, log=log,
        answer=answer,
        base_fit={"theta": first_base.theta.tolist(), "loss": first_base.loss,
                  "parameters": {p.name: float(np.exp(t)) for p, t in zip(base.params, first_base.theta)}},
        final_overrides={k: (list(v) if isinstance(v, tuple) else v) for k, v in final.items()},
        localisation_before=loc_before, localisation_after=loc_cur, held_out_before=held_before,
        held_out_after=float(np.sum(loss_held_cur)), n_eff=neff, all_episodes=all_eps, dropped=dropped,
        cost={"batched_solves": ev.runs, "scene_frames": ev.scene_frames}, numerical=numerical)


def _polish(ev: Evaluator, replay: Replay, f: FitResult, loss_h: np.ndarray, loc_c: dict, cal: list[int],
            held: list[int], floor: NoiseFloor, cfg: AttributeConfig, n_eff: float, p_cur: int, c: lib.Candidate,
            log: list[dict[str, Any]], rnd: int) -> tuple[FitResult, np.ndarray, dict]:
    """Further Gauss-Newton iterations of the accepted fit alone (AttributeConfig.polish; off by
    default). The decision stands; its record gets the polished parameters, interval and held-out
    loss. Measured on the tiny floor-friction dataset (true mu 0.558): two iterations 0.525
    [0.496, 0.555], three more 0.669 [0.626, 0.712] with a lower calibration loss: the calibration
    split holds one push-slide (presses do not see the floor's friction), whose own optimum with
    the base refit is not the truth; the Gauss-Newton interval (residual variance, n / n_eff)
    does not hold that episode-to-episode spread."""
    pf = gauss_newton(ev, [f.parts], [f.theta], cal, cfg.polish)[0]
    if not pf.loss < f.loss:
        return f, loss_h, loc_c
    hr = ev.per_frame([pf.parts.overrides(pf.theta)], held)[0]
    new_loss_h = ev.episode_losses(hr)
    cov = pf.covariance(n_eff)
    idx = list(range(p_cur, p_cur + c.k))
    s = np.sqrt(np.maximum(np.diag(cov)[idx], 0.0))
    th = pf.theta[idx]
    z = cfg.gates.interval_z
    entry = next(x for x in log if x["candidate"] == c.name and x.get("round") == rnd and x["accepted"])
    entry.update({"theta_before_polish": entry.get("theta"), "interval_before_polish": entry.get("interval"),
                  "theta": th.tolist(), "interval": [(th - z * s).tolist(), (th + z * s).tolist()],
                  "polish_iterations": cfg.polish, "calibration_loss_polished": pf.loss,
                  "held_out_loss_polished": float(np.sum(new_loss_h)),
                  "parameters": {p.name: float(t) for p, t in zip(c.params, th)}})
    return pf, new_loss_h, localise(_comparison(replay, held, hr, floor), replay.floor_z)


def _numerical(ev: Evaluator, replay: Replay, parts: Parts, fit: FitResult, held: list[int],
               loss_held: np.ndarray, strata: list[str], gates: stats.GateConfig,
               grid: bool = True) -> list[dict[str, Any]]:
    """Held-out gain of the current fit discretised finer (no refit): half the substep, and half
    the cell (with the particle spacing and the substep; a second compiled engine holding only
    the held-out episodes). Only a gain counts against physics: if a finer discretisation alone
    explains part of the residual (held-out error down by the acceptance gate, stats.gain_threshold),
    that part is discretisation error and no physical effect may take credit for it. A finer
    model that does worse (the base parameters were fitted at the coarse discretisation) says the
    fit is tied to the discretisation, which is reported, not blamed."""
    out = []
    for name, factor in lib.numerical_variants(grid):
        if name == "substeps":
            ev2 = Evaluator(replay, ev.sigma, dt=replay.solver_config.dt * factor)
            fine = None
        else:
            fm = lib.refined_model(replay.model, factor)
            fm.scenes = len(held)
            fine = Replay(fm, [replay.measurements[e] for e in held])
            ev2 = Evaluator(fine, ev.sigma)
        eps = held if fine is None else list(range(len(held)))
        raw = ev2.per_frame([parts.overrides(fit.theta)], eps)[0]
        loss = ev2.episode_losses(raw)
        gain, se = stats.held_out_gain(loss, loss_held, strata)
        threshold = stats.gain_threshold(se, stats.gain_degrees_of_freedom(len(held), strata), gates)
        out.append({"variant": name, "factor": factor, "held_out_gain": gain, "gain_se": se,
                    "gain_threshold": threshold, "changes_the_error": bool(abs(gain) >= threshold),
                    "blames_discretisation": bool(gain >= threshold)})
        ev.runs += ev2.runs
        ev.scene_frames += ev2.scene_frames
        if fine is not None:
            fine.close()
    replay.solver(replay.solver_config.dt)
    return out


def resting_excess(loc: dict[str, Any]) -> float:
    """Excess error of the approach phase (before the hand touches), pooled over the regions: what
    the replay leaves where no action acts (sensor noise, the filled initial state, the object
    settling), the reference a structured residual must stand out from."""
    cells = [v for k, v in loc["table"].items() if k.endswith("|approach") and v["excess"] is not None and v["n"]]
    if not cells:
        return 1.0
    return float(np.sqrt(sum(v["n"] * v["excess"] ** 2 for v in cells) / sum(v["n"] for v in cells)))


def structured(loc: dict[str, Any], cfg: AttributeConfig) -> bool:
    """A residual is structured when, after the hand acts, the part of it that neighbouring points
    share (diagnose.structure: the residual's coherent mean square, the noise dropped out) is
    significant against independent noise (sign-flip z >= unexplained_z) and rises over its value
    before the hand acts by at least unexplained_coherent floor^2 (0.25: a coherent part of half
    the noise floor's RMS, a quarter of the loss of a model at the floor, five times what the
    held-out gate's 5% asks of an effect).

    Why not the old rule (the top cell's excess >= 1.5 x the median cell's and >= 2 x the resting
    excess): an effect that moves the whole object alike raises every cell (the benchmark's
    out-of-library swelling, base refitted: the flagged cell 2.79 floors against a median of 2.08,
    a contrast of 1.34), and white noise of a floor estimated too low passes any excess test. On
    the benchmark's datasets: swelling's coherent part 2.64 floor^2 after the hand acts (0.05 at
    rest, z 55), the null dataset's 0.029 (0.015 at rest; z 6.4: significant, a fill's trace, but
    a tenth of the threshold).

    The rise over rest, not the level: a sensor whose noise is not white, or the fill of the first
    frame, leaves a coherent part before the hand acts as after."""
    st = loc.get("structure")
    if not loc.get("top") or not st:
        return False
    acting, rest = st["acting"], st["rest"]
    rise = acting["coherent_ms"] - max(rest["coherent_ms"], 0.0)
    return bool(acting["z"] >= cfg.unexplained_z and rise >= cfg.unexplained_coherent)


def _one_sided_note(entry: dict[str, Any], c: lib.Candidate) -> str:
    """' (name >= a: ...)' for each parameter of an accepted entry whose value is only bounded on one
    side (the loss flat up to its range's end), '' otherwise."""
    notes = []
    lo, hi = entry.get("interval") or (None, None)
    verdicts = entry.get("bound_verdicts_all_episodes") or [None] * c.k
    for i, (p, side, v) in enumerate(zip(c.params, entry.get("one_sided") or [None] * c.k, verdicts)):
        if side and lo is not None:
            rel, end = (">=", lo[i]) if side == "lower bound" else ("<=", hi[i])
            notes.append(f"{p.name} {rel} {end:.3g}: the loss is flat up to the end of its range, "
                         f"{p.hi if side == 'lower bound' else p.lo:g}; the value is a {side}")
        elif v and v.get("verdict") == "past bound" and v["bound"] != float(c.off[i]):
            # (at the off value's end the loss falling toward it says the effect is not wanted: the
            # interval arm's business, final_refit, not a note on a value that may lie beyond)
            # accepted on the calibration episodes, but over all of them the loss still falls at
            # the bound: the range, not the data, ends the estimate
            notes.append(f"{p.name} = {v['bound']:g}, the end of its range: the loss still falls there, "
                         f"the value may lie beyond")
    return f" ({'; '.join(notes)})" if notes else ""


def _answer(accepted: list, loc: dict[str, Any], cfg: AttributeConfig, numerical: list[dict[str, Any]],
            entries: list[dict[str, Any]] | None = None, dropped: list[dict[str, Any]] | None = None) -> str:
    parts = []
    if accepted:
        entries = entries or [{} for _ in accepted]
        parts.append("missing effect(s): " + ", ".join(c.name + _one_sided_note(e, c)
                                                        for (c, _), e in zip(accepted, entries)))
    if dropped:
        parts.append(final_refit.dropped_note(dropped))
    num = [n["variant"] for n in numerical if n["blames_discretisation"]]
    if num:
        parts.append("discretisation error: a finer " + " and a finer ".join(num) + " alone lowers the held-out "
                     "error beyond the gate; refine the model before trusting " +
                     ("the accepted effect" if accepted else "an attribution"))
    top = loc.get("top")
    if top and not accepted and structured(loc, cfg):
        ref = resting_excess(loc)
        st = loc["structure"]
        parts.append(f"unexplained residual, {top['region']}, during {top['phase']}, {top['direction']} "
                     f"(excess {top['excess']:.1f}x the noise floor, {top['excess'] / ref:.1f}x the model's error "
                     f"before the hand touches; a coherent part of {np.sqrt(max(st['acting']['coherent_ms'], 0)):.2f} "
                     f"floors RMS after the hand acts, {np.sqrt(max(st['rest']['coherent_ms'], 0)):.2f} before; "
                     f"no library effect passes the gates)")
    if not parts:
        parts.append("no confident answer: no effect passes the gates and the residual is not structured")
    return "; ".join(parts)
