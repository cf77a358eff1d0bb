"""Host-side (numpy) checks of a coupled scene: how deep material particles sit inside the link
colliders, the material's volume. Used by the tests and for diagnosis; not on the stepping path."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from crosshand.core.frames import quat_to_matrix

if TYPE_CHECKING:
    from crosshand.sim.effects.colliders import Colliders


def _sdf_analytic(kind: str, x: np.ndarray, spec) -> np.ndarray:
    """Signed distance [n] of local points x [n, 3] to an analytic shape (negative inside)."""
    if kind == "sphere":
        return np.linalg.norm(x, axis=1) - spec.radius
    if kind == "box":
        q = np.abs(x) - np.asarray(spec.half_extents)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if kind == "capsule":
        z = np.clip(x[:, 2], -spec.half_length, spec.half_length)
        return np.linalg.norm(x - np.stack([0 * z, 0 * z, z], 1), axis=1) - spec.radius
    if kind == "cylinder":
        d = np.stack([np.linalg.norm(x[:, :2], axis=1) - spec.radius, np.abs(x[:, 2]) - spec.half_length], 1)
        return np.minimum(d.max(axis=1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=1)
    if kind == "plane":
        return x[:, 2]
    raise ValueError(f"no numpy SDF for kind {kind!r}")


def collider_sdf(effect: "Colliders", b: int, points: np.ndarray) -> np.ndarray:
    """[S, n] signed distance of world points [n, 3] to every shape of scene b at its current pose
    (mesh shapes: the same baked grid the kernels sample; outside the baked box: +inf)."""
    pos, quat = effect.pose()
    R = quat_to_matrix(quat[b])  # [S, 3, 3]
    out = np.full((effect.n_shapes, len(points)), np.inf)
    bakes = iter(effect.bakes)
    for s, spec in enumerate(effect.shapes):
        local = (points - pos[b, s]) @ R[s]  # R^T (x - p), row form
        if spec.kind == "mesh":
            bk = next(bakes)
            inside = np.all((local >= bk.origin) & (local <= bk.upper), axis=1)
            if inside.any():
                out[s, inside] = bk.sample(local[inside])
        else:
            out[s] = _sdf_analytic(spec.kind, local, spec)
    return out


def max_penetration(effect: "Colliders", b: int, points: np.ndarray) -> float:
    """Deepest penetration [m] of any point into any shape of scene b (0 when none is inside)."""
    phi = collider_sdf(effect, b, points)
    return float(max(0.0, -phi.min())) if phi.size else 0.0


def material_volume(state, b: int) -> float:
    """Current volume [m^3] of scene b's material: sum of V0 det F over its active particles (for a
    plastic flow that conserves volume, det F of the elastic part is the whole volume change)."""
    act = state.active[b]
    return float(np.sum(state.vol[b][act] * np.linalg.det(state.F[b][act].astype(np.float64))))
