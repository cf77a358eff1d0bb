"""Fused inference step of the particle world model (CUDA, no autograd).

Same equations as ``ParticleWorldModel.build_graph`` + ``PropagationNetwork`` (see their
docstrings), laid out for the GPU:

* relations are fixed-width slot tables (k nearest within the radius per receiver, -1 empty)
  straight from the batched neighbour search, object-object slots then hand-object slots of each
  object receiver: no flat edge list, no compaction (nonzero), no host synchronisation;
* edge features and the edge encoder are computed inside a kernel, per slot, together with the
  first relation layer's edge term W_e e + b of both leaf stages (``triton_kernels.edge_encode``);
* each leaf propagation step is one kernel for all relations (``triton_kernels.message_sum``)
  plus a few node-sized PyTorch ops (node MLP, sender/receiver projections);
* the cluster hierarchy has a static size (B * n_clusters clusters + one sink): relations from an
  empty cluster are sent to the sink, which no node reads, instead of compacting cluster ids.

The one synchronisation of a step reads the per-graph particle counts (they size the padded
tensors). Training keeps the flat-graph path (autograd through index_add). ``fused_supported``
says when this path applies; ``ParticleWorldModel.forward`` dispatches to it automatically.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from crosshand.learn.model import triton_kernels as tk
from crosshand.learn.model.batch import ParticleBatch
from crosshand.learn.model.clusters import clusters_padded
from crosshand.learn.model.graph_net import Hierarchy
from crosshand.learn.model.padded import PaddedLayout, graph_counts, padded_layout


@dataclass
class SlotGraph:
    """Graph of one fused step (N = No + Nh nodes, objects first; R = B * n_obj_max receiver rows).

    node_feat [N, Fn]; recv [R] int32 flat object of each row (-1 padding); send [R, 2k] int32 flat
    sender nodes (object slots, then hand slots; -1 empty); e_pre / e_post [R, 2k, H] edge terms of
    the pre / post propagators; hierarchy (static size, see module docstring) or None.
    """

    node_feat: torch.Tensor
    recv: torch.Tensor
    send: torch.Tensor
    e_pre: torch.Tensor
    e_post: torch.Tensor
    hierarchy: Hierarchy | None
    num_obj: int


def fused_supported(model, b: ParticleBatch) -> bool:
    """Whether the fused step applies: CUDA (or the Triton interpreter), float32 parameters and
    positions, no gradients wanted, dense neighbour search, no LayerNorm in the edge encoder,
    hidden size a power of two in [16, 128], the in-degree cap within the kernel's limit, sum aggregation."""
    cfg = model.cfg
    dev = b.obj_pos.device
    H = cfg.hidden
    return (getattr(model, "fused", True) and not torch.is_grad_enabled() and tk.available(dev)
            and (dev.type == "cuda" or tk.interpret_mode())
            and b.obj_pos.dtype == torch.float32 and model.hand_disp_scale.dtype == torch.float32
            and model.net.decoder[0].weight.dtype == torch.float32
            and cfg.neighbor_backend in ("auto", "dense") and not cfg.layer_norm
            and H in (16, 32, 64, 128) and cfg.max_neighbors <= tk.KNN_MAX_K
            and cfg.aggregation == "sum")  # the kernels sum a receiver's slots; mean runs the flat graph


def _storage_dtype(dev: torch.device) -> torch.dtype:
    if dev.type == "cuda" and torch.is_autocast_enabled("cuda") and torch.get_autocast_dtype("cuda") == torch.bfloat16:
        return torch.bfloat16
    return torch.float32


def _sizes(b: ParticleBatch) -> tuple[int, bool, int, bool, int]:
    """(n_obj_max, objects dense, n_hand_max, hands dense, max cluster label + 1) in one sync."""
    B = b.num_graphs
    vals = []
    for v in (b.obj_batch, b.hand_batch):
        c = graph_counts(v, B)
        ordered = (v[1:] >= v[:-1]).all() if v.numel() > 1 else torch.ones((), dtype=torch.bool, device=v.device)
        vals += [c.max() if c.numel() else c.new_zeros(()), c.min() if c.numel() else c.new_zeros(()), ordered.long()]
    vals.append(b.obj_cluster.max() + 1 if b.obj_cluster is not None and b.obj_cluster.numel() else vals[0].new_zeros(()))
    omax, omin, osorted, hmax, hmin, hsorted, ncl = torch.stack([x.long() for x in vals]).tolist()
    if not (osorted and hsorted):
        raise ValueError("obj_batch and hand_batch must be sorted ascending (points grouped by graph)")
    return omax, omax == omin, hmax, hmax == hmin, ncl


def static_hierarchy(obj_pos: torch.Tensor, gid: torch.Tensor, n_per_graph: int, num_graphs: int,
                     radius: float) -> Hierarchy:
    """Hierarchy with B * n_per_graph clusters (+1 sink) from global labels gid [No] = b * n + local.

    Equivalent to crosshand.learn.model.clusters.global_cluster_ids + all_pairs_within (which drop empty
    clusters): relations touching an empty cluster go to the sink node C - 1 instead.
    """
    dev, dt = obj_pos.device, obj_pos.dtype
    n, B = n_per_graph, num_graphs
    C = B * n + 1
    count = torch.zeros(C, device=dev, dtype=dt).index_add_(0, gid, torch.ones_like(obj_pos[:, 0]))
    centre = torch.zeros(C, 3, device=dev, dtype=dt).index_add_(0, gid, obj_pos) / count.clamp(min=1)[:, None]
    rel = (obj_pos - centre[gid]) / radius  # [No, 3]
    # ordered pairs a != c of one graph without a boolean mask (which would sync): c = a + 1 + t mod n
    sa = torch.arange(n, device=dev).repeat_interleave(n - 1)
    ra = (sa + 1 + torch.arange(n - 1, device=dev).repeat(n)) % n
    base = (torch.arange(B, device=dev) * n)[:, None]
    s = (base + sa).reshape(-1)  # [B * n * (n - 1)]
    r = (base + ra).reshape(-1)
    used = count > 0
    r = torch.where(used[s] & used[r], r, C - 1)
    rel_c = (centre[s] - centre[r]) / radius
    return Hierarchy(member_node=torch.arange(obj_pos.shape[0], device=dev), member_cluster=gid,
                     member_feat=torch.cat([rel, rel.norm(dim=1, keepdim=True)], 1),
                     edge_index=torch.stack([s, r]), edge_feat=torch.cat([rel_c, rel_c.norm(dim=1, keepdim=True)], 1),
                     num_clusters=C)


def _flat_senders(nbr: torch.Tensor, lay: PaddedLayout, offset: int) -> torch.Tensor:
    """Local slot table [B, n_q, k] (-1 empty) -> flat node indices [B * n_q, k] int32 (-1 empty)."""
    B, n_q, k = nbr.shape
    flat = nbr + (lay.ptr + offset)[:, None, None]
    return torch.where(nbr >= 0, flat, -1).to(torch.int32).reshape(B * n_q, k)


def build_slots(model, b: ParticleBatch, sizes: tuple | None = None) -> SlotGraph:
    """SlotGraph of a batch; sizes (from ``_sizes``) given: no host synchronisation at all."""
    from crosshand.learn.model.neighbors import knn_radius_padded

    cfg, net = model.cfg, model.net
    B = b.num_graphs
    dev = b.obj_pos.device
    No = b.obj_pos.shape[0]
    omax, odense, hmax, hdense, ncl = _sizes(b) if sizes is None else sizes
    lo = padded_layout(b.obj_batch, B, omax, odense)
    lh = padded_layout(b.hand_batch, B, hmax, hdense)
    obj = b.obj_pos
    hand_next = b.hand_pos + b.hand_disp
    K = cfg.max_neighbors
    Q = lo.pad(obj)
    nbr_oo = knn_radius_padded(Q, lo.counts, Q, lo.counts, cfg.radius_object, K, same_set=True)
    nbr_ho = knn_radius_padded(Q, lo.counts, lh.pad(hand_next), lh.counts, cfg.radius_hand, K)
    recv = lo.flat_of_pad.to(torch.int32)
    s_oo = _flat_senders(nbr_oo, lo, 0)
    s_ho = _flat_senders(nbr_ho, lh, No)
    send = torch.cat([s_oo, s_ho], 1).contiguous()  # [R, 2K]
    R, H = send.shape[0], cfg.hidden
    sdt = _storage_dtype(dev)
    e_pre = torch.empty(R, 2 * K, H, device=dev, dtype=sdt)
    e_post = torch.empty_like(e_pre)
    enc1, enc2 = net.edge_enc[0], net.edge_enc[2]
    post = net.post if net.post is not None else net.pre
    nodes = torch.cat([obj, b.hand_pos])  # sender positions by flat node index (objects, then hands)
    nodes_next = torch.cat([obj, hand_next])
    # W_e (W2 e1 + b2) + b_e = (W_e W2) e1 + (W_e b2 + b_e): the encoder's second layer folded into
    # each stage's edge projection (no nonlinearity between them without LayerNorm)
    w = [enc1.weight, enc1.bias]
    for lin in (net.pre.w_edge, post.w_edge):
        w += [lin.weight.float() @ enc2.weight.float(), lin.weight.float() @ enc2.bias.float() + lin.bias.float()]
    tk.edge_encode(obj, obj, obj, recv, s_oo, *w, e_pre, e_post, cfg.radius_object, 0, hand=False)
    tk.edge_encode(obj, nodes, nodes_next, recv, s_ho, *w, e_pre, e_post, cfg.radius_hand, K, hand=True)

    hierarchy = None
    if cfg.hierarchical:
        if b.obj_cluster is not None:
            n_c = max(1, ncl)
            local = b.obj_cluster
        else:
            n_c = max(1, min(cfg.n_clusters, omax))
            local = clusters_padded(Q, lo.valid, cfg.n_clusters).reshape(-1)[lo.pad_index]
        hierarchy = static_hierarchy(obj, b.obj_batch * n_c + local, n_c, B, cfg.radius_object)
    return SlotGraph(node_feat=model.node_features(b), recv=recv, send=send, e_pre=e_pre, e_post=e_post,
                     hierarchy=hierarchy, num_obj=No)


def _propagate(stage, h, p, e, g: SlotGraph, steps: int):
    if steps == 0:
        return p
    H = p.shape[1]
    n = g.num_obj  # receivers: the object nodes; hand nodes only send (graph_net.Propagator)
    w_sr = torch.cat([stage.w_send.weight, stage.w_recv.weight])  # [2H, H]
    lin = stage.rel_out[1]
    # node MLP first layer on cat[h, agg, p] split by blocks; its h part is constant over the steps
    l1, l2 = stage.node[0], stage.node[2]
    w_h, w_a, w_p = l1.weight[:, :H], l1.weight[:, H:2 * H], l1.weight[:, 2 * H:]
    base = F.linear(h[:n], w_h, l1.bias)  # [No, H]
    for _ in range(steps):
        sr = F.linear(p, w_sr)  # [N, 2H]: W_s p | W_r p
        agg = tk.message_sum(e, sr, g.recv, g.send, lin.weight, lin.bias, p.shape[0]).to(p.dtype)
        x = torch.relu(base + F.linear(agg[:n], w_a) + F.linear(p[:n], w_p))
        p = torch.cat([p[:n] + l2(x), p[n:]])
    return p


def run_slots(model, g: SlotGraph) -> torch.Tensor:
    """Normalised object displacement [No, 3] of a SlotGraph (PropagationNetwork.forward, fused)."""
    net, cfg = model.net, model.net.cfg
    h = net.node_enc(g.node_feat)
    p = _propagate(net.pre, h, h, g.e_pre, g, cfg.pre_steps)
    if cfg.hierarchical:
        p = p + net._cluster_stage(p, g.hierarchy)
    if net.post is not None:
        p = _propagate(net.post, h, p, g.e_post, g, cfg.post_steps)
    return net.decoder(p[:g.num_obj])


def fused_forward(model, b: ParticleBatch) -> torch.Tensor:
    return run_slots(model, build_slots(model, b))


_INPUTS = ("obj_pos", "obj_batch", "hand_pos", "hand_disp", "hand_batch", "obj_hist", "obj_cluster",
           "obj_base", "obj_prior")  # the model's base and prior-input displacements (physics_prior.py), node inputs
_GRAPH_CACHE_SIZE = 4


def graphed_forward(model, b: ParticleBatch) -> torch.Tensor:
    """fused_forward replayed from a CUDA graph: one launch instead of a few hundred.

    After the step's one synchronisation (particle counts) nothing in the fused step reads back
    from the GPU, so the whole step is captured once per input signature (tensor shapes and
    dtypes, padded sizes, autocast/TF32 state) and replayed with the inputs copied into the
    captured buffers. Weights are read at replay time, so training in between is seen. The first
    call of a signature runs eagerly (Triton autotuning, allocator warm-up), the second captures.
    Up to 4 signatures are kept per model (each holds its own memory pool).
    """
    sizes = _sizes(b)
    fields = {k: getattr(b, k) for k in _INPUTS if getattr(b, k) is not None}
    key = (sizes, b.num_graphs, tuple((k, tuple(v.shape), v.dtype) for k, v in fields.items()),
           torch.is_autocast_enabled("cuda"), torch.get_autocast_dtype("cuda"), torch.backends.cuda.matmul.allow_tf32)
    cache = model.__dict__.setdefault("_cuda_graphs", {})
    entry = cache.get(key)
    if entry is None:
        cache[key] = "warm"
        return run_slots(model, build_slots(model, b, sizes))
    if entry == "warm":
        static = {k: v.clone() for k, v in fields.items()}
        sb = b.replace(**static)
        stream = torch.cuda.Stream()
        stream.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(stream):  # one more eager run on the side stream, as capture wants
            run_slots(model, build_slots(model, sb, sizes))
        torch.cuda.current_stream().wait_stream(stream)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            out = run_slots(model, build_slots(model, sb, sizes))
        while len([v for v in cache.values() if v != "warm"]) >= _GRAPH_CACHE_SIZE:
            cache.pop(next(k for k, v in cache.items() if v != "warm"))
        entry = cache[key] = (static, graph, out)
    static, graph, out = entry
    for k, v in fields.items():
        static[k].copy_(v)
    graph.replay()
    return out.clone()
