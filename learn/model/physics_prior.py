"""Simple-physics priors inside the world model: a base displacement the network corrects, and a
rigid-motion projection of the prediction.

Residual on a base predictor (``WorldModelConfig.base``). The network predicts the correction to a
one-line physical guess instead of the whole displacement,

    dX^(o) = base(X_t^(o), X_t^(e), dX^(e), history) + s_o * f_theta(graph),

so a network whose decoder outputs zero *is* the base predictor. The base displacement is also a
node input of the object particles (in units of s_o), so the network can see the guess it corrects
(scale it down where friction holds the object back, cancel it where the contact is a graze). The
bases are the evaluation's baselines
(learn/evaluate/baselines.py), written in torch for flat batches:

* ``constant_velocity``  the object's last displacement, X_t - X_{t-1} (history >= 1);
* ``follows_hand``       each object particle within ``base_contact_distance`` of the hand's next
                         position takes the displacement of its nearest hand particle (deformable);
* ``follows_hand_rigid`` every particle of a scene takes the mean displacement of the hand
                         particles whose next position lies within ``base_contact_distance`` of
                         the object (a rigid object moved as a whole by the touching hand);
* ``velocity_or_follows_hand`` (and ``..._rigid``) the follows-hand displacement where the hand is
                         in contact (per particle; rigid: the whole scene), the object's last
                         displacement elsewhere: a free particle keeps its velocity, a touched one
                         goes with the hand (history >= 1).
* ``gated_velocity_follows_hand`` (and ``..._rigid``) a learned blend of the two, per particle:
                         base = g * (last displacement) + (1 - g) * (follows-hand displacement),
                         g = sigmoid(z) with z a fourth output of the network. Where the hard
                         switch above trusts the contact test, the gate learns how much each
                         particle keeps its velocity (a box sliding on after a push, the touched
                         corner of one that the hand only grazes). Both candidates are node
                         inputs (six columns), so the gate sees what it chooses between.

Rigid projection (``WorldModelConfig.rigid_projection``, for rigid objects). The predicted
displacement field d_i at particle positions p_i (centroid c, r_i = p_i - c) is replaced by the
rigid motion closest to it in the least-squares sense, linearised in the rotation:

    t = mean_i d_i,   omega = I^-1 sum_i r_i x (d_i - t),   I = sum_i (|r_i|^2 Id - r_i r_i^T)

(the translation and angular velocity that minimise sum_i |t + omega x r_i - d_i|^2), and then
applied as the finite rotation R = exp([omega]_x) (Rodrigues), so the new positions
c + t + R r_i are exactly a rigid motion of the old ones: pairwise distances are kept however
many steps a rollout takes. DPI-Net does the same for its rigid bodies (it fits a rigid transform
to the predicted particles). The solve is a 3x3 linear system per scene (no SVD, whose gradient
is undefined for the repeated singular values of a symmetric box).
"""
from __future__ import annotations

import torch

from crosshand.learn.model.neighbors import radius_edges

GATED = ("gated_velocity_follows_hand", "gated_velocity_follows_hand_rigid")
BASES = ("none", "constant_velocity", "follows_hand", "follows_hand_rigid", "velocity_or_follows_hand",
         "velocity_or_follows_hand_rigid") + GATED
NEEDS_HISTORY = ("constant_velocity", "velocity_or_follows_hand", "velocity_or_follows_hand_rigid") + GATED


def _scatter_mean(v: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    """Mean of rows of v [N, D] per index [N] -> [n, D] (0 for empty groups)."""
    s = torch.zeros(n, v.shape[1], dtype=v.dtype, device=v.device).index_add_(0, index, v)
    c = torch.zeros(n, dtype=v.dtype, device=v.device).index_add_(0, index, torch.ones_like(v[:, 0]))
    return s / c.clamp(min=1)[:, None]


@torch.no_grad()
def follows_hand_displacement(obj_pos: torch.Tensor, obj_batch: torch.Tensor, hand_pos: torch.Tensor,
                              hand_disp: torch.Tensor, hand_batch: torch.Tensor, num_graphs: int,
                              contact_distance: float, rigid: bool, backend: str = "auto",
                              otherwise: torch.Tensor | None = None) -> torch.Tensor:
    """[No, 3] m: the follows-the-hand-in-contact displacement of every object particle (module
    docstring); particles out of contact get `otherwise` [No, 3] (default 0)."""
    hand_next = hand_pos + hand_disp
    out = torch.zeros_like(obj_pos) if otherwise is None else otherwise.to(obj_pos.dtype).clone()
    if rigid:
        # hand particles with an object particle within the contact distance of their next position
        _, touching = radius_edges(hand_next, hand_batch, obj_pos, obj_batch, contact_distance, 1,
                                   num_graphs=num_graphs, backend=backend)
        if touching.numel():
            mean = _scatter_mean(hand_disp[touching], hand_batch[touching], num_graphs)  # [B, 3]
            has = torch.zeros(num_graphs, dtype=torch.bool, device=obj_pos.device)
            has[hand_batch[touching]] = True
            out = torch.where(has[obj_batch][:, None], mean[obj_batch], out)
        return out
    nearest_hand, near_obj = radius_edges(obj_pos, obj_batch, hand_next, hand_batch, contact_distance, 1,
                                          num_graphs=num_graphs, backend=backend)
    out[near_obj] = hand_disp[nearest_hand]
    return out


def base_displacement(base: str, b, contact_distance: float, backend: str = "auto") -> torch.Tensor | None:
    """[No, 3] m displacement of base predictor `base` on ParticleBatch b (None for "none"); for a
    gated base [No, 6] m, its two candidates side by side (last displacement, follows the hand),
    which `gated_base` blends."""
    if base == "none":
        return None
    if base in GATED:
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError(f"the {base} base needs history >= 1 (batch.obj_hist)")
        follow = follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch,
                                           b.num_graphs, contact_distance, rigid=base.endswith("_rigid"),
                                           backend=backend)
        return torch.cat([b.obj_hist[:, 0].to(follow.dtype), follow], 1)
    if base == "constant_velocity":
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError("the constant-velocity base needs history >= 1 (batch.obj_hist)")
        return b.obj_hist[:, 0]
    if base in ("follows_hand", "follows_hand_rigid"):
        return follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                         contact_distance, rigid=base == "follows_hand_rigid", backend=backend)
    if base in ("velocity_or_follows_hand", "velocity_or_follows_hand_rigid"):
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError(f"the {base} base needs history >= 1 (batch.obj_hist)")
        return follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                         contact_distance, rigid=base.endswith("_rigid"), backend=backend,
                                         otherwise=b.obj_hist[:, 0])
    raise ValueError(f"unknown model.base {base!r}; known: {', '.join(BASES)}")


def gated_base(candidates: torch.Tensor, gate_logit: torch.Tensor) -> torch.Tensor:
    """[No, 3]: g * velocity + (1 - g) * follows-hand with g = sigmoid(gate_logit [No, 1]) and the
    candidates [No, 6] of a gated base (base_displacement)."""
    g = torch.sigmoid(gate_logit.to(candidates.dtype))
    return g * candidates[:, :3] + (1 - g) * candidates[:, 3:]


def _rodrigues(omega: torch.Tensor) -> torch.Tensor:
    """Rotation matrices [B, 3, 3] of rotation vectors omega [B, 3] (angle |omega|, axis omega/|omega|)."""
    theta2 = (omega * omega).sum(1)
    theta = torch.sqrt(theta2 + 1e-30)
    small = theta2 < 1e-8
    # sin(t)/t and (1 - cos t)/t^2 with their series below |omega| = 1e-4 (no 0/0, smooth gradients)
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    bcoef = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / torch.where(small, 1.0, theta2))
    K = torch.zeros(omega.shape[0], 3, 3, dtype=omega.dtype, device=omega.device)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -omega[:, 2], omega[:, 1], -omega[:, 0]
    K = K - K.transpose(1, 2)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device).expand_as(K)
    return eye + a[:, None, None] * K + bcoef[:, None, None] * (K @ K)


def rigid_projection(pos: torch.Tensor, disp: torch.Tensor, batch: torch.Tensor, num_graphs: int) -> torch.Tensor:
    """The rigid displacement [N, 3] closest to disp [N, 3] at pos [N, 3], per scene (module docstring).

    Solved in float64 (the inertia tensor of a few-centimetre object is ~1e-4 m^2 per particle)."""
    p, d = pos.double(), disp.double()
    c = _scatter_mean(p, batch, num_graphs)
    r = p - c[batch]
    t = _scatter_mean(d, batch, num_graphs)
    torque = torch.zeros(num_graphs, 3, dtype=p.dtype, device=p.device).index_add_(
        0, batch, torch.linalg.cross(r, d - t[batch]))
    rr = (r * r).sum(1)
    inertia_rows = rr[:, None, None] * torch.eye(3, dtype=p.dtype, device=p.device) - r[:, :, None] * r[:, None, :]
    inertia = torch.zeros(num_graphs, 3, 3, dtype=p.dtype, device=p.device).index_add_(0, batch, inertia_rows)
    # a scene of one particle (or collinear ones) has a singular inertia tensor: regularise by a
    # relative 1e-9 so its rotation about the degenerate axis is zero instead of undefined
    scale = inertia.diagonal(dim1=1, dim2=2).sum(1).clamp(min=1e-30)
    inertia = inertia + 1e-9 * scale[:, None, None] * torch.eye(3, dtype=p.dtype, device=p.device)
    omega = torch.linalg.solve(inertia, torque)
    R = _rodrigues(omega)
    moved = torch.einsum("nij,nj->ni", R[batch], r) + c[batch] + t[batch]
    return (moved - p).to(disp.dtype)
