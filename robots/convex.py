"""Convex collision shapes of hand links: URDF primitives kept as they are, meshes split into
convex parts with CoACD (approximate convex decomposition), cached by mesh content.

PhysX (SAPIEN) collides convex shapes only, and the simulator's link colliders want convex pieces
too (cheap signed distances). CoACD takes seconds to minutes per mesh on a CPU, so the parts are
cached under cache_dir()/convex/<sha256>.npz (npz, never pickle), keyed by the mesh's vertex and
face bytes, the scale, the CoACD parameters and coacd's version. `method="hull"` (one convex hull
per mesh, instant) is there for tests and quick looks; contact is then coarser on concave links.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from crosshand.core.paths import cache_dir

from crosshand.robots.geometry import mesh_file_vertices_faces
from crosshand.robots.urdf import Geometry, UrdfLink

CONVEX_CACHE_VERSION = 1
# Tuned for ~3000-triangle hand meshes on a CPU: a coarser search than CoACD's defaults
# (resolution 2000, 150 MCTS iterations). Measured on the XHand palm (3000 triangles, not
# watertight), 2 shared cores: 8 parts in 194 s with manifold preprocessing, 70 s without; the
# defaults take > 270 s. Watertight meshes skip the preprocessing (they are manifold already).
# 64-vertex hulls stay well inside PhysX's 255-vertex convex limit.
DEFAULT_COACD_PARAMS = dict(threshold=0.08, max_convex_hull=8, preprocess_mode="auto",
                            preprocess_resolution=20, resolution=500, mcts_nodes=10,
                            mcts_iterations=30, mcts_max_depth=2, decimate=True, max_ch_vertex=64, seed=0)


@dataclass
class ConvexPart:
    vertices: np.ndarray  # [V, 3] float64, in the shape's frame
    faces: np.ndarray  # [F, 3] int64


@dataclass
class CollisionShape:
    kind: str  # box | sphere | cylinder | capsule | convex
    pose: np.ndarray  # [4, 4] shape frame in the link frame (cylinder/capsule axis: shape z)
    size: np.ndarray = field(default_factory=lambda: np.zeros(0))  # box: full extents; sphere: [r]; cyl/capsule: [r, length]
    part: Optional[ConvexPart] = None  # convex only (scale already applied)


def _coacd_version() -> str:
    try:
        from importlib.metadata import version

        return version("coacd")
    except Exception:
        return "unknown"


def convex_cache_key(vertices: np.ndarray, faces: np.ndarray, params: dict) -> str:
    h = hashlib.sha256()
    h.update(f"v{CONVEX_CACHE_VERSION}|coacd {_coacd_version()}|".encode())
    h.update(json.dumps(params, sort_keys=True).encode())
    h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def _save_parts(path, parts: list[ConvexPart]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npz")
    np.savez(tmp, vertices=np.concatenate([p.vertices for p in parts]),
             faces=np.concatenate([p.faces for p in parts]),
             vertex_counts=np.array([len(p.vertices) for p in parts]),
             face_counts=np.array([len(p.faces) for p in parts]))
    os.replace(tmp, path)


def _load_parts(path) -> list[ConvexPart]:
    with np.load(path, allow_pickle=False) as z:
        v, f = z["vertices"], z["faces"]
        vs, fs = np.cumsum(z["vertex_counts"])[:-1], np.cumsum(z["face_counts"])[:-1]
        return [ConvexPart(a, b) for a, b in zip(np.split(v, vs), np.split(f, fs))]


def convex_decomposition(vertices: np.ndarray, faces: np.ndarray, params: Optional[dict] = None,
                         use_cache: bool = True, name: str = "") -> list[ConvexPart]:
    """CoACD parts of a triangle mesh (same frame and units as the input), cached by content."""
    params = dict(DEFAULT_COACD_PARAMS, **(params or {}))
    path = cache_dir() / "convex" / f"{convex_cache_key(vertices, faces, params)}.npz"
    if use_cache and path.is_file():
        return _load_parts(path)
    import sys

    import coacd

    # the first use of a hand decomposes each of its link meshes (seconds to minutes each): say so,
    # one line per mesh as it starts, so a long first build does not look hung
    print(f"crosshand: CoACD convex decomposition of a {len(faces)}-face mesh{f' ({name})' if name else ''} "
          f"(first use; cached in {path.parent})", file=sys.stderr, flush=True)
    coacd.set_log_level("error")
    raw = coacd.run_coacd(coacd.Mesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)), **params)
    parts = [ConvexPart(np.asarray(v, np.float64), np.asarray(f, np.int64)) for v, f in raw]
    if use_cache:
        _save_parts(path, parts)
    return parts


def convex_hull(vertices: np.ndarray) -> ConvexPart:
    import trimesh

    h = trimesh.convex.convex_hull(np.asarray(vertices, np.float64))
    return ConvexPart(np.asarray(h.vertices), np.asarray(h.faces, dtype=np.int64))


def _is_convex(v: np.ndarray, f: np.ndarray) -> bool:
    import trimesh

    m = trimesh.Trimesh(v, f, process=False)
    return bool(m.is_watertight and m.is_convex)


def geometry_convex_parts(g: Geometry, method: str = "coacd", params: Optional[dict] = None) -> list[ConvexPart]:
    v, f = mesh_file_vertices_faces(g.mesh_path)
    v = v * g.scale
    if method == "hull" or _is_convex(v, f):  # a convex mesh is its own decomposition
        return [convex_hull(v)]
    if method == "coacd":
        import trimesh

        auto = {"preprocess_mode": "off"} if trimesh.Trimesh(v, f, process=False).is_watertight else {}
        return convex_decomposition(v, f, dict(auto, **(params or {})), name=Path(g.mesh_path).name)
    raise ValueError(f"convex method must be 'coacd' or 'hull', got {method!r}")


def link_collision_shapes(link: UrdfLink, method: str = "coacd", params: Optional[dict] = None) -> list[CollisionShape]:
    """A link's collision geometry as convex shapes in the link frame."""
    shapes = []
    for g in link.collisions:
        if g.kind == "mesh":
            shapes += [CollisionShape("convex", g.origin, part=p) for p in geometry_convex_parts(g, method, params)]
        else:
            shapes.append(CollisionShape(g.kind, g.origin, np.asarray(g.size, float)))
    return shapes
