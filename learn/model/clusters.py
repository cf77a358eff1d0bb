"""Clusters of object particles for the hierarchical (DPI-Net) propagation stage.

Cluster centres are chosen by farthest point sampling (FPS). The first centre is the particle
farthest from the object's centroid, so the choice depends on geometry only: it is invariant to
translating the scene and to permuting the particles (ties aside, which random sampling makes
measure-zero). Every particle then joins its nearest centre.

Two implementations of the same algorithm: ``fps_numpy`` (the fpsample library, one object at a
time, used when samples are prepared on the CPU) and ``fps_torch`` (all graphs of a batch at once,
used for GPU rollouts). Both return the same indices.
"""
from __future__ import annotations

import numpy as np
import torch


def _first_index(points: np.ndarray) -> int:
    return int(np.argmax(((points - points.mean(0)) ** 2).sum(1)))


def fps_numpy(points: np.ndarray, n: int) -> np.ndarray:
    """points [N, 3] -> indices [min(n, N)] of the FPS centres (deterministic)."""
    import fpsample

    points = np.ascontiguousarray(points, dtype=np.float32)
    n = min(int(n), points.shape[0])
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    if n == 1:
        return np.array([_first_index(points)], dtype=np.int64)
    return np.asarray(fpsample.fps_sampling(points, n, start_idx=_first_index(points)), dtype=np.int64)


def assign_numpy(points: np.ndarray, centres_idx: np.ndarray) -> np.ndarray:
    """Nearest centre of every point: [N] ints in [0, len(centres_idx))."""
    c = points[centres_idx]  # [M, 3]
    d = ((points[:, None, :] - c[None, :, :]) ** 2).sum(-1)  # [N, M]
    return np.argmin(d, axis=1).astype(np.int64)


def clusters_numpy(points: np.ndarray, n: int) -> np.ndarray:
    """Cluster label [N] in [0, min(n, N)) for one object's particles."""
    return assign_numpy(points, fps_numpy(points, n))


def fps_torch(padded: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    """Batched FPS. padded [B, N, 3], valid [B, N] bool -> centre indices [B, n] (local to each graph).

    Graphs with fewer than n valid points repeat their last centre (callers mask by count).
    """
    B, N, _ = padded.shape
    x = padded.float()
    cnt = valid.sum(1).clamp(min=1)  # [B]
    centroid = (x * valid[..., None]).sum(1) / cnt[:, None]  # [B, 3]
    d0 = ((x - centroid[:, None]) ** 2).sum(-1).masked_fill(~valid, -1.0)
    idx = torch.empty(B, n, dtype=torch.long, device=x.device)
    idx[:, 0] = torch.argmax(d0, dim=1)
    ar = torch.arange(B, device=x.device)
    min_d = torch.full((B, N), float("inf"), device=x.device).masked_fill(~valid, -1.0)
    for k in range(1, n):
        last = x[ar, idx[:, k - 1]]  # [B, 3]
        min_d = torch.minimum(min_d, ((x - last[:, None]) ** 2).sum(-1).masked_fill(~valid, -1.0))
        idx[:, k] = torch.argmax(min_d, dim=1)
    return idx


def clusters_padded(P: torch.Tensor, valid: torch.Tensor, n: int) -> torch.Tensor:
    """Cluster label of every point of padded graphs: P [B, n_max, 3], valid [B, n_max] -> [B, n_max] long.

    Labels lie in [0, min(n, count)) for each graph (padding rows get some label; ignore them).
    No host synchronisation: the FPS loop runs n - 1 times over all graphs at once.
    """
    B, nmax, _ = P.shape
    n_eff = min(n, nmax)
    counts = valid.sum(1)
    centres = fps_torch(P, valid, n_eff)  # [B, n_eff]
    C = torch.gather(P.float(), 1, centres[..., None].expand(-1, -1, 3))  # [B, n_eff, 3]
    # graphs with fewer points than n_eff: centres beyond the count are duplicates; hide them
    c_valid = torch.arange(n_eff, device=P.device)[None] < counts[:, None].clamp(max=n_eff)  # [B, n_eff]
    d = ((P.float()[:, :, None, :] - C[:, None, :, :]) ** 2).sum(-1)  # [B, n_max, n_eff]
    d = d.masked_fill(~c_valid[:, None, :], float("inf"))
    return torch.argmin(d, dim=2)


def clusters_torch(pos: torch.Tensor, batch: torch.Tensor, num_graphs: int, n: int) -> torch.Tensor:
    """Cluster label of every point, local to its graph: pos [N, 3], batch [N] sorted -> [N] long."""
    from crosshand.learn.model.padded import padded_layout

    lay = padded_layout(batch, num_graphs)
    labels = clusters_padded(lay.pad(pos), lay.valid, n)  # [B, n_max]
    return labels.reshape(-1)[lay.pad_index]


def global_cluster_ids(local: torch.Tensor, batch: torch.Tensor, num_graphs: int) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Local labels [N] -> (global label [N], cluster_batch [C], C) with clusters numbered graph by graph.

    Labels are compacted so that every cluster id in use has at least one member.
    """
    n_per_graph = torch.zeros(num_graphs, dtype=torch.long, device=local.device)
    n_per_graph.scatter_reduce_(0, batch, local + 1, reduce="amax", include_self=True)
    offset = torch.cumsum(n_per_graph, 0) - n_per_graph
    raw = offset[batch] + local
    total = int(n_per_graph.sum())
    used = torch.zeros(total, dtype=torch.bool, device=local.device)
    used[raw] = True
    remap = torch.cumsum(used.long(), 0) - 1
    cluster_batch_raw = torch.repeat_interleave(torch.arange(num_graphs, device=local.device), n_per_graph)
    return remap[raw], cluster_batch_raw[used], int(used.sum())
