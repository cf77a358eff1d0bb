"""Hand perception: a sequence of hand meshes (any estimator's output: MANO vertices + faces per
frame, or one mesh file per frame) -> hand particles whose index i is the same point of the hand
in every frame.

The correspondences come from the mesh topology: the estimator's meshes share one face list
(MANO: 778 vertices, 1538 faces), so a point given by (face f, barycentric weights w) on the first
frame is the same skin point on every later frame. The particles are chosen once on the first
frame: many area-uniform samples, then farthest point sampling down to the count (evenly spread,
like the robot hands' particles), and carried by their (f, w) through the sequence:

    x_i(t) = sum_k w_ik V_t[F[f_i, k]]

    tracker = HandParticleTracker.from_first_frame(V0, F, count=600)
    X = tracker.particles(V_seq)          # [T, count, 3]
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from crosshand.core.errors import ConfigError
from crosshand.real.perception.surface import barycentric_points, farthest_points, sample_faces

OVERSAMPLE = 20  # candidate samples per particle before FPS: enough for FPS to spread them evenly


@dataclass
class HandParticleTracker:
    faces: np.ndarray        # [F, 3] int: the topology every frame must share
    n_vertices: int
    face: np.ndarray         # [count] face of each particle
    bary: np.ndarray         # [count, 3] its barycentric weights
    link_ids: np.ndarray     # [count] int32: segment of each particle (index into link_names)
    link_names: list[str]

    @classmethod
    def from_first_frame(cls, vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0,
                         vertex_labels: Optional[np.ndarray] = None,
                         label_names: Optional[Sequence[str]] = None) -> "HandParticleTracker":
        """Choose `count` particles on the first frame's mesh. vertex_labels [V] (optional, e.g. the
        argmax of MANO's skinning weights) name each particle's segment by the vertex of its face
        with the largest weight; without them every particle belongs to one segment "hand"."""
        V = _check_vertices(vertices, None)
        F = np.asarray(faces, dtype=np.int64)
        if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
            raise ConfigError(f"hand mesh faces must be [F, 3], got {F.shape}")
        if F.min() < 0 or F.max() >= len(V):
            raise ConfigError(f"hand mesh faces index vertices 0..{F.max()}, the mesh has {len(V)}")
        if count < 1:
            raise ConfigError(f"hand particle count must be >= 1, got {count}")
        rng = np.random.default_rng(seed)
        face, bary = sample_faces(V, F, OVERSAMPLE * count, rng)
        cand = barycentric_points(V, F, face, bary)
        keep = farthest_points(cand, count, start=int(rng.integers(len(cand))))
        face, bary = face[keep], bary[keep]
        if vertex_labels is None:
            link_ids, names = np.zeros(count, np.int32), ["hand"]
        else:
            labels = np.asarray(vertex_labels, dtype=np.int64)
            if labels.shape != (len(V),):
                raise ConfigError(f"vertex_labels must be [V={len(V)}], got {labels.shape}")
            names = list(label_names) if label_names is not None else [f"segment{i}" for i in range(labels.max() + 1)]
            if labels.min() < 0 or labels.max() >= len(names):
                raise ConfigError(f"vertex_labels go up to {labels.max()}, only {len(names)} label_names given")
            dominant = F[face, np.argmax(bary, axis=1)]
            link_ids = labels[dominant].astype(np.int32)
        return cls(F, len(V), face, bary, link_ids, names)

    @property
    def count(self) -> int:
        return len(self.face)

    def particles(self, vertices: np.ndarray, faces: Optional[np.ndarray] = None) -> np.ndarray:
        """Vertices [V, 3] or [T, V, 3] of later frames -> particles [count, 3] or [T, count, 3]
        (float64). Frames must share the first frame's topology (faces, if given, are checked)."""
        if faces is not None and not np.array_equal(np.asarray(faces), self.faces):
            raise ConfigError("hand mesh: this frame's faces differ from the first frame's; correspondences need "
                              "one topology for the whole sequence (an estimator's fixed template, e.g. MANO)")
        V = _check_vertices(vertices, self.n_vertices)
        return barycentric_points(V, self.faces, self.face, self.bary)


def _check_vertices(vertices: np.ndarray, n: Optional[int]) -> np.ndarray:
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim not in (2, 3) or V.shape[-1] != 3:
        raise ConfigError(f"hand mesh vertices must be [V, 3] or [T, V, 3], got {V.shape}")
    if n is not None and V.shape[-2] != n:
        raise ConfigError(f"hand mesh has {V.shape[-2]} vertices, the first frame had {n}")
    if not np.all(np.isfinite(V)):
        raise ConfigError("hand mesh vertices contain NaN or inf")
    return V


def load_mesh_sequence(paths: Sequence[str | Path]) -> tuple[np.ndarray, np.ndarray]:
    """Mesh files (one per frame, any format trimesh reads: .obj, .ply, .off, .glb) -> (vertices
    [T, V, 3], faces [F, 3]); every file must have the first one's faces. Files are loaded with
    trimesh's `process=False` so vertex order (the correspondence) is kept as written."""
    import trimesh

    if not paths:
        raise ConfigError("load_mesh_sequence: no files")
    verts, faces = [], None
    for p in paths:
        try:
            m = trimesh.load(str(p), force="mesh", process=False)
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ConfigError(f"{p}: not a readable mesh ({e})") from None
        f = np.asarray(m.faces, dtype=np.int64)
        if faces is None:
            faces = f
        elif not np.array_equal(f, faces):
            raise ConfigError(f"{p}: faces differ from {paths[0]}'s; a sequence needs one topology")
        verts.append(np.asarray(m.vertices, dtype=np.float64))
    if len({v.shape for v in verts}) != 1:
        raise ConfigError("load_mesh_sequence: the files have different vertex counts")
    return np.stack(verts), faces
