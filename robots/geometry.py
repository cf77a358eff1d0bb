"""Link geometry as triangle meshes in the link frame (trimesh), and inside-tests per piece.

URDF primitives become meshes: box (extents = size), sphere (icosphere), cylinder and capsule
along the geometry frame's z axis, centred (URDF convention; `length` is the cylinder part).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from crosshand.core.errors import AssetError

from crosshand.robots.urdf import Geometry, UrdfLink


@functools.lru_cache(maxsize=256)
def _load_mesh_file(path: str):
    import trimesh

    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise AssetError(f"mesh file {path}: cannot be read: {e}") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise AssetError(f"mesh file {path}: no triangles")
    return m


def mesh_file_vertices_faces(path: Path) -> tuple[np.ndarray, np.ndarray]:
    m = _load_mesh_file(str(path))
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def geometry_mesh_local(g: Geometry):
    """The piece in its own geometry frame (scale applied, origin not)."""
    import trimesh

    if g.kind == "box":
        return trimesh.creation.box(extents=g.size)
    if g.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=float(g.size[0]))
    if g.kind == "cylinder":
        return trimesh.creation.cylinder(radius=float(g.size[0]), height=float(g.size[1]), sections=32)
    if g.kind == "capsule":
        return trimesh.creation.capsule(height=float(g.size[1]), radius=float(g.size[0]), count=[16, 16])
    if g.kind == "mesh":
        v, f = mesh_file_vertices_faces(g.mesh_path)
        return trimesh.Trimesh(v * g.scale, f, process=False)
    raise AssetError(f"unsupported geometry kind {g.kind!r}")


def geometry_mesh(g: Geometry):
    """The piece in the link frame."""
    m = geometry_mesh_local(g)
    m.apply_transform(g.origin)
    return m


def link_geometries(link: UrdfLink, which: str) -> list[Geometry]:
    if which == "collision":
        return link.collisions
    if which == "visual":
        return link.visuals
    raise ValueError(f"geometry must be 'collision' or 'visual', got {which!r}")


def inside_piece(g: Geometry, pts_link: np.ndarray, mesh=None, margin: float = 1e-6) -> np.ndarray:
    """Which link-frame points [N,3] lie strictly inside piece g (mesh pieces: only if watertight)."""
    inv = np.linalg.inv(g.origin)
    p = pts_link @ inv[:3, :3].T + inv[:3, 3]
    if g.kind == "box":
        return np.all(np.abs(p) < g.size / 2 - margin, axis=1)
    if g.kind == "sphere":
        return np.linalg.norm(p, axis=1) < g.size[0] - margin
    if g.kind == "cylinder":
        return (np.linalg.norm(p[:, :2], axis=1) < g.size[0] - margin) & (np.abs(p[:, 2]) < g.size[1] / 2 - margin)
    if g.kind == "capsule":
        z = np.clip(p[:, 2], -g.size[1] / 2, g.size[1] / 2)
        return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) < g.size[0] - margin
    m = mesh if mesh is not None else geometry_mesh(g)
    lo, hi = m.bounds
    inside = np.zeros(len(pts_link), dtype=bool)
    near = np.all((pts_link > lo) & (pts_link < hi), axis=1)
    if near.any():
        inside[near] = winding_number(np.asarray(m.vertices), np.asarray(m.faces), pts_link[near]) > 0.5
    return inside


def winding_number(v: np.ndarray, f: np.ndarray, pts: np.ndarray, chunk_elems: int = 2_000_000) -> np.ndarray:
    """Generalised winding number (Jacobson et al. 2013): sum of the signed solid angles of the
    triangles seen from each point, / 4 pi. ~1 inside a closed mesh, ~0 outside, and degrades
    gracefully for meshes with small holes (decimated assets), unlike ray parity tests."""
    out = np.empty(len(pts))
    A, B, C = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    step = max(1, chunk_elems // max(1, len(f)))
    for s in range(0, len(pts), step):
        p = pts[s:s + step, None, :]
        a, b, c = A[None] - p, B[None] - p, C[None] - p  # [n, F, 3]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc + np.einsum("nfi,nfi->nf", b, c) * la
               + np.einsum("nfi,nfi->nf", c, a) * lb)
        out[s:s + step] = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return out


def geometry_content_key(g: Geometry) -> bytes:
    """Bytes that change whenever the piece's shape or placement changes (for cache keys)."""
    import hashlib

    h = hashlib.sha256()
    h.update(g.kind.encode())
    h.update(np.round(g.origin, 12).tobytes())
    h.update(np.round(np.asarray(g.size, float), 12).tobytes())
    h.update(np.round(np.asarray(g.scale, float), 12).tobytes())
    if g.kind == "mesh":
        v, f = mesh_file_vertices_faces(g.mesh_path)
        h.update(v.tobytes())
        h.update(f.tobytes())
    return h.digest()
