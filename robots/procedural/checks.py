"""Geometric checks of generated hands: link poses of a UrdfModel and overlaps between link meshes.

Used by the generators (a procedural hand whose fingers collide at rest is re-drawn) and by the
tests. The FK here is a plain NumPy walk over the model (URDF semantics, mimic joints followed);
the project's batched FK lives in the core (pytorch-kinematics) and the tests compare the two.
"""
from __future__ import annotations

import numpy as np

from crosshand.robots.urdf_writer import UrdfModel, rpy_to_matrix


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def link_poses(model: UrdfModel, q: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """Link name -> [4,4] pose in the root frame for joint values `q` (missing: 0; mimics follow)."""
    q = dict(q or {})
    for j in model.joints:
        if j.mimic is not None:
            q[j.name] = j.mimic.multiplier * q.get(j.mimic.joint, 0.0) + j.mimic.offset
    poses = {model.root(): np.eye(4)}
    pending = list(model.joints)
    while pending:
        rest = []
        for j in pending:
            if j.parent not in poses:
                rest.append(j)
                continue
            T = np.eye(4)
            T[:3, :3] = rpy_to_matrix(j.rpy)
            T[:3, 3] = j.xyz
            M = np.eye(4)
            if j.type in ("revolute", "continuous"):
                M[:3, :3] = _axis_angle(j.axis, q.get(j.name, 0.0))
            elif j.type == "prismatic":
                M[:3, 3] = np.asarray(j.axis, float) * q.get(j.name, 0.0)
            poses[j.child] = poses[j.parent] @ T @ M
        if len(rest) == len(pending):
            raise ValueError("joint tree is disconnected")
        pending = rest
    return poses


def mesh_overlaps(meshes: dict[str, object], poses: dict[str, np.ndarray], allowed: set[frozenset],
                  margin: float = 0.0) -> list[tuple[str, str, int]]:
    """Pairs of convex link meshes that interpenetrate (by more than `margin` m), except `allowed`.

    A pair overlaps when a vertex of one lies inside the other; for convex meshes that misses only
    edge-edge crossings without any vertex inside, which the dense capsule tessellation makes rare.
    Returns (link_a, link_b, number of vertices inside).
    """
    from crosshand.robots.procedural.geometry import convex_contains

    names = sorted(meshes)
    world = {}
    for n in names:
        T = poses[n]
        world[n] = np.asarray(meshes[n].vertices) @ T[:3, :3].T + T[:3, 3]
    boxes = {n: (world[n].min(0), world[n].max(0)) for n in names}
    hits = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if frozenset((a, b)) in allowed:
                continue
            (alo, ahi), (blo, bhi) = boxes[a], boxes[b]
            if np.any(alo > bhi) or np.any(blo > ahi):
                continue
            count = 0
            for x, y in ((a, b), (b, a)):
                T = poses[y]
                local = (world[x] - T[:3, 3]) @ T[:3, :3]   # x's vertices in y's link frame
                count += int(convex_contains(meshes[y], local, margin).sum())
            if count:
                hits.append((a, b, count))
    return hits
