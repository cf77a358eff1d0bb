"""Particle initialisation: box / sphere / cylinder volumes on a (jittered) lattice, or a point set,
and the assembly of per-scene particle sets into a padded MPMState.

A lattice of spacing s gives each particle the rest volume s^3 (the volume it represents); the
usual choice is s = dx / 2 (8 particles per cell).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.sim.mpm.state import MPMState


@dataclass
class ParticleSet:
    """Particles of one body in one scene."""

    x: np.ndarray                  # [n, 3] positions [m]
    vol: np.ndarray                # [n] rest volumes [m^3]
    material: str                  # material instance name
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)   # initial velocity [m/s]
    param: Optional[Any] = None    # [n] (or one value) per-particle material parameter; None: the material's


def _lattice(lo: np.ndarray, hi: np.ndarray, spacing: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """Cell-centred lattice points of spacing s in [lo, hi], each moved by up to jitter * s / 2."""
    if spacing <= 0:
        raise ConfigError(f"particle spacing must be > 0 [m], got {spacing}")
    counts = np.maximum(np.round((hi - lo) / spacing).astype(int), 1)
    axes = [lo[d] + (np.arange(counts[d]) + 0.5) * (hi[d] - lo[d]) / counts[d] for d in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if jitter > 0:
        pts = pts + rng.uniform(-0.5, 0.5, pts.shape) * jitter * spacing
    return pts


def sample_box(center: Sequence[float], size: Sequence[float], spacing: float, jitter: float = 0.0,
               rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Box of extents `size` [m] centred at `center`: (x [n, 3], vol [n]); vol sums to the box volume."""
    rng = rng or np.random.default_rng(0)
    c, s = np.asarray(center, float), np.asarray(size, float)
    if np.any(s <= 0):
        raise ConfigError(f"box size must be positive [m], got {list(s)}")
    pts = _lattice(c - s / 2, c + s / 2, spacing, jitter, rng)
    return pts, np.full(len(pts), np.prod(s) / len(pts))


def sample_sphere(center: Sequence[float], radius: float, spacing: float, jitter: float = 0.0,
                  rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    rng = rng or np.random.default_rng(0)
    if radius <= 0:
        raise ConfigError(f"sphere radius must be > 0 [m], got {radius}")
    c = np.asarray(center, float)
    pts = _lattice(c - radius, c + radius, spacing, jitter, rng)
    pts = pts[np.linalg.norm(pts - c, axis=1) <= radius]
    return pts, np.full(len(pts), (4.0 / 3.0) * np.pi * radius ** 3 / max(len(pts), 1))


def sample_cylinder(center: Sequence[float], radius: float, height: float, spacing: float, axis: str = "z",
                    jitter: float = 0.0, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    rng = rng or np.random.default_rng(0)
    if axis not in ("x", "y", "z"):
        raise ConfigError(f"cylinder axis must be x, y or z, got {axis!r}")
    if radius <= 0 or height <= 0:
        raise ConfigError(f"cylinder radius and height must be > 0 [m], got {radius}, {height}")
    a = "xyz".index(axis)
    c = np.asarray(center, float)
    half = np.full(3, radius)
    half[a] = height / 2
    pts = _lattice(c - half, c + half, spacing, jitter, rng)
    radial = np.delete(pts - c, a, axis=1)
    pts = pts[np.linalg.norm(radial, axis=1) <= radius]
    return pts, np.full(len(pts), np.pi * radius ** 2 * height / max(len(pts), 1))


def from_points(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """A given point set [n, 3], each point representing a volume spacing^3."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ConfigError(f"a point set must be [n, 3], got {pts.shape}")
    return pts, np.full(len(pts), float(spacing) ** 3)


def assemble_state(scenes: Sequence[Sequence[ParticleSet]], materials: Mapping[str, Any] | Sequence[str],
                   initial_jp: Mapping[str, float] | None = None, n_particles: int | None = None) -> MPMState:
    """Pad per-scene particle sets into one MPMState [B, N]; N defaults to the largest scene.

    materials: the scene's materials {name: Material} in solver order: each particle's rest values
    come from its material (`Material.particle_init(x0)`: Jp at rest, the per-particle parameter;
    a ParticleSet's own `param` takes precedence). A plain list of names needs `initial_jp`
    {name: Jp at rest} for every material used (a missing one is an error, not a silent 1)."""
    if isinstance(materials, Mapping):
        material_names = list(materials)
        mats: Mapping[str, Any] = materials
    else:
        material_names = list(materials)
        mats = {}
    initial_jp = dict(initial_jp or {})
    counts = [sum(len(s.x) for s in bodies) for bodies in scenes]
    N = n_particles if n_particles is not None else max(max(counts, default=1), 1)
    if max(counts, default=0) > N:
        raise ConfigError(f"a scene holds {max(counts)} particles, more than n_particles = {N}")
    B = len(scenes)
    x = np.zeros((B, N, 3))
    v = np.zeros((B, N, 3))
    F = np.broadcast_to(np.eye(3), (B, N, 3, 3)).copy()
    Jp = np.ones((B, N))
    param = np.zeros((B, N))
    mat = np.zeros((B, N), np.int32)
    vol = np.zeros((B, N))
    active = np.zeros((B, N), bool)
    for b, bodies in enumerate(scenes):
        i = 0
        for s in bodies:
            if s.material not in material_names:
                raise ConfigError(f"body material {s.material!r} is not a scene material; materials: "
                                  f"{', '.join(material_names)}")
            n = len(s.x)
            x[b, i:i + n] = s.x
            v[b, i:i + n] = s.velocity
            vol[b, i:i + n] = s.vol
            mat[b, i:i + n] = list(material_names).index(s.material)
            if s.material in mats:
                jp_rest, param_rest = mats[s.material].particle_init(np.asarray(s.x, np.float64))
                Jp[b, i:i + n] = jp_rest
                param[b, i:i + n] = param_rest
            elif s.material in initial_jp:
                Jp[b, i:i + n] = initial_jp[s.material]
            else:
                raise ConfigError(f"the rest value of Jp for material {s.material!r} is unknown: pass the "
                                  f"materials as {{name: Material}} (or initial_jp for every material)")
            if s.param is not None:
                param[b, i:i + n] = np.broadcast_to(np.asarray(s.param, np.float64), (n,))
            active[b, i:i + n] = True
            i += n
    return MPMState(x=x, v=v, C=np.zeros((B, N, 3, 3)), F=F, Jp=Jp, material=mat, vol=vol, active=active,
                    x0=x.copy(), particle_param=param)
