"""The accepted model refitted on every episode, and re-gated there.

The decision is made on the calibration split (the held-out gain must be earned on episodes the
fit did not see); the reported parameters are then refitted on all episodes (diagnose.estimate).
That refit can undo a decision: measured on the benchmark's hand adhesion 10x, round 2 accepted
hardening on the calibration episodes (1431 Pa, interval [1135, 1728]) and over all episodes the
pair's refit put it at 112 Pa with an interval [-54, 277] that holds its off value, 0. DIAGNOSE.md
accepts an effect only if its fitted parameter is identifiable; the parameter the answer reports
is the all-episode one, so an effect whose all-episode estimate is not identifiable is not
reported as found: it is dropped, the model without it is refitted over all episodes again, and
the answer says what was dropped and why.

Which arms of identifiability are re-tested over all episodes, and why:
* the interval excludes the off value (the all-episode interval: the jackknife over episodes
  united with the profile likelihood-ratio interval; for several parameters, as in the decision,
  one parameter's interval excluding its off value suffices);
* not collinear with a base parameter (|correlation| from the Gauss-Newton information J^T J of
  all episodes at the estimate, against the same threshold as the decision's);
* not the bound arm: a parameter that ends at the far end of its range with the loss still falling
  there ("past bound": the data want more of the effect, which supports its presence) keeps the
  effect, and the answer says the value may lie beyond (attribute._one_sided_note).
When several accepted effects fail, the one accepted last is dropped first (it was accepted given
the others), and the rest re-tested after the refit without it.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from crosshand.diagnose.estimate import Estimate, over_all_episodes
from crosshand.diagnose.fit import Parts
from crosshand.diagnose.stats import GateConfig


def effect_slices(parts: Parts) -> list[slice]:
    """The theta slice of every candidate after the base (parts.cands[0])."""
    out, a = [], parts.cands[0].k
    for c in parts.cands[1:]:
        out.append(slice(a, a + c.k))
        a += c.k
    return out


def all_episode_identifiability(est: Estimate, parts: Parts, gates: GateConfig) -> list[dict[str, Any]]:
    """Per accepted effect (parts.cands[1:]): does its all-episode estimate pass the re-tested arms
    of identifiability (module doc)? Each: {"candidate", "identifiable", "interval", "off",
    "max_base_correlation", "pair", "failed": [sentences]}."""
    base_k = parts.cands[0].k
    names = [p.name for p in parts.params]
    corr = est.correlation if est.correlation is not None else np.zeros((len(names), len(names)))
    out = []
    for c, sl in zip(parts.cands[1:], effect_slices(parts)):
        lo, hi = est.interval[0][sl], est.interval[1][sl]
        off = np.asarray(c.off, float)
        excludes = bool(np.any((off < lo) | (off > hi)))
        block = np.abs(corr[sl, :base_k])
        i, j = np.unravel_index(int(np.argmax(block)), block.shape) if block.size else (0, 0)
        r = float(block[i, j]) if block.size else 0.0
        failed = []
        if not excludes:
            iv = ", ".join(f"{p.name} [{a:.4g}, {b:.4g}] holds {o:.4g}" for p, a, b, o in zip(c.params, lo, hi, off))
            failed.append(f"over all episodes the interval (jackknife over episodes united with the profile) "
                          f"holds the off value: {iv}")
        if r >= gates.collinearity:
            failed.append(f"over all episodes collinear with a base parameter: |corr({names[sl.start + i]}, "
                          f"{names[j]})| = {r:.3f} >= {gates.collinearity:g}")
        out.append({"candidate": c.name, "identifiable": not failed, "theta": est.theta[sl].tolist(),
                    "interval": [lo.tolist(), hi.tolist()], "off": off.tolist(), "max_base_correlation": r,
                    "pair": [names[sl.start + i], names[j]] if block.size else None, "failed": failed})
    return out


def settle(ev: Any, parts: Parts, theta: np.ndarray, episodes: Sequence[int], iterations: int, n_eff: float,
           gates: GateConfig, drop: Callable[[int, dict[str, Any]], tuple[Parts, np.ndarray]]
           ) -> tuple[Estimate | None, Parts, list[dict[str, Any]]]:
    """Refit `parts` (base + accepted effects, from `theta`, the calibration fit) on `episodes`, re-gate
    every accepted effect (all_episode_identifiability) and, while one fails, drop the one accepted
    last of those that fail: `drop(i, record)` (i indexes parts.cands[1:], record: why) returns the
    calibration model without it (the caller also restores its held-out figures), which is
    refitted again.

    Returns (the all-episode estimate of what remains, None when nothing does; its parts; a record
    per dropped effect: the candidate, its all-episode estimate and why it failed)."""
    dropped: list[dict[str, Any]] = []
    while len(parts.cands) > 1:
        profiled = list(range(parts.cands[0].k, len(theta)))
        est = over_all_episodes(ev, parts, theta, episodes, iterations, profiled=profiled, n_eff=n_eff)
        verdicts = all_episode_identifiability(est, parts, gates)
        failing = [k for k, v in enumerate(verdicts) if not v["identifiable"]]
        if not failing:
            return est, parts, dropped
        k = failing[-1]
        record = {**verdicts[k], "estimate": "all episodes",
                  "kept": [c.name for c in parts.cands[1:] if c.name != verdicts[k]["candidate"]]}
        dropped.append(record)
        parts, theta = drop(k, record)
    return None, parts, dropped


def without(parts: Parts, theta: np.ndarray, k: int) -> tuple[Parts, np.ndarray]:
    """parts and theta without accepted effect k (parts.cands[1 + k])."""
    sl = effect_slices(parts)[k]
    keep = np.r_[0:sl.start, sl.stop:len(theta)].astype(int)
    return Parts([c for i, c in enumerate(parts.cands) if i != 1 + k]), np.asarray(theta, float)[keep]


def dropped_note(dropped: Sequence[dict[str, Any]]) -> str:
    """The answer's sentence on effects accepted on the calibration episodes and dropped over all."""
    if not dropped:
        return ""
    parts = []
    for d in dropped:
        parts.append(f"{d['candidate']} (accepted on the calibration episodes; {'; '.join(d['failed'])})")
    return "dropped after the refit over all episodes: " + "; ".join(parts)
