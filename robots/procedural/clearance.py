"""Fast, conservative clearances between a spec's capsules and its palm (no meshes needed).

The procedural generator rejects hands whose fingers touch each other or the palm at rest (and
whose first segments or thumb would enter the palm over their base joint range); building meshes
for every candidate would be slow, so each segment is treated as a round capsule of its larger
semi-axis (breadth/2 >= depth/2, so the true elliptical capsule lies inside it) and the palm as
the set of points within `radius` of the convex polygon of its sphere centres (all at x = 0).
Distances are sampled along the capsule axes; the sampling error is bounded by the sample step,
which `clearance_ok` adds to the margin.
"""
from __future__ import annotations

import math

import numpy as np

from crosshand.robots.procedural.spec import FingerSpec, HandSpec
from crosshand.robots.urdf_writer import rpy_to_matrix

SAMPLES = 40


def _rot(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def finger_capsules(f: FingerSpec, q: dict[str, float] | None = None) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Per segment (p0, p1, r0, r1) in the hand frame: the capsule axis ends and radii at them."""
    q = q or {}
    R = rpy_to_matrix(f.base_rpy)
    p = np.asarray(f.base_xyz, float)
    out = []
    for k, s in enumerate(f.segments):
        for j in s.joints:
            R = R @ _rot(j.axis, q.get(j.name, 0.0))
        r0 = s.breadth / 2
        r1 = r0 * s.taper
        last = k == len(f.segments) - 1
        end = p + R[:, 2] * (s.length - (r1 if last else 0.0))
        out.append((p.copy(), end, r0, r1))
        p = p + R[:, 2] * s.length
    return out


def _samples(cap) -> tuple[np.ndarray, np.ndarray]:
    p0, p1, r0, r1 = cap
    t = np.linspace(0.0, 1.0, SAMPLES)[:, None]
    return p0 + t * (p1 - p0), (r0 + t[:, 0] * (r1 - r0))


def _step(cap) -> float:
    return float(np.linalg.norm(cap[1] - cap[0])) / (SAMPLES - 1)


def palm_polygon(spec: HandSpec) -> np.ndarray:
    """Counter-clockwise (y, z) vertices of the convex hull of the palm sphere centres."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(spec.palm.points, float)[:, 1:]
    return pts[ConvexHull(pts).vertices]


def palm_distance(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """[N] distance from 3D points to the planar convex polygon `poly` (y, z) at x = 0."""
    yz = pts[:, 1:]
    a = poly
    b = np.roll(poly, -1, axis=0)
    e = b - a                                                     # [E,2] edges
    rel = yz[:, None, :] - a[None]                                # [N,E,2]
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    inside = np.all(cross >= 0, axis=1)                          # ccw polygon: left of every edge
    t = np.clip(np.einsum("nek,ek->ne", rel, e) / np.einsum("ek,ek->e", e, e)[None], 0, 1)
    d_edge = np.linalg.norm(rel - t[..., None] * e[None], axis=-1).min(axis=1)
    d2 = np.where(inside, 0.0, d_edge)
    return np.sqrt(pts[:, 0] ** 2 + d2 ** 2)


def capsule_palm_clearance(spec: HandSpec, poly: np.ndarray, cap) -> float:
    x, r = _samples(cap)
    return float((palm_distance(poly, x) - spec.palm.radius - r).min()) - _step(cap)


def capsule_capsule_clearance(a, b) -> float:
    xa, ra = _samples(a)
    xb, rb = _samples(b)
    d = np.linalg.norm(xa[:, None] - xb[None], axis=-1) - ra[:, None] - rb[None]
    return float(d.min()) - _step(a) - _step(b)


def clearance_problems(spec: HandSpec, margin: float = 0.001) -> list[str]:
    """What touches: finger-finger and finger-palm at rest, and the palm over base joint ranges."""
    poly = palm_polygon(spec)
    problems = []
    rest = {f.name: finger_capsules(f) for f in spec.fingers}
    names = [f.name for f in spec.fingers]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for ca in rest[a]:
                for cb in rest[b]:
                    if capsule_capsule_clearance(ca, cb) < margin:
                        problems.append(f"{a} touches {b} at rest")
                        break
                else:
                    continue
                break
    for f in spec.fingers:
        caps = rest[f.name]
        if any(capsule_capsule_clearance(caps[i], caps[k]) < margin
               for i in range(len(caps)) for k in range(i + 2, len(caps))):
            problems.append(f"{f.name}: non-adjacent segments touch at rest")
        if any(capsule_palm_clearance(spec, poly, c) < margin for c in rest[f.name]):
            problems.append(f"{f.name} touches the palm at rest")
            continue
        # Over the corners of the base (MCP/CMC) joint range, the whole finger for a thumb (it
        # sweeps over the palm), the first segment for the others (its distal segments may curl
        # into the palm, which is a grasp, not an overlap).
        base = f.segments[0].joints
        corners = [{}]
        for j in base:
            corners = [dict(c, **{j.name: v}) for c in corners for v in (j.lower, j.upper)]
        for c in corners:
            caps = finger_capsules(f, c)
            caps = caps if f.is_thumb else caps[:1]
            if any(capsule_palm_clearance(spec, poly, cap) < margin for cap in caps):
                problems.append(f"{f.name} enters the palm at base joints {c}")
                break
    return problems
