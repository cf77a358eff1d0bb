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
                         with ``base_contact_rule: push_out`` instead the push-out rule below;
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

Contact rule of the rigid bases (``WorldModelConfig.base_contact_rule``). ``distance`` (the default,
as the evaluation's baseline): the hand particles whose next position is within d of the object are
in contact and the object takes their mean displacement, tangential part and all. It depends on how
the hand is sampled: with 64 of a hand's 600 particles kept (the CPU setting) the touching part of
the hand is 1-2.5 cm from the nearest kept particle, so d = 1 cm misses pushes and d = 2 cm moves
the box whenever a kept particle passes within 2 cm (docs/results.md, ninth round). ``push_out``:
the object is a rigid body the hand may not enter beyond a shell of thickness d, and the hand moves
it only by the part of its step that goes into that shell:

    p_i = max(0, min(d, g_i(t)) - g_i(t+1)),   base = mean over {i : p_i > 0} of p_i n_i

with g_i the signed distance from hand particle i (at t, and at its next position) to the convex
hull of the object's particles at t (the largest distance to its face planes; negative inside) and
n_i the inward normal of that face. A hand particle already inside the shell (a pushing finger whose
kept particle sits 2 cm behind the touching surface) pushes by the closing of its gap, whatever d
is, so the rule depends on the hand's sampling only through d >= that gap (on the push data at 64
kept hand particles d = 1 cm measured best of 1-2.5 cm on the training hands: measured to the hull,
most of the kept particles of a pushing hand are within 1 cm of the object); a particle sliding along
a face or moving away closes no gap and pushes nothing (the distance rule drags the box with it);
the push is along the face normal, not the hand's whole displacement. The hull, not the nearest
object particle: the distance to the nearest particle of a box sampled 2 cm apart rises and falls
as a hand slides along a face, and each fall pushed the box (tried first; its 10-step rollouts were
worse than the distance rule's, docs/results.md, tenth round). For a non-convex rigid object the hull
is an approximation (its concavities are filled).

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

import numpy as np
import torch

from crosshand.learn.model.neighbors import radius_edges

GATED = ("gated_velocity_follows_hand", "gated_velocity_follows_hand_rigid")
BASES = ("none", "constant_velocity", "follows_hand", "follows_hand_rigid", "velocity_or_follows_hand",
         "velocity_or_follows_hand_rigid") + GATED
NEEDS_HISTORY = ("constant_velocity", "velocity_or_follows_hand", "velocity_or_follows_hand_rigid") + GATED
CONTACT_RULES = ("distance", "push_out")  # base_contact_rule (module docstring); push_out: rigid bases only


def _scatter_mean(v: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    """Mean of rows of v [N, D] per index [N] -> [n, D] (0 for empty groups)."""
    s = torch.zeros(n, v.shape[1], dtype=v.dtype, device=v.device).index_add_(0, index, v)
    c = torch.zeros(n, dtype=v.dtype, device=v.device).index_add_(0, index, torch.ones_like(v[:, 0]))
    return s / c.clamp(min=1)[:, None]


def _scene_mean_onto_objects(v: torch.Tensor, v_batch: torch.Tensor, obj_batch: torch.Tensor, num_graphs: int,
                             out: torch.Tensor) -> torch.Tensor:
    """`out` [No, 3] with every object particle of a scene that has rows in `v` [M, 3] (scenes
    `v_batch` [M]) replaced by their mean: a rigid object moved as a whole by its touching hand."""
    if not v_batch.numel():
        return out
    mean = _scatter_mean(v, v_batch, num_graphs)  # [B, 3]
    has = torch.zeros(num_graphs, dtype=torch.bool, device=out.device)
    has[v_batch] = True
    return torch.where(has[obj_batch][:, None], mean[obj_batch].to(out.dtype), out)


def hull_gaps(obj_pos: torch.Tensor, obj_batch: torch.Tensor, query: torch.Tensor, query_batch: torch.Tensor,
              num_graphs: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(gap [Nq], outward normal [Nq, 3]) of each query point to the convex hull of its scene's object
    particles: the largest signed distance to the hull's face planes (negative inside; exact off a
    face, a lower bound off an edge or a corner) and that face's unit normal. scipy's Qhull on the
    CPU, in float64; returned in the queries' dtype and device."""
    from scipy.spatial import ConvexHull, QhullError

    x = obj_pos.detach().cpu().double().numpy()
    q = query.detach().cpu().double().numpy()
    ob, qb = obj_batch.cpu().numpy(), query_batch.cpu().numpy()
    gap, normal = np.zeros(len(q)), np.zeros((len(q), 3))
    for k in range(num_graphs):
        qi = np.flatnonzero(qb == k)
        if not len(qi):
            continue
        try:
            eq = ConvexHull(x[ob == k]).equations  # [F, 4]: n . p + c <= 0 inside, |n| = 1
        except (QhullError, ValueError) as e:
            raise ValueError(f"the push_out contact rule needs a solid object (its particles' convex hull); "
                             f"scene {k} has {(ob == k).sum()} object particles without one: {e}") from e
        sd = q[qi] @ eq[:, :3].T + eq[:, 3]  # [Q, F]
        j = sd.argmax(1)
        gap[qi], normal[qi] = sd[np.arange(len(qi)), j], eq[j, :3]
    return (torch.from_numpy(gap).to(query.device, query.dtype),
            torch.from_numpy(normal).to(query.device, query.dtype))


@torch.no_grad()
def push_out_displacement(obj_pos: torch.Tensor, obj_batch: torch.Tensor, hand_pos: torch.Tensor,
                          hand_disp: torch.Tensor, hand_batch: torch.Tensor, num_graphs: int, shell: float,
                          otherwise: torch.Tensor | None = None) -> torch.Tensor:
    """[No, 3] m: the push-out rule (module docstring) for rigid objects, one displacement per scene;
    scenes no hand particle pushes get `otherwise` [No, 3] (default 0)."""
    out = torch.zeros_like(obj_pos) if otherwise is None else otherwise.to(obj_pos.dtype).clone()
    # one hull per scene for both ends of the step: the queries are the hand at t and at t+1
    n = hand_pos.shape[0]
    gap, normals = hull_gaps(obj_pos, obj_batch, torch.cat([hand_pos, hand_pos + hand_disp]),
                             torch.cat([hand_batch, hand_batch]), num_graphs)
    g_now, g_next, normal = gap[:n], gap[n:], normals[n:]
    push = (torch.clamp(g_now, max=shell) - g_next).clamp(min=0)  # the step's part inside the shell
    pushing = torch.nonzero(push > 0).flatten()
    v = -push[pushing, None] * normal[pushing]  # into the object, along its face normal
    return _scene_mean_onto_objects(v, hand_batch[pushing], obj_batch, num_graphs, out)


@torch.no_grad()
def follows_hand_displacement(obj_pos: torch.Tensor, obj_batch: torch.Tensor, hand_pos: torch.Tensor,
                              hand_disp: torch.Tensor, hand_batch: torch.Tensor, num_graphs: int,
                              contact_distance: float, rigid: bool, backend: str = "auto",
                              otherwise: torch.Tensor | None = None, rule: str = "distance") -> torch.Tensor:
    """[No, 3] m: the follows-the-hand-in-contact displacement of every object particle (module
    docstring); particles out of contact get `otherwise` [No, 3] (default 0). rule: the contact rule
    (CONTACT_RULES; push_out only with rigid)."""
    if rule not in CONTACT_RULES:
        raise ValueError(f"unknown contact rule {rule!r}; known: {', '.join(CONTACT_RULES)}")
    if rule == "push_out":
        if not rigid:
            raise ValueError("the push_out contact rule moves a rigid object: it needs a *_rigid base")
        return push_out_displacement(obj_pos, obj_batch, hand_pos, hand_disp, hand_batch, num_graphs,
                                     contact_distance, otherwise)
    hand_next = hand_pos + hand_disp
    out = torch.zeros_like(obj_pos) if otherwise is None else otherwise.to(obj_pos.dtype).clone()
    if rigid:
        # hand particles with an object particle within the contact distance of their next position
        _, touching = radius_edges(hand_next, hand_batch, obj_pos, obj_batch, contact_distance, 1,
                                   num_graphs=num_graphs, backend=backend)
        return _scene_mean_onto_objects(hand_disp[touching], hand_batch[touching], obj_batch, num_graphs, out)
    nearest_hand, near_obj = radius_edges(obj_pos, obj_batch, hand_next, hand_batch, contact_distance, 1,
                                          num_graphs=num_graphs, backend=backend)
    out[near_obj] = hand_disp[nearest_hand]
    return out


def base_displacement(base: str, b, contact_distance: float, backend: str = "auto",
                      contact_rule: str = "distance") -> torch.Tensor | None:
    """[No, 3] m displacement of base predictor `base` on ParticleBatch b (None for "none"); for a
    gated base [No, 6] m, its two candidates side by side (last displacement, follows the hand),
    which `gated_base` blends. contact_rule: of the follows-hand bases (CONTACT_RULES)."""
    if base == "none":
        return None
    if base in GATED:
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError(f"the {base} base needs history >= 1 (batch.obj_hist)")
        follow = follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch,
                                           b.num_graphs, contact_distance, rigid=base.endswith("_rigid"),
                                           backend=backend, rule=contact_rule)
        return torch.cat([b.obj_hist[:, 0].to(follow.dtype), follow], 1)
    if base == "constant_velocity":
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError("the constant-velocity base needs history >= 1 (batch.obj_hist)")
        return b.obj_hist[:, 0]
    if base in ("follows_hand", "follows_hand_rigid"):
        return follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                         contact_distance, rigid=base == "follows_hand_rigid", backend=backend,
                                         rule=contact_rule)
    if base in ("velocity_or_follows_hand", "velocity_or_follows_hand_rigid"):
        if b.obj_hist is None or b.obj_hist.shape[1] < 1:
            raise ValueError(f"the {base} base needs history >= 1 (batch.obj_hist)")
        return follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                         contact_distance, rigid=base.endswith("_rigid"), backend=backend,
                                         otherwise=b.obj_hist[:, 0], rule=contact_rule)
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
