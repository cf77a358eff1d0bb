"""The hand as one triangle mesh in the world, posed by forward kinematics (for camera occlusion).

Every link's collision pieces are merged once into a link-frame mesh; a frame's mesh is each
link's vertices moved by its world pose (FK of the measured joints and wrist), concatenated.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from crosshand.robots.hand import Hand


class HandMesh:
    def __init__(self, hand: "Hand", geometry: str = "collision"):
        from crosshand.robots.geometry import geometry_mesh, link_geometries

        self.hand = hand
        verts, faces, link_of_vertex = [], [], []
        offset = 0
        for li, name in enumerate(hand.link_names):
            for g in link_geometries(hand.urdf.links[name], geometry):
                m = geometry_mesh(g)
                v = np.asarray(m.vertices, dtype=np.float64)
                verts.append(v)
                faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
                link_of_vertex.append(np.full(len(v), li, dtype=np.int64))
                offset += len(v)
        if not verts:
            raise ValueError(f"hand {hand.uid}: no {geometry} geometry to build an occlusion mesh from")
        self.vertices_link = np.concatenate(verts)  # [V, 3] in each vertex's link frame
        self.faces = np.concatenate(faces).astype(np.int32)  # [F, 3]
        self.vertex_link = np.concatenate(link_of_vertex)  # [V]

    def posed(self, qpos: np.ndarray, wrist_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos [dof], wrist_pose [7] (xyz + wxyz) -> (vertices [V, 3] world, faces [F, 3])."""
        T = self.link_poses(np.asarray(qpos)[None], np.asarray(wrist_pose)[None])[0]  # [L, 4, 4]
        return self.vertices_from_poses(T), self.faces

    def link_poses(self, qpos: np.ndarray, wrist_pose: np.ndarray) -> np.ndarray:
        """[B, dof], [B, 7] -> [B, L, 4, 4] world link poses (crosshand.robots.kinematics, CPU)."""
        import torch

        kin = self.hand.kinematics("cpu", "float64")
        with torch.no_grad():
            T = kin.link_poses(torch.as_tensor(np.asarray(qpos, np.float64)),
                               torch.as_tensor(np.asarray(wrist_pose, np.float64)))
        return T.numpy()

    def vertices_from_poses(self, T: np.ndarray) -> np.ndarray:
        """Link poses [L, 4, 4] -> world vertices [V, 3]."""
        A = T[self.vertex_link]  # [V, 4, 4]
        return np.einsum("vij,vj->vi", A[:, :3, :3], self.vertices_link) + A[:, :3, 3]
