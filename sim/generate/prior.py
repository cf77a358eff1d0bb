"""Draw parameters from a prior (domain.prior), once per episode.

Each key gets its own random stream, seeded by (episode seed, key), so adding or removing one
prior entry leaves the draws of the others unchanged.
"""
from __future__ import annotations

import math
import zlib
from typing import Any, Mapping

import numpy as np

from crosshand.sim.generate.config import PriorSpec
from crosshand.sim.generate.seeds import STREAM_PRIOR

DOWN = (0.0, 0.0, -1.0)


def _tilted(nominal: np.ndarray, max_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector uniform over the spherical cap of half-angle max_deg around `nominal`."""
    n = nominal / np.linalg.norm(nominal)
    cos_t = rng.uniform(math.cos(math.radians(max_deg)), 1.0)
    phi = rng.uniform(0.0, 2.0 * math.pi)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(n, helper)
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    return cos_t * n + sin_t * (math.cos(phi) * a + math.sin(phi) * b)


def draw_one(spec: PriorSpec, rng: np.random.Generator) -> Any:
    """One value: a float, or a list of floats (fixed vectors, tilt directions)."""
    d = spec.dist
    if d == "fixed":
        return [float(x) for x in spec.vector] if spec.vector is not None else float(spec.value)
    if d == "uniform":
        return float(rng.uniform(spec.low, spec.high))
    if d == "loguniform":
        return float(math.exp(rng.uniform(math.log(spec.low), math.log(spec.high))))
    if d == "normal":
        x = float(rng.normal(spec.mean, spec.std))
        lo = -math.inf if spec.low is None else spec.low
        hi = math.inf if spec.high is None else spec.high
        return float(min(max(x, lo), hi))
    if d == "tilt":
        nominal = np.asarray(spec.vector if spec.vector is not None else DOWN, dtype=np.float64)
        return [float(x) for x in _tilted(nominal, float(spec.max_deg), rng)]
    raise ValueError(f"unknown distribution {d!r}")


def draw(prior: Mapping[str, PriorSpec], seed: int) -> dict[str, Any]:
    """key -> drawn value for one episode (keys in sorted order; one stream per key)."""
    out = {}
    for key in sorted(prior):
        rng = np.random.default_rng([int(seed), STREAM_PRIOR, zlib.crc32(key.encode())])
        out[key] = draw_one(prior[key], rng)
    return out
