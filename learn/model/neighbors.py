"""Radius neighbourhoods for batched particle graphs, without compiled graph libraries.

Many graphs are handled as one flat point set with a batch vector (graph id per point, sorted
ascending). Two interchangeable back ends return the same edge set:

* ``kdtree`` (CPU): one scipy cKDTree over all graphs at once. Graph b is shifted along x by
  ``b * spacing`` with ``spacing = span_x + 2 r + 1``, so points of different graphs are always
  further apart than r and a single tree query never mixes graphs (no per-graph Python loop).
* ``dense`` (GPU): graphs padded to [B, n_max, 3], every query against every reference of its
  graph in one batched computation (``knn_radius_padded``): a fused Triton kernel on CUDA, exact
  squared distances + top-k elsewhere. For a few hundred particles per graph this is one or a few
  large kernels, which is what a GPU wants; the fixed-width result (k slots per query, -1 empty)
  is also the layout of the fused inference step (fused.py).

With ``max_neighbors`` each query keeps only its k nearest neighbours inside the radius (DPI-Net
caps the in-degree the same way, which bounds the edge count for dense regions).
"""
from __future__ import annotations

import numpy as np
import torch

def _ptr(batch: torch.Tensor, num_graphs: int) -> tuple[torch.Tensor, torch.Tensor]:
    """batch [N] sorted -> (counts [B], ptr [B+1]) with ptr[b] the first index of graph b."""
    counts = torch.bincount(batch, minlength=num_graphs)
    ptr = torch.zeros(num_graphs + 1, dtype=torch.long, device=batch.device)
    ptr[1:] = torch.cumsum(counts, 0)
    return counts, ptr


def _check_sorted(batch: torch.Tensor, name: str) -> None:
    if batch.numel() > 1 and bool((batch[1:] < batch[:-1]).any()):
        raise ValueError(f"{name} must be sorted ascending (points grouped by graph)")


def radius_edges(query: torch.Tensor, query_batch: torch.Tensor, ref: torch.Tensor, ref_batch: torch.Tensor,
                 radius: float, max_neighbors: int | None = None, same_set: bool = False,
                 num_graphs: int | None = None, backend: str = "auto") -> tuple[torch.Tensor, torch.Tensor]:
    """Pairs (ref j, query i) of the same graph with |ref_j - query_i| <= radius.

    query [Nq, 3], query_batch [Nq]; ref [Nr, 3], ref_batch [Nr]; both batch vectors sorted.
    same_set: query and ref are the same points; self pairs (i, i) are dropped.
    Returns (ref_index [E], query_index [E]) as long tensors on the query's device, sorted by
    query index (and by distance within a query when max_neighbors is set).
    """
    _check_sorted(query_batch, "query_batch")
    _check_sorted(ref_batch, "ref_batch")
    if num_graphs is None:
        num_graphs = int(max(query_batch.max().item() if query_batch.numel() else -1,
                             ref_batch.max().item() if ref_batch.numel() else -1)) + 1
    if backend == "auto":
        backend = "dense" if query.is_cuda else "kdtree"
    if query.shape[0] == 0 or ref.shape[0] == 0:
        empty = torch.zeros(0, dtype=torch.long, device=query.device)
        return empty, empty.clone()
    if backend == "kdtree":
        return _radius_kdtree(query, query_batch, ref, ref_batch, radius, max_neighbors, same_set)
    if backend == "dense":
        return _radius_dense(query, query_batch, ref, ref_batch, radius, max_neighbors, same_set, num_graphs)
    raise ValueError(f"unknown neighbour backend {backend!r}; known: auto, kdtree, dense")


def _radius_kdtree(query, query_batch, ref, ref_batch, radius, max_neighbors, same_set):
    from scipy.spatial import cKDTree

    q = query.detach().cpu().double().numpy()
    r = ref.detach().cpu().double().numpy()
    qb = query_batch.cpu().numpy()
    rb = ref_batch.cpu().numpy()
    lo = min(q[:, 0].min(), r[:, 0].min())
    hi = max(q[:, 0].max(), r[:, 0].max())
    spacing = (hi - lo) + 2.0 * radius + 1.0
    q = q.copy()
    r = r.copy()
    q[:, 0] += qb * spacing
    r[:, 0] += rb * spacing
    tree = cKDTree(r)
    if max_neighbors is None:
        pairs = cKDTree(q).sparse_distance_matrix(tree, radius, output_type="ndarray")
        qi, rj, d = pairs["i"], pairs["j"], pairs["v"]
        if same_set:
            keep = qi != rj
            qi, rj, d = qi[keep], rj[keep], d[keep]
        order = np.lexsort((rj, qi))
        qi, rj = qi[order], rj[order]
    else:
        k = max_neighbors + (1 if same_set else 0)
        k = min(k, r.shape[0])
        d, j = tree.query(q, k=k, distance_upper_bound=radius * (1 + 1e-12))
        d = d.reshape(q.shape[0], k)
        j = j.reshape(q.shape[0], k)
        qi = np.repeat(np.arange(q.shape[0]), k).reshape(q.shape[0], k)
        valid = np.isfinite(d)
        if same_set:
            valid &= j != qi
        # keep at most max_neighbors per query (the self pair, if present, was among the k)
        rank = np.cumsum(valid, axis=1)
        valid &= rank <= max_neighbors
        qi, rj = qi[valid], j[valid]
    dev = query.device
    return torch.as_tensor(rj, dtype=torch.long, device=dev), torch.as_tensor(qi, dtype=torch.long, device=dev)


def knn_radius_padded(q: torch.Tensor, nq: torch.Tensor, r: torch.Tensor, nr: torch.Tensor, radius: float, k: int,
                      same_set: bool = False) -> torch.Tensor:
    """The k nearest references within radius of every query, all graphs at once, fixed width.

    q [B, n_q, 3], r [B, n_r, 3] padded graphs with valid counts nq, nr [B] -> [B, n_q, k] long:
    local index (in the graph) of the k nearest references with |r_j - q_i|^2 <= radius^2, nearest
    first, -1 in empty slots and in padding rows. same_set: q and r are the same points; i != j.
    No host synchronisation. On CUDA a fused Triton kernel (triton_kernels.knn_radius) when
    available and the graphs are small enough for its register tile; otherwise exact squared
    distances [B, n_q, n_r] (coordinate by coordinate, no matmul expansion: it loses precision for
    close points) and a top-k.
    """
    from crosshand.learn.model import triton_kernels as tk

    B, n_q, _ = q.shape
    n_r = r.shape[1]
    k = int(k)
    if (q.is_cuda or tk.interpret_mode()) and tk.available(q.device) and k <= tk.KNN_MAX_K and n_r <= tk.KNN_MAX_REF:
        out = tk.knn_radius(q, nq, r, nr, radius, k, same_set).long()
        q_ok = torch.arange(n_q, device=q.device)[None, :, None] < nq[:, None, None]
        return out.masked_fill(~q_ok, -1)
    dt = torch.promote_types(q.dtype, torch.float32)
    d2 = torch.zeros(B, n_q, n_r, dtype=dt, device=q.device)
    for c in range(3):  # [B, n_q, n_r] per coordinate: no [B, n_q, n_r, 3] intermediate
        d2.add_((q[:, :, None, c].to(dt) - r[:, None, :, c].to(dt)) ** 2)
    far = torch.arange(n_r, device=q.device)[None, None, :] >= nr[:, None, None]
    far = far | (torch.arange(n_q, device=q.device)[None, :, None] >= nq[:, None, None])
    if same_set:
        far = far | torch.eye(n_q, n_r, dtype=torch.bool, device=q.device)[None]
    d2 = d2.masked_fill(far | (d2 > radius * radius), float("inf"))
    kk = min(k, n_r)
    if kk < n_r:
        dk, jk = torch.topk(d2, kk, dim=2, largest=False, sorted=True)
    else:
        dk, jk = torch.sort(d2, dim=2, stable=True)
    jk = jk.masked_fill(~torch.isfinite(dk), -1)
    if kk < k:
        jk = torch.cat([jk, jk.new_full((B, n_q, k - kk), -1)], 2)
    return jk


def _radius_dense(query, query_batch, ref, ref_batch, radius, max_neighbors, same_set, num_graphs):
    from crosshand.learn.model.padded import batch_sizes, padded_layout

    (nq_max, q_dense, _), (nr_max, r_dense, _) = batch_sizes(query_batch, ref_batch, num_graphs=num_graphs)
    lq = padded_layout(query_batch, num_graphs, nq_max, q_dense)
    lr = padded_layout(ref_batch, num_graphs, nr_max, r_dense)
    k = nr_max if max_neighbors is None else min(int(max_neighbors), nr_max)
    nbr = knn_radius_padded(lq.pad(query), lq.counts, lr.pad(ref), lr.counts, radius, k, same_set)  # [B, nq, k]
    # flat edges, receiver-major and nearest first within a receiver (nonzero is row-major)
    row, slot = torch.nonzero(nbr.reshape(num_graphs * nq_max, k) >= 0, as_tuple=True)
    j = nbr.reshape(-1, k)[row, slot]
    qi = lq.flat_of_pad[row]
    rj = lr.ptr[row // nq_max] + j
    return rj, qi


def all_pairs_within(batch: torch.Tensor, num_graphs: int, include_self: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """All ordered pairs (j, i) of items in the same graph; batch [N] sorted. Used for cluster graphs."""
    counts, ptr = _ptr(batch, num_graphs)
    per_item = counts[batch]  # [N] partners of each item (itself included)
    i = torch.repeat_interleave(torch.arange(batch.shape[0], device=batch.device), per_item)
    # position of each pair inside its item's block -> partner index ptr[g] + k
    block_start = torch.cumsum(per_item, 0) - per_item
    k = torch.arange(i.shape[0], device=batch.device) - block_start[i]
    j = ptr[batch[i]] + k
    if not include_self:
        keep = i != j
        i, j = i[keep], j[keep]
    return j, i
