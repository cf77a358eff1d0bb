"""Rigid proxies of the measured hand: one collider shape per link, fitted to its particles.

A measurement has the hand's surface particles per frame (`hand/particles`, from FK of the measured
joints) and the link of each particle (`hand/link_ids`), not the hand's meshes. Each link is
replaced by a box or a capsule in its principal frame at frame 0 (PCA of the link's particles;
the shape whose surface the particles lie closer to), and moved rigidly with the link: the pose at frame
t is the least-squares rigid transform (Kabsch) of the link's particles from frame 0 to frame t.
Surface samples of a box or a capsule recover it exactly (extents are the samples' ranges); for a
real hand's curved links the proxy is an approximation, and its error shows up as residual near the
hand that no effect explains.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.core.errors import SchemaError
from crosshand.core.frames import matrix_to_quat


@dataclass
class LinkProxy:
    name: str
    kind: str                    # "box" | "capsule"
    half_extents: tuple[float, float, float]  # box [m]
    radius: float                # capsule [m]
    half_length: float           # capsule [m] (local z)
    centre0: np.ndarray          # [3] world position at frame 0 [m]
    rotation0: np.ndarray        # [3, 3] local -> world at frame 0
    reference: np.ndarray | None = None  # [n, 3] the link's particles it was fitted to (frame 0 of
                                         # the episode it was fitted on): every episode's poses are
                                         # the rigid transforms from these (link_poses)


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising sum |R a_i + t - b_i|^2 (a, b: [n, 3]); a proper rotation (det +1)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, cb - R @ ca


def proxy_sdf(pr: LinkProxy, points: np.ndarray) -> np.ndarray:
    """Signed distance of world points [n, 3] to a proxy at its frame-0 pose."""
    local = (points - pr.centre0) @ pr.rotation0
    if pr.kind == "capsule":
        z = np.clip(local[:, 2], -pr.half_length, pr.half_length)
        return np.linalg.norm(local - np.column_stack([np.zeros_like(z), np.zeros_like(z), z]), axis=1) - pr.radius
    q = np.abs(local) - np.asarray(pr.half_extents)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def fit_link(name: str, points: np.ndarray) -> LinkProxy:
    """A box or capsule around one link's frame-0 particles [n, 3]: both are fitted, the one whose
    surface the particles lie closer to (mean |signed distance|) is kept."""
    best = min(_fit_both(name, points), key=lambda pr: float(np.mean(np.abs(proxy_sdf(pr, points)))))
    best.reference = np.array(points, np.float64)
    return best


def _fit_both(name: str, points: np.ndarray) -> list[LinkProxy]:
    if len(points) < 4:
        raise SchemaError(f"hand link {name!r}: {len(points)} particles; a proxy needs at least 4")
    c = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - c, full_matrices=False)
    R = Vt.T  # columns: principal axes, largest first
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1.0
    local = (points - c) @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    half = 0.5 * (hi - lo)
    out = [LinkProxy(name, "box", tuple(float(max(h, 1e-4)) for h in half), 0.0, 0.0, c + R @ (0.5 * (lo + hi)), R)]
    if half[0] > half[1]:
        # long axis first -> local z of the capsule: columns (a1, a2, a0); across the axis the
        # centre is the mean (a ring's extents depend on its sampling, its mean does not), along
        # it the middle of the extent; the radius is the largest distance from the axis
        Rc = np.stack([R[:, 1], R[:, 2], R[:, 0]], axis=1)
        if np.linalg.det(Rc) < 0:
            Rc[:, 0] *= -1.0
        c = c + R[:, 0] * 0.5 * (lo[0] + hi[0])
        radius = float(np.max(np.linalg.norm(local[:, 1:], axis=1)))
        out.append(LinkProxy(name, "capsule", (0.0, 0.0, 0.0), radius, float(max(half[0] - radius, 1e-4)), c, Rc))
    return out


def fit_hand(particles0: np.ndarray, link_ids: np.ndarray, link_names: list[str]) -> list[LinkProxy]:
    """One proxy per link that has particles (frame-0 hand particles [Ne, 3])."""
    out = []
    for k, name in enumerate(link_names):
        sel = link_ids == k
        if sel.sum() >= 4:
            out.append(fit_link(name, particles0[sel]))
    if not out:
        raise SchemaError("hand: no link has 4 or more particles; nothing to replay")
    return out


def link_poses(proxies: list[LinkProxy], particles: np.ndarray, link_ids: np.ndarray,
               link_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame and proxy: positions [T, S, 3] and quaternions wxyz [T, S, 4]: the rigid transform
    (Kabsch) from the particles the proxy was fitted to (its `reference`) to the link's particles
    at frame t, applied to the proxy's frame-0 pose.

    The reference, not this episode's own frame 0: the proxies of a replay are fitted once, on its
    first episode, and an episode whose hand starts elsewhere must have its proxies start there
    too. Until session 12 the transform was taken from each episode's own frame 0, which put every
    episode's hand where the first episode's hand began (moved by its own motion): in the
    benchmark, whose first episode is a press over the dough's middle, every pinch, push-slide and
    lift-and-release came down onto the dough from above (a lift-and-release world pressed the
    dough's centroid from 8.2 to 1.8 mm; alone in its replay it stayed at 8.2)."""
    T = len(particles)
    pos = np.zeros((T, len(proxies), 3))
    quat = np.zeros((T, len(proxies), 4))
    for s, pr in enumerate(proxies):
        sel = link_ids == link_names.index(pr.name)
        p0 = (particles[0, sel] if pr.reference is None else pr.reference).astype(np.float64)
        if len(p0) != int(sel.sum()):
            raise SchemaError(f"hand link {pr.name!r}: {int(sel.sum())} particles in this episode, {len(p0)} in the "
                              f"episode its proxy was fitted on: the episodes must share the hand's particle set")
        for t in range(T):
            R, tr = kabsch(p0, particles[t, sel].astype(np.float64))
            pos[t, s] = R @ pr.centre0 + tr
            quat[t, s] = matrix_to_quat(R @ pr.rotation0)
    return pos, quat


def shape_specs(proxies: list[LinkProxy], mu: float) -> list:
    """Collider ShapeSpecs of the proxies (at their frame-0 poses)."""
    from crosshand.sim.effects.colliders.shapes import ShapeSpec

    specs = []
    for pr in proxies:
        q = tuple(float(x) for x in matrix_to_quat(pr.rotation0))
        common = dict(name=pr.name, mu=float(mu), position=tuple(float(x) for x in pr.centre0), quaternion=q)
        if pr.kind == "capsule":
            specs.append(ShapeSpec(kind="capsule", radius=pr.radius, half_length=pr.half_length, **common))
        else:
            specs.append(ShapeSpec(kind="box", half_extents=pr.half_extents, **common))
    return specs


def proxy_surface_points(pr: LinkProxy, spacing: float) -> np.ndarray:
    """Points on a proxy's surface in its local frame (for writing hand particles of synthetic data)."""
    if pr.kind == "box":
        h = np.asarray(pr.half_extents)
        axes = [np.linspace(-h[d], h[d], max(2, int(np.ceil(2 * h[d] / spacing)) + 1)) for d in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        on = np.any(np.isclose(np.abs(g), h, rtol=0, atol=1e-9), axis=1)
        return g[on]
    n_ring = max(6, int(np.ceil(2 * np.pi * pr.radius / spacing)))
    zs = np.linspace(-pr.half_length, pr.half_length, max(2, int(np.ceil(2 * pr.half_length / spacing)) + 1))
    ang = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    ring = np.stack([pr.radius * np.cos(ang), pr.radius * np.sin(ang)], -1)
    side = np.concatenate([np.column_stack([ring, np.full(n_ring, z)]) for z in zs])
    caps = np.array([[0.0, 0.0, pr.half_length + pr.radius], [0.0, 0.0, -pr.half_length - pr.radius]])
    return np.concatenate([side, caps])


