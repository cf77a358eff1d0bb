"""Residual vectors of many parameter sets in batched replays (the fitting's objective).

The residual of a parameter set on an episode set is one vector: per measured point of every
frame after the first, its signed distance to the predicted surface divided by the noise floor,
through the Huber transform (threshold 3 floors). The measured points are fixed, so vectors of
different parameter sets line up entry by entry (what a finite-difference Jacobian needs).
Measurement parameters (`observe.*`) are applied to the prediction, so sets that differ only in
them share one simulation.
"""
from __future__ import annotations

import json
from typing import Any, Sequence

import numpy as np

from crosshand.diagnose import residuals as rs
from crosshand.diagnose.replay import (MEASUREMENT_PREFIX, POINT_CORRECTIONS, Job, Replay, apply_measurement,
                                       corrected_points)


def _sim_key(params: dict[str, Any]) -> str:
    # point corrections change the filled initial state, so they are part of the simulation
    sim = {k: v for k, v in params.items() if not k.startswith(MEASUREMENT_PREFIX) or k in POINT_CORRECTIONS}
    return json.dumps({k: np.asarray(v, float).round(12).tolist() for k, v in sorted(sim.items())})


class Evaluator:
    def __init__(self, replay: Replay, sigma: float, dt: float | None = None):
        self.replay = replay
        self.sigma = float(sigma)
        self.dt = dt
        self.runs = 0            # batched solves so far
        self.scene_frames = 0    # scenes x frames simulated so far

    def per_frame(self, param_sets: Sequence[dict[str, Any]], episodes: Sequence[int]
                  ) -> list[list[list[np.ndarray]]]:
        """Raw signed distances [m]: [set][episode][frame] -> [M_t] (frame 0 included)."""
        return self.per_frame_pairs([(p, episodes) for p in param_sets])

    def per_frame_pairs(self, pairs: Sequence[tuple[dict[str, Any], Sequence[int]]]
                        ) -> list[list[list[np.ndarray]]]:
        """per_frame for (parameter set, its own episodes) pairs, all in one batched run: fits of
        different episode sets side by side (the bootstrap's replicas). A simulation shared by
        several pairs (the same set on the same episode) runs once."""
        rp = self.replay
        keys = [_sim_key(p) for p, _ in pairs]
        jobs: dict[tuple[str, int], Job] = {}
        for (p, eps), k in zip(pairs, keys):
            for e in eps:
                if (k, e) not in jobs:
                    jobs[(k, e)] = Job(e, 0, rp.measurements[e].n_frames, p)
        order = list(jobs)
        preds = rp.run([jobs[k] for k in order], self.dt)
        self.runs += -(-len(order) // rp.model.scenes)
        self.scene_frames += sum(j.n_frames for j in jobs.values())
        by_job = dict(zip(order, preds))
        sp, off = rp.model.particle_spacing, rp.model.surface
        out = []
        for (p, eps), k in zip(pairs, keys):
            per_ep = []
            for e in eps:
                m = rp.measurements[e]
                pred = apply_measurement(by_job[(k, e)], p, m.dt)
                per_ep.append([rs.signed_distance(corrected_points(m, t, p), pred[t], sp, off)
                               for t in range(m.n_frames)])
            out.append(per_ep)
        return out

    def vectors_pairs(self, pairs: Sequence[tuple[dict[str, Any], Sequence[int]]]) -> list[np.ndarray]:
        return [self.vector(r) for r in self.per_frame_pairs(pairs)]

    def vectors(self, param_sets: Sequence[dict[str, Any]], episodes: Sequence[int]) -> list[np.ndarray]:
        raw = self.per_frame(param_sets, episodes)
        return [self.vector(r) for r in raw]

    def vector(self, per_episode: list[list[np.ndarray]]) -> np.ndarray:
        c = 3.0 * self.sigma
        return np.concatenate([rs.huber_residual(d, c) / self.sigma for ep in per_episode for d in ep[1:]])

    def episode_losses(self, per_episode: list[list[np.ndarray]]) -> np.ndarray:
        """Mean squared normalised residual per episode."""
        c = 3.0 * self.sigma
        return np.array([np.mean(np.concatenate([rs.huber_residual(d, c) / self.sigma for d in ep[1:]]) ** 2)
                         for ep in per_episode])
