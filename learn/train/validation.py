"""One-step validation per domain, the "nothing moves" reference, and the checkpoint-selection metric.

Per domain d (sim, real) and overall: the loss (normalised units), MSE [m^2] (correspondence data)
and Chamfer [m], and the same for the "nothing moves" prediction (zero displacement) as a
reference a learning model must go below. The domains are reported separately because their
errors are in different units (a measured cloud has no correspondences, so no MSE, and its
Chamfer floor is the observation noise).

Checkpoint selection (TrainConfig.select_on, "auto"): the best checkpoint is the one with the
lowest validation error **of the target domain** in its own units: the measured domain's Chamfer
[m] when the run trains on measured data (co-training: a mixed loss would change scale with the
ratio), else the overall loss. `[<domain>_]rollout<H>_<mse|chamfer>` selects on the validation
episodes' H-step open-loop rollout error instead, computed after every epoch as the evaluation
reports it (rollout_selection.py).

Under DDP each rank sums its windows' finite values and counts per (domain, metric) in one
float64 vector; the all_reduce of that vector gives every rank the means over all ranks' windows.
"""
from __future__ import annotations

import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.data.mixture import DOMAINS, Mixture
from crosshand.learn.train.objective import scene_losses
from crosshand.learn.train.rollout_selection import parse_rollout_selection

_METRICS = ("loss", "mse_m2", "chamfer_m")
SELECT_CHOICES = ("auto", "loss") + tuple(f"{d}_{m}" for d in DOMAINS for m in _METRICS)


def selection_key(select_on: str, mixture: Mixture) -> str:
    """The metrics-line key that picks the best checkpoint (module docstring)."""
    if (rollout := parse_rollout_selection(select_on)) is not None:
        return rollout.key
    if select_on not in SELECT_CHOICES:
        raise ConfigError(f"select_on {select_on!r}; known: {', '.join(SELECT_CHOICES)}, "
                          f"[<domain>_]rollout<H>_<mse|chamfer> (e.g. rollout10_mse)")
    if select_on == "loss":
        return "val_loss"
    if select_on != "auto":
        return f"val_{select_on}"
    has_real_val = any(s.domain == "real" and len(v) for s, v in zip(mixture.sources, mixture.val_sets))
    return "val_real_chamfer_m" if has_real_val else "val_loss"


@torch.no_grad()
def validate(model, mixture: Mixture, rows, device: torch.device, loss_cfg, batch_size: int, amp_context,
             loader, ctx=None) -> dict:
    """{"val_windows", "val_loss", "val_<domain>_<metric>", "ref_<...>" (nothing moves)}; None where no value."""
    from crosshand.learn.train.distributed import all_reduce_sum

    model.eval()
    D, M = len(DOMAINS), 2 * len(_METRICS)  # model metrics, then the nothing-moves reference
    sums = torch.zeros(D, M, dtype=torch.float64)
    counts = torch.zeros(D, M, dtype=torch.float64)
    windows = torch.zeros(D, dtype=torch.float64)
    for b in loader(mixture.val_sample, rows, batch_size, 0):
        b = b.to(device)
        with amp_context:
            pred = model(b)
        scale = model.obj_disp_scale
        loss, m = scene_losses(pred, b, scale, loss_cfg.no_correspondence, loss_cfg.sinkhorn_eps)
        ref_loss, ref = scene_losses(torch.zeros_like(pred, dtype=torch.float32), b, scale, loss_cfg.no_correspondence,
                                     loss_cfg.sinkhorn_eps)
        vals = torch.stack([loss.float(), m["mse_m2"].float(), m["chamfer_m"].float(), ref_loss.float(),
                            ref["mse_m2"].float(), ref["chamfer_m"].float()], 1).double().cpu()  # [B, M]
        dom = torch.tensor([DOMAINS.index(x["domain"]) for x in b.meta])
        finite = torch.isfinite(vals)
        sums.index_add_(0, dom, torch.where(finite, vals, torch.zeros_like(vals)))
        counts.index_add_(0, dom, finite.double())
        windows.index_add_(0, dom, torch.ones(len(dom), dtype=torch.float64))
    flat = torch.cat([sums.flatten(), counts.flatten(), windows])
    if ctx is not None:
        flat = all_reduce_sum(ctx, flat)
    sums, counts, windows = flat[:D * M].view(D, M), flat[D * M:2 * D * M].view(D, M), flat[2 * D * M:]

    def mean(s, c):
        return float(s / c) if float(c) > 0 else None

    tot_s, tot_c = sums.sum(0), counts.sum(0)
    out = {"val_windows": int(windows.sum())}
    for j, name in enumerate(_METRICS):
        out[f"val_{name}"] = mean(tot_s[j], tot_c[j])
        out[f"ref_{name}"] = mean(tot_s[j + 3], tot_c[j + 3])
    for d, dom_name in enumerate(DOMAINS):
        if windows[d] > 0:
            for j, name in enumerate(_METRICS):
                out[f"val_{dom_name}_{name}"] = mean(sums[d, j], counts[d, j])
                out[f"ref_{dom_name}_{name}"] = mean(sums[d, j + 3], counts[d, j + 3])
    return out
