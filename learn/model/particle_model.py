"""The particle wrapper: particles + hand displacement field -> graph -> next object particles.

    X_{t+1}^(o) = X_t^(o) + P(base + s_o * f_theta(graph(X_t^(o), X_t^(e), dX^(e) / s_e)))

with base = 0 and P = identity by default; ``base`` a simple-physics displacement the network
corrects (constant velocity, the object following the hand in contact) and P the projection onto
a rigid motion for rigid objects (physics_prior.py, model.base / model.rigid_projection).

Graph (per scene, all scenes as one flat graph):
  nodes      object particles first, then hand particles
  relations  object -> object within radius_object (no self loops), hand -> object within
             radius_hand measured from the hand's *next* position X_t^(e) + dX^(e) (penetration at
             the end of the step is what pushes); hand nodes receive nothing (they are driven)
  clusters   FPS centres on the object particles (clusters.py) for the hierarchical stage

Features are differences of positions only (relative positions, displacements), so a prediction
is invariant to translating the whole scene by construction (the optional floor feature breaks
this along z only: height above a known floor plane). Rotation equivariance about z is learned
through augmentation. Node features carry no particle index, so permuting particles permutes the
prediction.

Relation design against DPI-Net (Li et al., ICLR 2019, the network the paper uses): the same
three-stage hierarchical propagation (leaf relations, leaf -> cluster, cluster <-> cluster, cluster
-> leaf, leaf relations again; graph_net.py) with residual effects; two relation types (object-object,
hand-object) where DPI-Net has particle-particle and shape-particle relations. Differences, each a
choice: (1) relations are capped at the max_neighbors nearest within the radius (DPI-Net keeps every
pair within its radius), which bounds the graph where the hand's 600 particles crowd the object;
(2) hand-object relations are found from the hand's *next* position and carry both offsets, so the
displacement that will penetrate the object is what acts; (3) the driven hand nodes receive nothing
and skip the node update (DPI-Net updates every particle); (4) clusters are FPS centres on the object
(DPI-Net's code: 8 roots for its rigid cube, 30 for its dough); (5) the last object displacement is
an input by default (history: 1; DPI-Net's particle state is position and velocity, plus 3 earlier
frames for its deformable task); (6) rigid objects: DPI-Net predicts one rigid transform per rigid
body, here optional as a projection of the per-particle prediction (rigid_projection); (7) an
optional simple-physics base the network corrects (base; DPI-Net has none); (8) optionally the
relation effects are averaged per relation type instead of summed (aggregation=mean), so that a
model trained on sparse simulated particles is not driven harder by the denser camera clouds.
configs/learn/dpi_net_<task>.yaml sets this network up as DPI-Net does (every pair within ~2.7
particle spacings, 2 steps per stage, 200 hidden units, lr 1e-4, velocity input, rigid output), the
comparison of docs/results.md.

Normalisation: displacements are divided by RMS statistics of the training data (hand
displacement s_e, object displacement s_o), computed once and stored as buffers (and therefore in
the checkpoint); relative positions by the relation radius.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from crosshand.learn.model.batch import ParticleBatch
from crosshand.learn.model.clusters import clusters_torch, global_cluster_ids
from crosshand.learn.model.graph_net import Graph, GraphNetConfig, Hierarchy, PropagationNetwork
from crosshand.learn.model.neighbors import all_pairs_within, radius_edges
from crosshand.learn.model.physics_prior import (BASES, CONTACT_RULES, GATED, NEEDS_HISTORY, base_displacement,
                                                 gated_base, rigid_projection)

FEATURE_SPEC_VERSION = 2  # 2: hand nodes skip the node update
AGGREGATIONS = ("sum", "mean")


@dataclass
class WorldModelConfig:
    radius_object: float = 0.03   # m, object-object relation radius
    radius_hand: float = 0.03     # m, hand-object relation radius
    max_neighbors: int = 16       # in-degree cap per relation type (nearest first)
    aggregation: str = "sum"      # how a particle combines its relations' effects: sum (DPI-Net; grows with
                                  # the in-degree, so with the point density) | mean (per relation type:
                                  # the object-object and the hand-object effects each averaged over
                                  # that type's relations, then added; invariant to duplicating points).
                                  # sum stays the default so that earlier checkpoints predict the same
    n_clusters: int = 8           # FPS clusters per object for the hierarchical stage
    hierarchical: bool = True
    hidden: int = 64
    pre_steps: int = 2
    cluster_steps: int = 2
    post_steps: int = 2
    history: int = 0              # previous object displacements as node inputs (needs correspondences)
    floor_feature: bool = False   # height above the floor plane z = floor_z, clipped to radius_object
    floor_z: float = 0.0          # m
    layer_norm: bool = False      # LayerNorm after MLPs; off: faster convergence on the toy pushing data
    neighbor_backend: str = "auto"  # auto (kdtree on CPU, dense on GPU) | kdtree | dense
    base: str = "none"            # residual on a simple-physics predictor (physics_prior.py): none |
                                  # constant_velocity | follows_hand | follows_hand_rigid |
                                  # velocity_or_follows_hand | velocity_or_follows_hand_rigid |
                                  # gated_velocity_follows_hand | gated_velocity_follows_hand_rigid
    base_contact_distance: float = 0.01  # m, contact of the follows-hand bases (push_out: the shell's thickness)
    base_contact_rule: str = "distance"  # which hand particles move a rigid base's object, and by how much
                                  # (physics_prior.py): distance (within base_contact_distance, their mean
                                  # displacement) | push_out (the part of their step into a shell of that
                                  # thickness, along the contact normal; rigid bases only). distance stays
                                  # the default so that earlier checkpoints predict the same
    residual_scale: float = 1.0   # with a base: the network's correction is residual_scale x s_o x f, so
                                  # one unit of output moves the prediction by residual_scale x s_o (below
                                  # 1: a finer correction of a base that is already close; with_prior)
    rigid_projection: bool = False  # project the prediction onto a rigid motion (rigid objects)
    rigid_projection_at_inference: bool = False  # the same projection in eval mode only: training fits the
                                  # per-particle field, every prediction used (validation, selection, evaluation,
                                  # planning) is rigid; push: lower on the validation episodes in every column
                                  # at both seeds (docs/results.md, eighth round)
    prior_inputs: list[str] = field(default_factory=list)  # further simple-physics predictors whose
                                  # displacements are node inputs only (not added to the output), e.g.
                                  # [follows_hand_rigid] under base=constant_velocity: the network
                                  # corrects the velocity guess and sees what the touching hand does

    def validate(self) -> None:
        for name in ("radius_object", "radius_hand"):
            if not getattr(self, name) > 0:
                raise ValueError(f"model.{name} must be > 0 m, got {getattr(self, name)}")
        if self.max_neighbors < 1 or self.n_clusters < 1 or self.hidden < 1 or self.history < 0:
            raise ValueError("model.max_neighbors, n_clusters, hidden must be >= 1 and history >= 0")
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"model.aggregation {self.aggregation!r}; known: {', '.join(AGGREGATIONS)}")
        if self.neighbor_backend not in ("auto", "kdtree", "dense"):
            raise ValueError(f"model.neighbor_backend {self.neighbor_backend!r}; known: auto, kdtree, dense")
        if self.base not in BASES:
            raise ValueError(f"model.base {self.base!r}; known: {', '.join(BASES)}")
        if self.base in NEEDS_HISTORY and self.history < 1:
            raise ValueError(f"model.base={self.base} needs model.history >= 1 (the last displacement)")
        if not self.residual_scale > 0:
            raise ValueError(f"model.residual_scale must be > 0, got {self.residual_scale}")
        if self.residual_scale != 1.0 and self.base == "none":
            raise ValueError("model.residual_scale scales the correction of a base: it needs model.base")
        if any("follows_hand" in n for n in (self.base, *self.prior_inputs)) and not self.base_contact_distance > 0:
            raise ValueError(f"model.base_contact_distance must be > 0 m, got {self.base_contact_distance}")
        if self.base_contact_rule not in CONTACT_RULES:
            raise ValueError(f"model.base_contact_rule {self.base_contact_rule!r}; known: {', '.join(CONTACT_RULES)}")
        if self.base_contact_rule != "distance":
            # without a follows-hand base the rule is unused (e.g. push.yaml with model.base=none, the README's
            # plain one-step model); with a deformable one it has no meaning
            deformable = [n for n in (self.base, *self.prior_inputs) if "follows_hand" in n and not n.endswith("_rigid")]
            if deformable:
                raise ValueError(f"model.base_contact_rule={self.base_contact_rule} moves a rigid object: it needs "
                                 f"rigid follows-hand bases (e.g. follows_hand_rigid), got {', '.join(deformable)}")
        for name in self.prior_inputs:
            if name not in BASES or name == "none":
                raise ValueError(f"model.prior_inputs: unknown predictor {name!r}; known: {', '.join(BASES[1:])}")
            if name == self.base:
                raise ValueError(f"model.prior_inputs: {name!r} is already the base (its displacement is an input)")
            if name in NEEDS_HISTORY and self.history < 1:
                raise ValueError(f"model.prior_inputs=[{name}] needs model.history >= 1")
        if self.rigid_projection and self.rigid_projection_at_inference:
            raise ValueError("model.rigid_projection already projects in training and at inference: "
                             "set model.rigid_projection_at_inference only without it")
        if len(set(self.prior_inputs)) != len(self.prior_inputs):
            raise ValueError(f"model.prior_inputs names a predictor twice: {self.prior_inputs}")


def feature_spec(cfg: WorldModelConfig) -> dict:
    """Names of the input features, in order: stored in checkpoints and checked on load."""
    node = ["is_object", "is_hand", "hand_disp_x/s_e", "hand_disp_y/s_e", "hand_disp_z/s_e"]
    node += [f"obj_disp_{k}_{a}/s_o" for k in range(1, cfg.history + 1) for a in "xyz"]
    if cfg.floor_feature:
        node.append("height_above_floor/radius_object (clipped to [0, 1])")
    if cfg.base in GATED:  # the two candidates the gate blends
        node += [f"base_{c}_disp_{a}/s_o" for c in ("velocity", "follows_hand") for a in "xyz"]
    elif cfg.base != "none":
        node += [f"base_disp_{a}/s_o" for a in "xyz"]
    node += [f"{name}_disp_{a}/s_o" for name in cfg.prior_inputs for a in "xyz"]
    edge = ["dx/r", "dy/r", "dz/r", "|d|/r", "dx_next/r", "dy_next/r", "dz_next/r", "is_object_object", "is_hand_object"]
    hier = ["dx/radius_object", "dy/radius_object", "dz/radius_object", "|d|/radius_object"]
    spec = {"version": FEATURE_SPEC_VERSION, "node": node, "edge": edge, "hierarchy": hier,
            "output": ["obj_disp_x/s_o", "obj_disp_y/s_o", "obj_disp_z/s_o"]
            + (["gate_logit (sigmoid: weight of the velocity candidate)"] if cfg.base in GATED else []),
            "relations": {"object_object": "radius_object, no self loops",
                          "hand_object": "radius_hand from the hand's next position"}}
    if cfg.aggregation != "sum":  # only then: earlier specs stay equal
        spec["relations"]["aggregation"] = f"{cfg.aggregation} per relation type"
    if cfg.base != "none" or cfg.rigid_projection or cfg.rigid_projection_at_inference or cfg.prior_inputs:
        # only then: earlier specs stay equal
        spec["prior"] = {"base": cfg.base, "base_contact_distance_m": cfg.base_contact_distance,
                         "rigid_projection": cfg.rigid_projection,
                         "output": "(base displacement + s_o f) projected onto a rigid motion if rigid_projection"}
        if cfg.prior_inputs:
            spec["prior"]["inputs"] = list(cfg.prior_inputs)
        if cfg.rigid_projection_at_inference:  # only then: earlier specs stay equal
            spec["prior"]["rigid_projection_at_inference"] = True
        if cfg.base_contact_rule != "distance":  # only then: earlier specs stay equal
            spec["prior"]["base_contact_rule"] = cfg.base_contact_rule
        if cfg.residual_scale != 1.0:  # only then: earlier specs stay equal
            spec["prior"]["output"] = (f"(base displacement + {cfg.residual_scale:g} s_o f) projected onto a "
                                       "rigid motion if rigid_projection")
    return spec


def inverse_in_degree(recv: torch.Tensor, n: int, dtype: torch.dtype) -> torch.Tensor:
    """[E]: 1 / (number of these relations that point to each relation's receiver); the weights
    that make the sum over a receiver's relations of one type their mean."""
    deg = torch.zeros(n, dtype=dtype, device=recv.device).index_add_(0, recv, torch.ones(recv.shape[0], dtype=dtype, device=recv.device))
    return 1.0 / deg[recv]  # every receiver of an edge has degree >= 1


class ParticleWorldModel(nn.Module):
    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        spec = feature_spec(cfg)
        self.gn_cfg = GraphNetConfig(node_in=len(spec["node"]), edge_in=len(spec["edge"]), hier_in=len(spec["hierarchy"]),
                                     out_dim=len(spec["output"]), hidden=cfg.hidden, pre_steps=cfg.pre_steps,
                                     cluster_steps=cfg.cluster_steps, post_steps=cfg.post_steps,
                                     hierarchical=cfg.hierarchical, layer_norm=cfg.layer_norm)
        self.net = PropagationNetwork(self.gn_cfg)
        # normalisation statistics (m); 1.0 until set_stats, saved with the state dict
        self.register_buffer("hand_disp_scale", torch.tensor(1.0))
        self.register_buffer("obj_disp_scale", torch.tensor(1.0))
        self.fused = True  # use the fused inference step where it applies (see forward)
        self.cuda_graphs = False  # replay the fused step from CUDA graphs (fused.graphed_forward)

    # ---- normalisation -------------------------------------------------------------------------
    def set_stats(self, stats: dict) -> None:
        for key, buf in (("hand_disp_rms", "hand_disp_scale"), ("object_disp_rms", "obj_disp_scale")):
            v = float(stats[key])
            if not v > 0:
                raise ValueError(f"normalisation statistic {key} must be > 0, got {v} (does the data move?)")
            getattr(self, buf).fill_(v)

    def stats(self) -> dict:
        return {"hand_disp_rms": float(self.hand_disp_scale), "object_disp_rms": float(self.obj_disp_scale)}

    # ---- graph building ------------------------------------------------------------------------
    def build_graph(self, b: ParticleBatch) -> Graph:
        cfg = self.cfg
        No, B = b.obj_pos.shape[0], b.num_graphs
        dev, dt = b.obj_pos.device, b.obj_pos.dtype
        hand_next = b.hand_pos + b.hand_disp
        with torch.no_grad():
            s_oo, r_oo = radius_edges(b.obj_pos, b.obj_batch, b.obj_pos, b.obj_batch, cfg.radius_object,
                                      cfg.max_neighbors, same_set=True, num_graphs=B, backend=cfg.neighbor_backend)
            s_ho, r_ho = radius_edges(b.obj_pos, b.obj_batch, hand_next, b.hand_batch, cfg.radius_hand,
                                      cfg.max_neighbors, num_graphs=B, backend=cfg.neighbor_backend)
        # relative positions sender - receiver (translation invariant)
        d_oo = (b.obj_pos[s_oo] - b.obj_pos[r_oo]) / cfg.radius_object  # [Eoo, 3]
        d_ho = (b.hand_pos[s_ho] - b.obj_pos[r_ho]) / cfg.radius_hand  # [Eho, 3]
        d_ho_next = (hand_next[s_ho] - b.obj_pos[r_ho]) / cfg.radius_hand
        E_oo, E_ho = d_oo.shape[0], d_ho.shape[0]
        f_oo = torch.cat([d_oo, d_oo.norm(dim=1, keepdim=True), torch.zeros(E_oo, 3, device=dev, dtype=dt),
                          torch.ones(E_oo, 1, device=dev, dtype=dt), torch.zeros(E_oo, 1, device=dev, dtype=dt)], 1)
        f_ho = torch.cat([d_ho, d_ho.norm(dim=1, keepdim=True), d_ho_next,
                          torch.zeros(E_ho, 1, device=dev, dtype=dt), torch.ones(E_ho, 1, device=dev, dtype=dt)], 1)
        edge_index = torch.cat([torch.stack([s_oo, r_oo]), torch.stack([s_ho + No, r_ho])], 1)  # hands after objects
        edge_feat = torch.cat([f_oo, f_ho], 0)  # [E, 9]

        node_feat = self.node_features(b)
        weight = None
        if cfg.aggregation == "mean":
            weight = torch.cat([inverse_in_degree(r_oo, No, dt), inverse_in_degree(r_ho, No, dt)])  # [E]

        hierarchy = self._hierarchy(b) if cfg.hierarchical else None
        return Graph(node_feat=node_feat, edge_index=edge_index, edge_feat=edge_feat,
                     output_nodes=torch.arange(No, device=dev), hierarchy=hierarchy, num_receivers=No,
                     edge_weight=weight)

    def node_features(self, b: ParticleBatch) -> torch.Tensor:
        """[No + Nh, Fn]: type one-hot, normalised hand displacement, history, floor height."""
        cfg = self.cfg
        No, Nh = b.obj_pos.shape[0], b.hand_pos.shape[0]
        dev, dt = b.obj_pos.device, b.obj_pos.dtype
        is_obj = torch.cat([torch.ones(No, 1, device=dev, dtype=dt), torch.zeros(Nh, 1, device=dev, dtype=dt)])
        disp = torch.cat([torch.zeros(No, 3, device=dev, dtype=dt), b.hand_disp / self.hand_disp_scale])
        parts = [is_obj, 1 - is_obj, disp]
        if cfg.history:
            if b.obj_hist is None or b.obj_hist.shape[1] < cfg.history:
                raise ValueError(f"model uses {cfg.history} history frames; batch.obj_hist is missing or shorter")
            hist = b.obj_hist[:, :cfg.history].reshape(No, -1) / self.obj_disp_scale
            parts.append(torch.cat([hist, torch.zeros(Nh, hist.shape[1], device=dev, dtype=dt)]))
        if cfg.floor_feature:
            z = torch.cat([b.obj_pos[:, 2:3], b.hand_pos[:, 2:3]])
            parts.append(((z - cfg.floor_z) / cfg.radius_object).clamp(0.0, 1.0))
        if cfg.base != "none":  # the network sees the guess it corrects (e.g. to scale it down under friction)
            base = b.obj_base if b.obj_base is not None else self.base_displacement(b)
            parts.append(torch.cat([base.to(dt) / self.obj_disp_scale,
                                    torch.zeros(Nh, base.shape[1], device=dev, dtype=dt)]))
        if cfg.prior_inputs:
            prior = b.obj_prior if b.obj_prior is not None else self.prior_input_displacements(b)
            parts.append(torch.cat([prior.to(dt) / self.obj_disp_scale,
                                    torch.zeros(Nh, prior.shape[1], device=dev, dtype=dt)]))
        return torch.cat(parts, 1)

    def prior_input_displacements(self, b: ParticleBatch) -> torch.Tensor:
        """[No, 3k] m: the displacements of the k predictors of model.prior_inputs, side by side."""
        return torch.cat([base_displacement(name, b, self.cfg.base_contact_distance, self.cfg.neighbor_backend,
                                            self.cfg.base_contact_rule)
                          for name in self.cfg.prior_inputs], 1)

    def base_displacement(self, b: ParticleBatch) -> torch.Tensor | None:
        """[No, 3] m: the base predictor's displacement (None without a base; a gated base: its
        two candidates [No, 6], blended by the network's gate in with_prior)."""
        return base_displacement(self.cfg.base, b, self.cfg.base_contact_distance, self.cfg.neighbor_backend,
                                 self.cfg.base_contact_rule)

    def _hierarchy(self, b: ParticleBatch) -> Hierarchy:
        cfg = self.cfg
        B = b.num_graphs
        local = b.obj_cluster
        if local is None:
            with torch.no_grad():
                local = clusters_torch(b.obj_pos.detach(), b.obj_batch, B, cfg.n_clusters)
        gid, cluster_batch, C = global_cluster_ids(local, b.obj_batch, B)
        count = torch.bincount(gid, minlength=C).clamp(min=1).to(b.obj_pos.dtype)
        centre = torch.zeros(C, 3, device=b.obj_pos.device, dtype=b.obj_pos.dtype).index_add_(0, gid, b.obj_pos) / count[:, None]
        rel = (b.obj_pos - centre[gid]) / cfg.radius_object  # [No, 3]
        s, r = all_pairs_within(cluster_batch, B)
        rel_c = (centre[s] - centre[r]) / cfg.radius_object
        return Hierarchy(member_node=torch.arange(b.obj_pos.shape[0], device=b.obj_pos.device), member_cluster=gid,
                         member_feat=torch.cat([rel, rel.norm(dim=1, keepdim=True)], 1),
                         edge_index=torch.stack([s, r]), edge_feat=torch.cat([rel_c, rel_c.norm(dim=1, keepdim=True)], 1),
                         num_clusters=C)

    # ---- prediction ----------------------------------------------------------------------------
    def forward(self, b: ParticleBatch) -> torch.Tensor:
        """Normalised object displacement [No, 3] (units of obj_disp_scale).

        Without gradients on CUDA this runs the fused step (fused.py: slot-table relations,
        Triton kernels, no host synchronisation after reading the particle counts); set
        ``model.fused = False`` to force the flat-graph path, which training always uses.
        ``model.cuda_graphs = True`` replays the fused step from a CUDA graph per input signature
        (launch overhead gone; worth it for repeated steps of the same shapes, e.g. rollouts).
        """
        from crosshand.learn.model.fused import fused_forward, fused_supported, graphed_forward

        if self.cfg.base != "none" and b.obj_base is None:
            b = b.replace(obj_base=self.base_displacement(b))
        if self.cfg.prior_inputs and b.obj_prior is None:
            b = b.replace(obj_prior=self.prior_input_displacements(b))
        if fused_supported(self, b):
            raw = graphed_forward(self, b) if self.cuda_graphs and b.obj_pos.is_cuda else fused_forward(self, b)
        else:
            raw = self.net(self.build_graph(b))
        return self.with_prior(b, raw)

    def with_prior(self, b: ParticleBatch, raw: torch.Tensor) -> torch.Tensor:
        """The network's output [No, 3] (normalised; [No, 4] with a gated base, the last column the
        gate's logit) with the base displacement added and the rigid projection applied
        (physics_prior.py; rigid_projection_at_inference: only in eval mode); unchanged when neither
        is configured."""
        cfg = self.cfg
        project = cfg.rigid_projection or (cfg.rigid_projection_at_inference and not self.training)
        if cfg.base == "none" and not project:
            return raw
        dt = torch.promote_types(raw.dtype, torch.float32)  # bfloat16 under AMP is summed in float32
        s = self.obj_disp_scale.to(dt)
        base = b.obj_base if b.obj_base is not None else self.base_displacement(b)
        if cfg.base in GATED:  # the fourth output is the gate's logit
            base, raw = gated_base(base.to(dt), raw[:, 3:4]), raw[:, :3]
        d = raw.to(dt) * (s * cfg.residual_scale if base is not None else s)
        if base is not None:
            d = d + base.to(dt)
        if project:
            d = rigid_projection(b.obj_pos.to(dt), d, b.obj_batch, b.num_graphs)
        return d / s

    def predict_displacement(self, b: ParticleBatch) -> torch.Tensor:
        """Object displacement t -> t+1 in metres [No, 3]."""
        return self.forward(b).float() * self.obj_disp_scale

    def step(self, b: ParticleBatch) -> torch.Tensor:
        """Object particles at t+1 [No, 3]: explicit integration x_{t+1} = x_t + dx."""
        return b.obj_pos + self.predict_displacement(b).to(b.obj_pos.dtype)

    @torch.no_grad()
    def rollout(self, b: ParticleBatch, hand_disps: torch.Tensor) -> torch.Tensor:
        """Open-loop rollout under a sequence of hand displacement fields.

        b: the initial scene(s) (its hand_disp is ignored); hand_disps [H, Nh, 3] m.
        Returns predicted object particles [H, No, 3] at t+1 .. t+H. Clusters are chosen once on
        the initial object (particles keep their identity along a rollout, as in DPI-Net). A scene
        whose prediction turns non-finite is NaN from that step on, while the other scenes of the
        batch go on (its last finite state is what the graph of the next steps sees).
        """
        if b.obj_cluster is None and self.cfg.hierarchical:
            b = b.replace(obj_cluster=clusters_torch(b.obj_pos, b.obj_batch, b.num_graphs, self.cfg.n_clusters))
        obj, hand, hist = b.obj_pos, b.hand_pos, b.obj_hist
        dead = torch.zeros(b.num_graphs, dtype=torch.bool, device=obj.device)
        out = []
        for k in range(hand_disps.shape[0]):
            cur = b.replace(obj_pos=obj, hand_pos=hand, hand_disp=hand_disps[k], obj_hist=hist, obj_base=None,
                            obj_prior=None)
            d = self.predict_displacement(cur).to(obj.dtype)
            bad = ~torch.isfinite(d).all(1)
            dead = dead | (torch.zeros_like(dead, dtype=torch.long).index_add_(0, b.obj_batch, bad.long()) > 0)
            d = torch.where(dead[b.obj_batch][:, None], torch.zeros_like(d), d)
            obj = obj + d
            hand = hand + hand_disps[k]
            if hist is not None:
                hist = torch.cat([d[:, None], hist[:, :-1]], 1)
            out.append(torch.where(dead[b.obj_batch][:, None], torch.full_like(obj, float("nan")), obj))
        return torch.stack(out)

    @torch.no_grad()
    def rollout_samples(self, obj_pos: torch.Tensor, hand_pos: torch.Tensor, hand_disps: torch.Tensor,
                        obj_hist: torch.Tensor | None = None) -> torch.Tensor:
        """S candidate action sequences from one scene, in one batched rollout (planning).

        obj_pos [No, 3] m, hand_pos [Nh, 3] m (the current scene), hand_disps [S, H, Nh, 3] m (per
        sample, per step, the hand particles' displacements, e.g. from forward kinematics),
        obj_hist [No, k, 3] m (previous object displacements, newest first; zeros if the model has
        history and none is given). Returns [S, H, No, 3]: the predicted object particles after
        each step of each sample. The S scenes are one flat graph (one network call per step);
        clusters are computed once and shared, since every sample starts from the same object.
        """
        S, H, Nh, _ = hand_disps.shape
        No = obj_pos.shape[0]
        dev = obj_pos.device
        if obj_hist is None and self.cfg.history:
            obj_hist = torch.zeros(No, self.cfg.history, 3, dtype=obj_pos.dtype, device=dev)
        one = ParticleBatch(obj_pos, torch.zeros(No, dtype=torch.long, device=dev), hand_pos, hand_disps[0, 0],
                            torch.zeros(Nh, dtype=torch.long, device=dev), 1)
        cluster = (clusters_torch(obj_pos, one.obj_batch, 1, self.cfg.n_clusters).repeat(S)
                   if self.cfg.hierarchical else None)
        b = ParticleBatch(obj_pos.repeat(S, 1), torch.arange(S, device=dev).repeat_interleave(No), hand_pos.repeat(S, 1),
                          hand_disps[:, 0].reshape(S * Nh, 3), torch.arange(S, device=dev).repeat_interleave(Nh), S,
                          obj_hist=None if obj_hist is None else obj_hist.repeat(S, 1, 1), obj_cluster=cluster)
        disps = hand_disps.permute(1, 0, 2, 3).reshape(H, S * Nh, 3)
        return self.rollout(b, disps).reshape(H, S, No, 3).permute(1, 0, 2, 3)

    def describe(self) -> dict:
        return {"model_config": asdict(self.cfg), "feature_spec": feature_spec(self.cfg), "stats": self.stats()}
