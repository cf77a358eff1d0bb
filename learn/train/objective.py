"""The training objective on a ParticleBatch, per scene.

Scenes with correspondences: MSE of the normalised displacement, (1/N) sum_i |d_hat_i - d_i|^2 / s_o^2.
Scenes without: the predicted cloud against the measured next cloud, both in units of s_o,
by squared Chamfer or squared-cost Sinkhorn (learn/losses.py). Each scene weighs the same.
Metrics in SI units come with it (MSE in m^2, Chamfer in m).

Multi-step (unrolled) objective, for batches with K-1 future steps (loss.unroll = K): the model
is rolled out K steps from the window's frame under the recorded hand motion, each step fed the
model's own previous prediction (positions, history, the hand moved by its displacement), and
the loss is the mean of the K one-step losses, step j scoring the prediction of X_{t+j} against
the recorded frame (measured clouds: the observed cloud of t+j, by the set distance of the
one-step loss, so the rollout's drift against K observed frames is what is scored; learn/data/windows.py
draws their points). Gradients flow through the fed-back predictions (backpropagation through the
K steps), so the network is trained on the states its rollouts reach and is penalised for errors
that grow along them. With a first-step weight w (loss.first_step_weight) the mean is weighted,
(w L_0 + L_1 + ... + L_{K-1}) / (w + K - 1): w > 1 keeps more of the one-step accuracy, which the
plain mean trades for the later steps (w = 1: the plain mean).

Sampling-bias control variate (loss.sampling_debias), measured clouds: the set distance D between
a sparse draw of frame t's cloud and an independent draw of a later frame is not smallest at the
true motion. The nearest points of a sparse sampling of a convex surface lie inward of it (the
chord), and the lowest observed points have nothing below them, so the gradient at "nothing
moves" pulls the cloud inward and its bottom up (docs/results.md, Fig. 4); a model fitted to it
contracts a little every step, which its rollouts compound. With the batch's second draw R of frame
t, disjoint from the input X (b.obj_ref, learn/data/windows.py), g = dD(X, R)/dX estimates that
pull at the input (nothing moved between X and R, so g's expectation is the pull alone), and the
loss of a measured scene at every step j becomes

    D(X'_j, Y_{t+j}) - <g, X'_j - X>      (units of s; g held fixed, no gradient)

whose expected gradient at X'_j = X is the motion's pull less the sampling's, to first order in
the displacement. Without obj_ref (validation, loss.sampling_debias off) the loss is D alone.

Two further terms of the objective (loss config):
- curriculum (loss.unroll_after): while the run is in its first fraction, the loss is the one-step
  loss alone (one_step_only), the futures of the batch unused; the unrolled loss after it. The
  model first learns the one-step map the unrolled steps are made of, then its own rollouts.
- clean one-step term (loss.clean_one_step_weight = c): with input noise on, the total is
  L_unrolled + c L_clean, L_clean the one-step loss of the same window without the noise
  (b.obj_pos_clean): the plain one-step objective of DPI-Net alongside the unrolled one at weight
  c (c = 1: full weight). Without noise L_clean equals the first step's loss.
"""
from __future__ import annotations

import bisect

import torch

from crosshand.learn.losses import chamfer, pad_by_batch, sinkhorn_emd
from crosshand.learn.model.batch import ParticleBatch


def _scatter_mean(v: torch.Tensor, idx: torch.Tensor, n: int) -> torch.Tensor:
    s = torch.zeros(n, dtype=v.dtype, device=v.device).index_add_(0, idx, v)
    c = torch.bincount(idx, minlength=n).clamp(min=1).to(v.dtype)
    return s / c


def scene_losses(pred_norm: torch.Tensor, b: ParticleBatch, scale: torch.Tensor, no_corr: str = "sinkhorn",
                 sinkhorn_eps: float = 0.0) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """pred_norm [No, 3] (normalised displacement) -> (loss per scene [B], metrics per scene [B] in SI units)."""
    B = b.num_graphs
    pred = pred_norm.float()
    s = scale.float()
    corr = b.has_corr if b.has_corr is not None else torch.ones(B, dtype=torch.bool, device=pred.device)
    corr = corr.to(pred.device)
    loss = torch.zeros(B, device=pred.device)
    mse_m2 = torch.full((B,), float("nan"), device=pred.device)
    pm = corr[b.obj_batch]
    if bool(pm.any()):
        nm = corr[b.next_batch] if b.next_batch is not None else pm
        target = (b.obj_next[nm] - b.obj_pos[pm]).float() / s
        err = ((pred[pm] - target) ** 2).sum(1)
        per = _scatter_mean(err, b.obj_batch[pm], B)
        loss = torch.where(corr, per, loss)
        mse_m2 = torch.where(corr, per.detach() * s * s, mse_m2)
    # Chamfer (Euclidean, metres) on every scene; the no-correspondence loss on those without
    nb = b.next_batch if b.next_batch is not None else b.obj_batch
    # not detached: along an unrolled loss obj_pos is the model's own earlier prediction, and the set
    # distance of step j must reach the steps that led there (data tensors carry no gradient anyway)
    origin = b.obj_pos.float()
    X, mx = pad_by_batch((origin + pred * s), b.obj_batch, B)
    Y, my = pad_by_batch(b.obj_next.float(), nb, B)
    with torch.no_grad():
        cd_m = chamfer(X.detach(), Y, mx, my)
    if not bool(corr.all()):
        nc = ~corr
        Xn, Yn = X[nc] / s, Y[nc] / s
        lc = _set_distance(Xn, Yn, mx[nc], my[nc], no_corr, sinkhorn_eps)
        loss = loss.index_put((torch.nonzero(nc, as_tuple=True)[0],), lc)
    return loss, {"mse_m2": mse_m2, "chamfer_m": cd_m}


def _set_distance(X, Y, mx, my, no_corr: str, sinkhorn_eps: float) -> torch.Tensor:
    if no_corr == "chamfer":
        return chamfer(X, Y, mx, my, squared=True)
    return sinkhorn_emd(X, Y, mx, my, squared=True, eps=sinkhorn_eps or None)


def sampling_bias_gradient(b: ParticleBatch, scale: torch.Tensor, no_corr: str = "sinkhorn",
                           sinkhorn_eps: float = 0.0) -> torch.Tensor:
    """g [No, 3] (units of s; no gradient): dD(X, R)/dX of the loss's set distance between the input
    cloud X and the batch's second draw R of the same frame (b.obj_ref), on the scenes without
    correspondences; zero on the others (module docstring)."""
    if b.obj_ref is None:
        raise ValueError("the sampling-bias gradient needs batches with obj_ref (loss.sampling_debias)")
    B = b.num_graphs
    s = scale.float()
    corr = b.has_corr if b.has_corr is not None else torch.ones(B, dtype=torch.bool)
    nc = ~corr.to(b.obj_pos.device)
    if not bool(nc.any()):
        return torch.zeros(b.obj_pos.shape, dtype=torch.float32, device=b.obj_pos.device)
    with torch.enable_grad():
        X = (b.obj_pos.detach().float() / s).requires_grad_(True)
        Xp, mx = pad_by_batch(X, b.obj_batch, B)
        R, mr = pad_by_batch(b.obj_ref.detach().float() / s, b.obj_batch, B)
        (g,) = torch.autograd.grad(_set_distance(Xp[nc], R[nc], mx[nc], mr[nc], no_corr, sinkhorn_eps).sum(), X)
    return g * nc[b.obj_batch][:, None].to(g.dtype)


def in_one_step_phase(step: int, total_steps: int, unroll_after: float) -> bool:
    """Whether optimiser step `step` (0-based, of total_steps in the run) is in the curriculum's
    one-step part: its progress step / total_steps is below loss.unroll_after."""
    return step / total_steps < unroll_after


def one_step_phase_steps(first_step: int, total_steps: int, unroll_after: float) -> int:
    """How many of the steps first_step .. total_steps - 1 are in the one-step part (in_one_step_phase,
    the same float comparison the training loop makes). The phase is a prefix of the run (progress
    grows with the step), so its end is found by bisection."""
    end = bisect.bisect_left(range(total_steps), True,
                             key=lambda k: not in_one_step_phase(k, total_steps, unroll_after))
    return max(0, end - max(0, first_step))


def unrolled_loss(net, b: ParticleBatch, scale: torch.Tensor, no_corr: str = "sinkhorn",
                  sinkhorn_eps: float = 0.0, first_step_weight: float = 1.0, one_step_only: bool = False,
                  clean_weight: float = 0.0) -> torch.Tensor:
    """Scalar: the (first-step weighted) mean over the K steps of the batch-mean scene loss along
    the model's own rollout (module docstring); K = 1 + len(b.future_obj), the plain one-step loss
    without futures or with one_step_only (the weight then cancels); plus clean_weight x the
    one-step loss of the noise-free window when the batch carries it (b.obj_pos_clean)."""
    total = _multi_step_loss(net, b, scale, no_corr, sinkhorn_eps, first_step_weight, one_step_only)
    if clean_weight > 0.0:
        if b.obj_pos_clean is None:
            raise ValueError("clean_weight > 0 needs batches with obj_pos_clean (samples drawn with keep_clean)")
        clean = b.replace(obj_pos=b.obj_pos_clean, obj_hist=b.obj_hist_clean if b.obj_hist is not None else None,
                          future_obj=None, future_hand_disp=None, obj_base=None, obj_prior=None,
                          obj_pos_clean=None, obj_hist_clean=None, obj_ref=None)
        total = total + clean_weight * scene_losses(net(clean), clean, scale, no_corr, sinkhorn_eps)[0].mean()
    return total


def _multi_step_loss(net, b: ParticleBatch, scale: torch.Tensor, no_corr: str, sinkhorn_eps: float,
                     first_step_weight: float, one_step_only: bool) -> torch.Tensor:
    s = scale.float()
    g = sampling_bias_gradient(b, scale, no_corr, sinkhorn_eps) if b.obj_ref is not None else None
    start = b.obj_pos.float()

    def losses(pred: torch.Tensor, cur: ParticleBatch) -> torch.Tensor:
        """Batch mean of the scene losses of one step, less <g, X'_j - X> with a reference draw."""
        per = scene_losses(pred, cur, scale, no_corr, sinkhorn_eps)[0]
        if g is not None:
            moved = (cur.obj_pos.float() + pred.float() * s - start) / s  # X'_j - X, units of s
            per = per - torch.zeros_like(per).index_add_(0, b.obj_batch, (g * moved).sum(1))
        return per.mean()

    pred = net(b)
    first = losses(pred, b)
    if b.future_obj is None or one_step_only:
        return first
    total = first * first_step_weight
    steps = b.future_obj.shape[0]
    cur = b
    for j in range(steps):
        disp = pred.float() * scale.float()  # metres, with the gradient
        hist = cur.obj_hist
        if hist is not None:
            hist = torch.cat([disp[:, None].to(hist.dtype), hist[:, :-1]], 1)
        cur = cur.replace(obj_pos=cur.obj_pos + disp.to(cur.obj_pos.dtype), hand_pos=cur.hand_pos + cur.hand_disp,
                          hand_disp=b.future_hand_disp[j], obj_hist=hist, obj_next=b.future_obj[j], next_batch=None,
                          future_obj=None, future_hand_disp=None, obj_base=None,
                          obj_prior=None, obj_pos_clean=None, obj_hist_clean=None, obj_ref=None)
        pred = net(cur)
        total = total + losses(pred, cur)
    return total / (steps + first_step_weight)
