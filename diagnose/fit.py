"""Fitting candidates: batched Gauss-Newton (Levenberg-Marquardt) and batched CMA-ES.

Gauss-Newton: the Jacobian of the residual vector by forward differences, all columns of all
candidates simulated side by side in one batched solve (a scene per perturbed parameter set),
then a bounded, damped least-squares step per candidate (scipy's lsq_linear on the stacked system
[J; sqrt(lambda) I] du = [-r; 0] in scaled coordinates u = theta / step). A step that raises the
loss is refused and lambda grows; a fit that refused every step can be given a second chance
with shorter and more damped steps (backtrack_refused: the bootstrap's refits use it). CMA-ES (`cma`): a population of candidates per generation,
simulated side by side in one batched solve, for effects whose residual is not smooth.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.optimize import lsq_linear

from crosshand.diagnose.evaluate import Evaluator
from crosshand.diagnose.library import Candidate, Param


@dataclass
class Parts:
    """A model under fit: candidates (base first) with theta slices into one vector."""
    cands: list[Candidate]

    @property
    def params(self) -> list[Param]:
        return [p for c in self.cands for p in c.params]

    def split(self, theta: np.ndarray) -> list[np.ndarray]:
        out, i = [], 0
        for c in self.cands:
            out.append(theta[i:i + c.k])
            i += c.k
        return out

    def overrides(self, theta: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for c, th in zip(self.cands, self.split(theta)):
            out.update(c.apply(th, out))
        return out

    @property
    def name(self) -> str:
        return "+".join(c.name for c in self.cands[1:]) or "base"

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([p.lo for p in self.params]), np.array([p.hi for p in self.params])

    def steps(self) -> np.ndarray:
        return np.array([p.step for p in self.params])


@dataclass
class FitResult:
    parts: Parts
    theta: np.ndarray
    loss: float                 # mean squared normalised residual on the calibration episodes
    r: np.ndarray
    J: np.ndarray               # d r / d theta at theta (natural units)
    n: int
    history: list[float] = field(default_factory=list)
    trials: list[np.ndarray] = field(default_factory=list)   # every theta evaluated, in order (history's)

    def covariance(self, n_eff: float) -> np.ndarray:
        """Gauss-Newton covariance of theta, s^2 (J^T J)^-1 inflated by n / n_eff (correlated
        residuals carry n_eff independent pieces of information, not n)."""
        p = len(self.theta)
        s2 = float(self.r @ self.r) / max(self.n - p, 1)
        JtJ = self.J.T @ self.J
        cov = s2 * np.linalg.pinv(JtJ, rcond=1e-10)
        return cov * (self.n / max(n_eff, 1.0))


def perturbed(parts: Parts, theta: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """The parameter sets of a forward-difference Jacobian at theta: theta itself, then theta with
    parameter j moved by its step (backwards where the step would cross the upper bound), and the
    signed steps [p]."""
    lo, hi = parts.bounds()
    h = parts.steps()
    sets = [theta]
    signs = np.ones(len(theta))
    for j in range(len(theta)):
        t = theta.copy()
        if t[j] + h[j] > hi[j]:
            signs[j] = -1.0
        t[j] += signs[j] * h[j]
        sets.append(t)
    return sets, signs * h


def gauss_newton(ev: Evaluator, parts_list: Sequence[Parts], starts: Sequence[np.ndarray], episodes: Sequence[int],
                 iterations: int = 3, lam0: float = 1e-2,
                 episode_sets: Sequence[Sequence[int]] | None = None) -> list[FitResult]:
    """Fit every Parts from its start, side by side (one batched solve per iteration), on
    `episodes`, or each Parts on its own episodes (`episode_sets`, one per Parts: the bootstrap's
    replicas, each a copy of the data)."""
    if episode_sets is not None and len(episode_sets) != len(parts_list):
        raise ValueError(f"gauss_newton: {len(episode_sets)} episode sets for {len(parts_list)} fits")
    states = [dict(parts=p, theta=np.asarray(s, float).copy(), best=None, lam=lam0, hist=[], trials=[])
              for p, s in zip(parts_list, starts)]
    for it in range(iterations + 1):
        final = it == iterations
        sets, meta, own = [], [], []
        for i, st in enumerate(states):
            if final:
                th_sets, hs = [st["theta"]], None
            else:
                th_sets, hs = perturbed(st["parts"], st["theta"])
            meta.append((i, len(sets), len(th_sets), hs))
            sets += [st["parts"].overrides(t) for t in th_sets]
            own += [episodes if episode_sets is None else episode_sets[i]] * len(th_sets)
        vecs = ev.vectors(sets, episodes) if episode_sets is None else ev.vectors_pairs(list(zip(sets, own)))
        for i, a, n, hs in meta:
            st = states[i]
            r = vecs[a]
            loss = float(np.mean(r ** 2))
            st["hist"].append(loss)
            st["trials"].append(st["theta"].copy())
            J = None if hs is None else np.stack([(vecs[a + 1 + j] - r) / hs[j] for j in range(n - 1)], axis=1)
            best = st["best"]
            if best is None or loss < best["loss"]:
                st["best"] = dict(theta=st["theta"].copy(), r=r, J=J if J is not None else (best or {}).get("J"),
                                  loss=loss)
                st["lam"] = max(st["lam"] / 3.0, 1e-6)
            else:
                st["lam"] *= 4.0
            if not final:
                st["theta"] = _step(st["parts"], st["best"], st["lam"])
    out = []
    for st in states:
        b = st["best"]
        out.append(FitResult(st["parts"], b["theta"], b["loss"], b["r"], b["J"], len(b["r"]), st["hist"],
                             st["trials"]))
    return out


BACKTRACK_FRACTIONS = (0.5, 0.25, 0.125)   # of the refused first step, along it
BACKTRACK_LAMBDAS = (1.0, 10.0)            # Levenberg dampings of a fresh step from the start (_step's scale)


def refused_every_step(fit: FitResult) -> bool:
    """No trial lowered the loss below the start's: the fit returned its start (history[0] is it)."""
    return len(fit.history) > 1 and min(fit.history[1:]) >= fit.history[0]


def backtrack_refused(ev: Evaluator, fits: Sequence[FitResult], episodes: Sequence[int],
                      episode_sets: Sequence[Sequence[int]] | None = None,
                      fractions: Sequence[float] = BACKTRACK_FRACTIONS,
                      lambdas: Sequence[float] = BACKTRACK_LAMBDAS) -> tuple[list[FitResult], list[dict[str, Any]]]:
    """A second chance for the fits that refused every step (refused_every_step), all tried in one
    batched solve: shorter steps from the start along the refused first step (`fractions` of it),
    and steps of the start's own Jacobian with a heavier Levenberg damping (`lambdas`, which also
    turn the step toward the gradient). The lowest loss below the start's is taken (its residual;
    the Jacobian stays the start's: it is not evaluated there); where none is below, the fit is
    returned as it was. Returns the fits (the others unchanged, the same objects) and, per fit
    tried, a record (index, the losses, what was taken).

    Why (docs/diagnose.md, sessions 14-15): gauss_newton's retry after a refusal re-solves with 4x
    the damping, which at a damping of 1% of J^T J's scale is the same step again, so a first step
    that overshoots (a forward-difference secant on a curved loss) leaves a short fit, such as the
    bootstrap's two iterations, at its start, and a shift of exactly zero that was not measured."""
    if episode_sets is not None and len(episode_sets) != len(fits):
        raise ValueError(f"backtrack_refused: {len(episode_sets)} episode sets for {len(fits)} fits")
    out, records, sets, own, meta = list(fits), [], [], [], []
    for i, f in enumerate(fits):
        if not refused_every_step(f) or f.J is None:
            continue
        lo, hi = f.parts.bounds()
        tries, kinds = [], []
        if len(f.trials) > 1:       # trials[0] is the start, trials[1] the first step from it
            d = f.trials[1] - f.trials[0]
            tries += [np.clip(f.theta + a * d, lo, hi) for a in fractions]
            kinds += [f"{a:g} of the first step" for a in fractions]
        best = dict(theta=f.theta, r=f.r, J=f.J)
        tries += [_step(f.parts, best, lam) for lam in lambdas]
        kinds += [f"a step damped by lambda {lam:g}" for lam in lambdas]
        meta.append((i, len(sets), tries, kinds))
        sets += [f.parts.overrides(t) for t in tries]
        own += [episodes if episode_sets is None else episode_sets[i]] * len(tries)
    if not sets:
        return out, records
    vecs = ev.vectors(sets, episodes) if episode_sets is None else ev.vectors_pairs(list(zip(sets, own)))
    for i, a, tries, kinds in meta:
        f = fits[i]
        losses = [float(np.mean(vecs[a + k] ** 2)) for k in range(len(tries))]
        k = int(np.argmin(losses))
        rec = {"fit": i, "start_loss": f.loss, "tried": kinds, "losses": losses, "taken": None}
        if losses[k] < f.loss:
            rec["taken"] = kinds[k]
            out[i] = FitResult(f.parts, tries[k].copy(), losses[k], vecs[a + k], f.J, len(vecs[a + k]),
                               list(f.history) + [losses[k]], list(f.trials) + [tries[k].copy()])
        records.append(rec)
    return out, records


def _step(parts: Parts, best: dict, lam: float) -> np.ndarray:
    theta, r, J = best["theta"], best["r"], best["J"]
    h = parts.steps()
    lo, hi = parts.bounds()
    Js = J * h  # scaled coordinates u = theta / h
    p = Js.shape[1]
    scale = np.sqrt(lam * max(np.mean(np.sum(Js ** 2, axis=0)), 1e-12))
    A = np.vstack([Js, scale * np.eye(p)])
    b = np.concatenate([-r, np.zeros(p)])
    res = lsq_linear(A, b, bounds=((lo - theta) / h, (hi - theta) / h), method="bvls")
    return np.clip(theta + res.x * h, lo, hi)


def cma_es(ev: Evaluator, parts: Parts, start: np.ndarray, episodes: Sequence[int], generations: int = 8,
           popsize: int | None = None, seed: int = 0) -> FitResult:
    """CMA-ES in scaled coordinates; each generation's population is one batched evaluation."""
    import cma

    h = parts.steps()
    lo, hi = parts.bounds()
    x0 = np.asarray(start, float) / h
    opts = {"bounds": [list(lo / h), list(hi / h)], "seed": seed + 1, "verbose": -9}
    if popsize:
        opts["popsize"] = popsize
    es = cma.CMAEvolutionStrategy(x0, 2.0, opts)
    best = None
    hist = []
    for _ in range(generations):
        xs = es.ask()
        thetas = [np.clip(np.asarray(x) * h, lo, hi) for x in xs]
        vecs = ev.vectors([parts.overrides(t) for t in thetas], episodes)
        losses = [float(np.mean(v ** 2)) for v in vecs]
        es.tell(xs, losses)
        k = int(np.argmin(losses))
        hist.append(losses[k])
        if best is None or losses[k] < best[0]:
            best = (losses[k], thetas[k], vecs[k])
    # a Jacobian at the optimum for the intervals (one more batched solve)
    sets, hs = perturbed(parts, best[1])
    vecs = ev.vectors([parts.overrides(t) for t in sets], episodes)
    J = np.stack([(vecs[1 + j] - vecs[0]) / hs[j] for j in range(len(hs))], axis=1)
    return FitResult(parts, best[1], float(np.mean(vecs[0] ** 2)), vecs[0], J, len(vecs[0]), hist)
