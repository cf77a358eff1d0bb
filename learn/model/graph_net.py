"""The physics-agnostic graph network: encode, propagate (with a cluster-level stage), decode.

Many graphs are one flat graph: nodes of all graphs are concatenated, edge indices point into
the concatenation, so a batch is processed by a fixed number of large tensor operations whatever
its size (no per-graph loop). Nothing here knows about particles, hands or units; the particle
wrapper (particle_model.py) builds the graph and its features.

Propagation follows DPI-Net (Li et al., ICLR 2019). With node encodings h_i, relation encodings
e_ij (sender j -> receiver i) and node effects p_i (initially h_i), one step is

    m_ij = f_R(e_ij, p_j, p_i)                    relation effect            [E, H]
    p_i <- p_i + f_P(h_i, sum_j w_ij m_ij, p_i)   residual node update       [N, H]

with w_ij = 1 (DPI-Net's sum) unless the graph carries edge weights: the particle wrapper's
degree-normalised aggregation sets w_ij = 1 / (receiver i's in-degree within the relation's type),
a mean per relation type, so the aggregate does not grow with the point density of the input.

with f_R and f_P shared across the steps of a stage. Nodes that no relation points to (the
driven hand) skip f_P: they only send, and their effect stays their encoding. The first linear layer of f_R is split,
W [e; p_j; p_i] = W_e e + W_s p_j + W_r p_i, so the projections are computed per node (N rows)
and per stage for W_e e (which does not change within a stage) instead of per edge and step:
per step, each edge costs a gather, an add and one H x H layer.

Hierarchy (long-range effects in few steps): leaf effects are pooled into clusters (mean over
members of f_up(p_leaf, g_leaf)), clusters propagate among themselves with their own f_R/f_P,
and f_down(q_cluster, p_leaf, g_leaf) is added back to each member, g being the member's
position relative to its cluster. Then more leaf steps, and the decoder reads selected nodes.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass
class Hierarchy:
    """Cluster level of a flat batch of graphs.

    member_node [K] long      leaf node of each membership (a node belongs to at most one cluster)
    member_cluster [K] long   its cluster, in [0, num_clusters)
    member_feat [K, Fh]       membership features (leaf position relative to its cluster)
    edge_index [2, Ec] long   cluster -> cluster relations, row 0 sender, row 1 receiver
    edge_feat [Ec, Fh]        cluster relation features
    """

    member_node: torch.Tensor
    member_cluster: torch.Tensor
    member_feat: torch.Tensor
    edge_index: torch.Tensor
    edge_feat: torch.Tensor
    num_clusters: int


@dataclass
class Graph:
    """A flat batch of graphs.

    node_feat [N, Fn]; edge_index [2, E] long (row 0 sender, row 1 receiver); edge_feat [E, Fe];
    output_nodes [M] long (nodes whose outputs are decoded); hierarchy or None; num_receivers: the
    nodes that relations point to are the first num_receivers (None: any node). The others (driven
    nodes, e.g. a hand) only send: they skip the node update. edge_weight [E] or None: each
    relation effect is multiplied by its weight before the sum over a receiver's relations (None:
    weight 1, the plain sum).
    """

    node_feat: torch.Tensor
    edge_index: torch.Tensor
    edge_feat: torch.Tensor
    output_nodes: torch.Tensor
    hierarchy: Hierarchy | None = None
    num_receivers: int | None = None
    edge_weight: torch.Tensor | None = None


@dataclass
class GraphNetConfig:
    node_in: int
    edge_in: int
    hier_in: int = 4
    out_dim: int = 3
    hidden: int = 64
    pre_steps: int = 2       # leaf propagation steps before the cluster stage
    cluster_steps: int = 2   # cluster-cluster propagation steps
    post_steps: int = 2      # leaf propagation steps after the cluster stage
    hierarchical: bool = True
    layer_norm: bool = True

    def validate(self) -> None:
        for name in ("node_in", "edge_in", "hier_in", "out_dim", "hidden"):
            if getattr(self, name) <= 0:
                raise ValueError(f"GraphNetConfig.{name} must be positive, got {getattr(self, name)}")
        for name in ("pre_steps", "cluster_steps", "post_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"GraphNetConfig.{name} must be >= 0, got {getattr(self, name)}")


def mlp(sizes: list[int], layer_norm: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-2], sizes[1:-1]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    layers.append(nn.Linear(sizes[-2], sizes[-1]))
    if layer_norm:
        layers.append(nn.LayerNorm(sizes[-1]))
    return nn.Sequential(*layers)


def scatter_sum(values: torch.Tensor, index: torch.Tensor, size: int) -> torch.Tensor:
    """sum of values [E, H] into [size, H] by index [E]; half precision is accumulated in float32 (AMP)."""
    dtype = torch.float32 if values.dtype in (torch.float16, torch.bfloat16) else values.dtype
    out = torch.zeros(size, values.shape[1], dtype=dtype, device=values.device)
    return out.index_add_(0, index, values.to(dtype))


class Propagator(nn.Module):
    """Shared f_R / f_P of one propagation stage (see module docstring)."""

    def __init__(self, hidden: int, layer_norm: bool):
        super().__init__()
        self.w_edge = nn.Linear(hidden, hidden)
        self.w_send = nn.Linear(hidden, hidden, bias=False)
        self.w_recv = nn.Linear(hidden, hidden, bias=False)
        self.rel_out = nn.Sequential(nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.node = mlp([3 * hidden, hidden, hidden], layer_norm=layer_norm)

    def forward(self, h: torch.Tensor, p: torch.Tensor, e: torch.Tensor, edge_index: torch.Tensor,
                steps: int, num_receivers: int | None = None,
                edge_weight: torch.Tensor | None = None) -> torch.Tensor:
        # h, p [N, H]; e [E, H]; edge_index [2, E]; receivers are the first num_receivers nodes;
        # edge_weight [E] or None (see Graph)
        if steps == 0:
            return p
        send, recv = edge_index[0], edge_index[1]
        e_proj = self.w_edge(e)  # [E, H], constant over the steps of this stage
        n = p.shape[0] if num_receivers is None else num_receivers
        w = None if edge_weight is None else edge_weight.to(e_proj.dtype)[:, None]  # [E, 1]
        for _ in range(steps):
            m = self.rel_out(e_proj + self.w_send(p)[send] + self.w_recv(p[:n])[recv])  # [E, H]
            if w is not None:
                m = m * w
            agg = scatter_sum(m, recv, n).to(p.dtype)  # [n, H]
            # nodes that receive nothing keep their effect: f_P of (h, 0, p) would only be a
            # function of the node's own input, which the encoder already is
            upd = p[:n] + self.node(torch.cat([h[:n], agg, p[:n]], dim=1))
            p = upd if n == p.shape[0] else torch.cat([upd, p[n:]])
        return p


class PropagationNetwork(nn.Module):
    """Graph -> outputs [M, out_dim] for graph.output_nodes."""

    def __init__(self, cfg: GraphNetConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        H = cfg.hidden
        self.node_enc = mlp([cfg.node_in, H, H], layer_norm=cfg.layer_norm)
        self.edge_enc = mlp([cfg.edge_in, H, H], layer_norm=cfg.layer_norm)
        self.pre = Propagator(H, cfg.layer_norm)
        self.post = Propagator(H, cfg.layer_norm) if cfg.post_steps > 0 else None
        if cfg.hierarchical:
            self.member_enc = mlp([cfg.hier_in, H, H], layer_norm=cfg.layer_norm)
            self.cluster_edge_enc = mlp([cfg.hier_in, H, H], layer_norm=cfg.layer_norm)
            self.up = mlp([2 * H, H, H], layer_norm=cfg.layer_norm)
            self.cluster = Propagator(H, cfg.layer_norm)
            self.down = mlp([3 * H, H, H], layer_norm=cfg.layer_norm)
        self.decoder = mlp([H, H, cfg.out_dim])

    def forward(self, g: Graph) -> torch.Tensor:
        cfg = self.cfg
        h = self.node_enc(g.node_feat)  # [N, H]
        e = self.edge_enc(g.edge_feat)  # [E, H]
        n = g.num_receivers
        p = self.pre(h, h, e, g.edge_index, cfg.pre_steps, n, g.edge_weight)
        if cfg.hierarchical:
            if g.hierarchy is None:
                raise ValueError("this network is hierarchical: the graph needs a hierarchy (clusters)")
            p = p + self._cluster_stage(p, g.hierarchy)
        if self.post is not None:
            p = self.post(h, p, e, g.edge_index, cfg.post_steps, n, g.edge_weight)
        return self.decoder(p[g.output_nodes])  # [M, out_dim]

    def _cluster_stage(self, p: torch.Tensor, hier: Hierarchy) -> torch.Tensor:
        C = hier.num_clusters
        g_m = self.member_enc(hier.member_feat)  # [K, H]
        p_m = p[hier.member_node]  # [K, H]
        up = self.up(torch.cat([p_m, g_m], dim=1))  # [K, H]
        # members per cluster (index_add, not bincount: bincount reads its size back from the GPU)
        count = torch.zeros(C, dtype=torch.float32, device=p.device).index_add_(
            0, hier.member_cluster, torch.ones(hier.member_cluster.shape[0], dtype=torch.float32, device=p.device)).clamp(min=1)
        q = (scatter_sum(up, hier.member_cluster, C) / count[:, None]).to(p.dtype)  # [C, H] mean pooling
        e_c = self.cluster_edge_enc(hier.edge_feat)  # [Ec, H]
        q = self.cluster(q, q, e_c, hier.edge_index, self.cfg.cluster_steps)
        down = self.down(torch.cat([q[hier.member_cluster], p_m, g_m], dim=1))  # [K, H]
        return scatter_sum(down, hier.member_node, p.shape[0]).to(p.dtype)  # [N, H]
