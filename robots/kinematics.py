"""Batched, differentiable forward kinematics of a hand: q -> link poses -> particles Phi_e(q).

    kin = hand.kinematics("cuda")                       # cached per (device, dtype)
    T = kin.link_poses(q, wrist)                        # q [B, dof], wrist [B, 7] or [B, 4, 4] -> [B, L, 4, 4]
    X = kin.particles(q, wrist)                         # [B, Ne, 3] world positions of the hand particles

Link poses come from pytorch-kinematics (`Chain.forward_kinematics_tensor`, all frames in one
level-by-level batched pass, analytical Jacobian backward). Mimic joints are expanded first:
q_full = E q + c with E [n_chain, dof] (one row per chain joint: a one-hot for actuated joints,
the multiplier at the leader's column for a follower) and c the offsets, so gradients flow to the
leaders. The world pose of the URDF root is W @ T_wrist_root (W: wrist pose, T_wrist_root from the
description's wrist mount and base link). Particles x_i = R[b, l_i] p_i + t[b, l_i] (l_i: the
particle's link) are one GEMM with a block-sparse selector (see particles_from_link_poses), never a
per-link Python loop; the batch is processed in chunks (`max_chunk_elems`) to bound temporaries.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    import torch

    from crosshand.robots.hand import Hand
    from crosshand.robots.urdf import UrdfRobot


def quat_wxyz_to_matrix(q: "torch.Tensor") -> "torch.Tensor":
    """[..., 4] (w, x, y, z), normalised here -> [..., 3, 3]; differentiable."""
    import torch

    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(q.shape[:-1] + (3, 3))


def wrist_matrix(wrist: Optional["torch.Tensor"], batch: int, dtype, device) -> "torch.Tensor":
    """wrist: None (identity), [B|1, 7] pos + quat wxyz, or [B|1, 4, 4] -> [B, 4, 4]."""
    import torch

    if wrist is None:
        return torch.eye(4, dtype=dtype, device=device).expand(batch, 4, 4)
    wrist = torch.as_tensor(wrist, dtype=dtype, device=device)
    if wrist.shape[-2:] == (4, 4):
        W = wrist.reshape(-1, 4, 4)
    elif wrist.shape[-1] == 7:
        w = wrist.reshape(-1, 7)
        top = torch.cat([quat_wxyz_to_matrix(w[:, 3:]), w[:, :3, None]], dim=-1)
        bottom = torch.tensor([0, 0, 0, 1], dtype=dtype, device=device).expand(len(w), 1, 4)
        W = torch.cat([top, bottom], dim=1)
    else:
        raise ValueError(f"wrist pose must be [B, 7] (pos + quat wxyz) or [B, 4, 4], got {tuple(wrist.shape)}")
    if W.shape[0] not in (1, batch):
        raise ValueError(f"wrist batch {W.shape[0]} does not match joint batch {batch}")
    return W.expand(batch, 4, 4)


def build_chain(robot: "UrdfRobot"):
    """A pytorch-kinematics Chain built from our parsed URDF with float64 joint origins.
    (pk's own URDF parser goes through float32 rpy -> quaternion, ~1e-7 relative error in every
    origin, and is strict about attributes; the tree and joint conventions are the same.)"""
    import pytorch_kinematics as pk
    import torch
    from pytorch_kinematics import frame as pkf
    from pytorch_kinematics import transforms as tf

    children: dict[str, list] = {n: [] for n in robot.links}
    for j in robot.joints.values():
        children[j.parent].append(j)

    def make(link: str, joint) -> "pkf.Frame":
        f = pkf.Frame(link, link=pkf.Link(link))
        if joint is not None:
            jtype = {"continuous": "revolute"}.get(joint.type, joint.type)
            limits = None if joint.type in ("fixed", "continuous") else (joint.lower, joint.upper)
            f.joint = pkf.Joint(joint.name, offset=tf.Transform3d(matrix=torch.tensor(joint.origin, dtype=torch.float64),
                                                                   dtype=torch.float64),
                                joint_type=jtype, axis=joint.axis, dtype=torch.float64, limits=limits)
        f.children = [make(j.child, j) for j in children[link]]
        return f

    return pk.Chain(make(robot.root, None), dtype=torch.float64)


class HandKinematics:
    def __init__(self, hand: "Hand", device: str = "cpu", dtype: str = "float32"):
        import pytorch_kinematics as pk
        import torch

        self.hand = hand
        self.device = torch.device(device)
        self.dtype = getattr(torch, dtype) if isinstance(dtype, str) else dtype
        self.chain = build_chain(hand.urdf).to(dtype=self.dtype, device=self.device)
        names = self.chain.get_joint_parameter_names()
        E = np.zeros((len(names), hand.dof))
        c = np.zeros(len(names))
        col = {n: i for i, n in enumerate(hand.joint_names)}
        mimic = {m.follower: m for m in hand.mimic}
        for r, n in enumerate(names):
            if n in col:
                E[r, col[n]] = 1.0
            else:
                m = mimic[n]
                E[r, col[m.leader]] = m.multiplier
                c[r] = m.offset
        t = dict(dtype=self.dtype, device=self.device)
        self.E = torch.as_tensor(E, **t)  # [n_chain, dof]
        self.c = torch.as_tensor(c, **t)  # [n_chain]
        self.link_names = list(hand.link_names)
        self.frame_index = torch.as_tensor([self.chain.frame_to_idx[n] for n in self.link_names],
                                           dtype=torch.long, device=self.device)  # [L]
        self.T_wrist_root = torch.as_tensor(hand.T_wrist_root, **t)  # [4, 4]
        self.lower = torch.as_tensor(hand.lower, **t)
        self.upper = torch.as_tensor(hand.upper, **t)
        self._particles = None  # (points [Ne, 3], link ids [Ne]); selector built by set_particles

    def _q(self, q) -> "torch.Tensor":
        import torch

        q = torch.as_tensor(q, dtype=self.dtype, device=self.device)
        if q.ndim == 1:
            q = q[None]
        if q.shape[-1] != self.hand.dof:
            raise ValueError(f"hand {self.hand.uid}: q must be [B, {self.hand.dof}], got {tuple(q.shape)}")
        return q

    def full_q(self, q) -> "torch.Tensor":
        """[B, dof] -> [B, n_chain] chain joint values with mimic followers filled in."""
        return self._q(q) @ self.E.T + self.c

    def link_poses_lb(self, q, wrist=None) -> "torch.Tensor":
        """World link poses in chain-native layout [L, B, 4, 4] (the fast path for particles)."""
        q = self._q(q)
        T = self.chain.forward_kinematics_tensor(q @ self.E.T + self.c)  # [F, B, 4, 4], root frame
        base = wrist_matrix(wrist, q.shape[0], self.dtype, self.device) @ self.T_wrist_root  # [B, 4, 4]
        return base[None] @ T[self.frame_index]  # [L, B, 4, 4]

    def link_poses(self, q, wrist=None) -> "torch.Tensor":
        """[B, dof] (+ wrist [B, 7] or [B, 4, 4]) -> world poses of hand.link_names: [B, L, 4, 4]."""
        return self.link_poses_lb(q, wrist).transpose(0, 1)

    def set_particles(self, points: np.ndarray, link_ids: np.ndarray) -> None:
        """Use other link-frame points [Ne, 3] with link ids [Ne] (e.g. a subset) instead of hand.particles()."""
        import torch

        points, link_ids = np.asarray(points, dtype=np.float64), np.asarray(link_ids, dtype=np.int64)
        used = np.unique(link_ids)  # links that carry particles, [Lu]
        slot = np.searchsorted(used, link_ids)  # particle -> position of its link in `used`
        # Block-sparse selector M [Ne, 4 Lu]: row i holds [p_i, 1] in the 4 columns of its link, so
        # M @ A with A [4 Lu, B*3] (the stacked [R | t]^T of every used link) is every particle of
        # every configuration in one GEMM.
        M = np.zeros((len(points), 4 * len(used)))
        rows = np.arange(len(points))
        for k in range(4):
            M[rows, 4 * slot + k] = points[:, k] if k < 3 else 1.0
        t = dict(dtype=self.dtype, device=self.device)
        self._particles = (torch.as_tensor(points, **t), torch.as_tensor(link_ids, dtype=torch.long, device=self.device))
        self._used_links = torch.as_tensor(used, dtype=torch.long, device=self.device)
        self._selector = torch.as_tensor(M, **t)

    def particle_arrays(self) -> tuple["torch.Tensor", "torch.Tensor"]:
        """(points [Ne, 3] in link frames, link ids [Ne]) on this device."""
        if self._particles is None:
            p = self.hand.particles()
            self.set_particles(p.points, p.link_ids)
        return self._particles

    def particles_from_link_poses(self, T_lb: "torch.Tensor", max_chunk_elems: int = 1 << 25) -> "torch.Tensor":
        """Link poses [L, B, 4, 4] -> particles [B, Ne, 3]: x_i = [R | t]_(l_i) [p_i; 1].

        One dense GEMM per chunk of configurations: X [Ne, b*3] = M [Ne, 4 Lu] @ A [4 Lu, b*3],
        with A[4 l + k, 3 c + i] = T_l(c)[i, k]. M is block-sparse (4 nonzeros a row), so this does
        Lu times the minimal multiply-adds, but as one GEMM it runs at matmul speed on CPU and GPU,
        needs no [B, Ne, 3, 4] gather and no per-link loop, and is exactly differentiable."""
        import torch

        self.particle_arrays()
        used, M = self._used_links, self._selector
        B, ne = T_lb.shape[1], M.shape[0]
        step = max(1, max_chunk_elems // max(1, 3 * ne))
        out = torch.empty((B, ne, 3), dtype=T_lb.dtype, device=T_lb.device) if not T_lb.requires_grad else None
        chunks = []
        for s in range(0, B, step):
            Tc = T_lb.index_select(0, used)[:, s:s + step, :3, :]  # [Lu, b, 3, 4]
            b = Tc.shape[1]
            A = Tc.permute(0, 3, 1, 2).reshape(-1, b * 3)  # [4 Lu, b*3]
            X = (M @ A).reshape(ne, b, 3).transpose(0, 1)  # [b, Ne, 3] view
            if out is not None:
                out[s:s + b] = X
            else:
                chunks.append(X)
        return out if out is not None else torch.cat(chunks, dim=0).contiguous()

    def particles(self, q, wrist=None) -> "torch.Tensor":
        """Phi_e(q): [B, dof] (+ wrist) -> hand particles in the world frame [B, Ne, 3]."""
        return self.particles_from_link_poses(self.link_poses_lb(q, wrist))

    def forward(self, q, wrist=None) -> tuple["torch.Tensor", "torch.Tensor"]:
        """Both link poses [B, L, 4, 4] and particles [B, Ne, 3] from one FK pass."""
        T = self.link_poses_lb(q, wrist)
        return T.transpose(0, 1), self.particles_from_link_poses(T)
