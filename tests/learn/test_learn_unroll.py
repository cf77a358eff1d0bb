"""Multi-step (unrolled) training windows and loss, and the GNS-style input noise."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.data.mixture import DataConfig, Mixture, SourceConfig
from crosshand.learn.data.synthetic import pushing_episodes
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.model import ParticleBatch, ParticleWorldModel, WorldModelConfig
from crosshand.learn.train.config import TrainConfig
from crosshand.learn.train.objective import scene_losses, unrolled_loss
from support.tolerance import rounding_atol


def test_windows_of_k_steps_carry_the_recorded_future():
    eps = pushing_episodes(2, seed=1)
    T = eps[0].num_frames
    ws = WindowSet(eps, history=1, unroll=4)
    assert len(ws) == 2 * (T - 4 - 1)  # t = 1 .. T-5: the last target X_{t+4} exists
    e, t = ws.index[-1]
    assert t + 4 == T - 1
    s = ws.sample(len(ws) - 1, SampleOptions(history=1, unroll=4))
    np.testing.assert_array_equal(s.future_obj, eps[e].obj[t + 2:t + 5])
    np.testing.assert_array_equal(s.future_hand_disp, eps[e].hand_disp[t + 1:t + 4])
    # rotated windows rotate the future with the present (about the same centre)
    r = ws.sample(len(ws) - 1, SampleOptions(history=1, unroll=4, rotate_z=True), np.random.default_rng(0))
    rel_rot = r.future_obj - r.obj_pos.mean(0)
    rel = s.future_obj - s.obj_pos.mean(0)
    np.testing.assert_allclose(np.linalg.norm(rel_rot, axis=-1), np.linalg.norm(rel, axis=-1), rtol=0,
                               atol=rounding_atol(np.float32, 0.1, 8))
    assert np.abs(rel_rot - rel).max() > 1e-3
    with pytest.raises(ValueError, match="built for 1"):
        WindowSet(eps).sample(0, SampleOptions(unroll=2))


def _model():
    torch.manual_seed(0)
    cfg = WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4, hidden=32, history=1)
    m = ParticleWorldModel(cfg).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    torch.nn.init.normal_(m.net.decoder[-1].weight, std=0.3)  # predictions visibly off the data
    return m


def test_unrolled_loss_is_the_mean_of_one_step_losses_along_the_own_rollout():
    """Computed by hand: K separate one-step batches, each built from the recorded episode frames
    (hand at t+j from the file, not by summing displacements) with the object and its history
    replaced by the model's previous predictions, and the normalised MSE to the recorded frame."""
    K = 3
    eps = pushing_episodes(2, seed=3)
    ws = WindowSet(eps, history=1, unroll=K)
    rows = [5, len(ws) - 1, 11]
    opts = SampleOptions(history=1, unroll=K, n_clusters=4)
    b = collate([ws.sample(i, opts) for i in rows])
    to64 = {k: getattr(b, k).double() for k in ("obj_pos", "hand_pos", "hand_disp", "obj_hist", "obj_next",
                                                   "future_hand_disp", "future_obj")}
    b = b.replace(**to64)
    m = _model()
    s = float(m.obj_disp_scale)
    got = unrolled_loss(m, b, m.obj_disp_scale, "chamfer")

    losses = []
    obj = b.obj_pos.clone()
    hist = b.obj_hist.clone()
    for j in range(K):
        hand = torch.cat([torch.from_numpy(eps[ws.index[i][0]].hand[ws.index[i][1] + j]).double() for i in rows])
        disp = torch.cat([torch.from_numpy(eps[ws.index[i][0]].hand_disp[ws.index[i][1] + j]).double() for i in rows])
        true = torch.cat([torch.from_numpy(eps[ws.index[i][0]].obj[ws.index[i][1] + j + 1]).double() for i in rows])
        one = ParticleBatch(obj, b.obj_batch, hand, disp, b.hand_batch, b.num_graphs, obj_hist=hist,
                            obj_cluster=b.obj_cluster)
        pred = obj + m(one) * s
        per_scene = [((pred - true)[b.obj_batch == k] ** 2).sum(1).mean() / s ** 2 for k in range(b.num_graphs)]
        losses.append(torch.stack(per_scene).mean())
        hist = torch.cat([(pred - obj)[:, None], hist[:, :-1]], 1)
        obj = pred
    want = torch.stack(losses).mean()
    # the hand positions differ by float32 rounding (file frame vs frame + displacement, ~0.1 m);
    # through the network that is far below the 1e-6 relative bound used here (measured ~1e-12)
    assert abs(got.item() - want.item()) <= 1e-6 * want.item()
    # a first-step weight w: (w L_0 + L_1 + L_2) / (w + 2), the same per-step losses (same bound)
    weighted = unrolled_loss(m, b, m.obj_disp_scale, "chamfer", first_step_weight=3.0)
    want_w = (3.0 * losses[0] + losses[1] + losses[2]) / 5.0
    assert abs(weighted.item() - want_w.item()) <= 1e-6 * want_w.item()
    assert abs(weighted.item() - want.item()) > 1e-3 * want.item()  # the weight changes the value
    # not the one-step loss, and not the loss of rollouts on the recorded states (teacher forcing)
    one_step = scene_losses(m(b), b, m.obj_disp_scale, "chamfer")[0].mean()
    assert abs(got.item() - one_step.item()) > 1e-3 * want.item()
    one_ws = WindowSet(eps, history=1)
    where = {(int(e), int(t)): i for i, (e, t) in enumerate(one_ws.index)}
    teacher = []
    for j in range(K):  # one-step losses on the recorded states t+j (what the unroll must differ from)
        tb = collate([one_ws.sample(where[(int(ws.index[i][0]), int(ws.index[i][1]) + j)],
                                    SampleOptions(history=1, n_clusters=4)) for i in rows])
        tb = tb.replace(obj_pos=tb.obj_pos.double(), hand_pos=tb.hand_pos.double(), hand_disp=tb.hand_disp.double(),
                        obj_hist=tb.obj_hist.double(), obj_next=tb.obj_next.double(), obj_cluster=b.obj_cluster)
        teacher.append(scene_losses(m(tb), tb, m.obj_disp_scale, "chamfer")[0].mean())
    assert abs(got.item() - torch.stack(teacher).mean().item()) > 1e-3 * want.item()
    # gradients reach the network through the fed-back predictions
    got.backward()
    assert all(p.grad is None or torch.isfinite(p.grad).all() for p in m.parameters())


def test_unrolled_loss_of_one_step_is_the_one_step_loss():
    eps = pushing_episodes(1, seed=2)
    b = collate([WindowSet(eps, history=1).sample(i, SampleOptions(history=1, n_clusters=4)) for i in (2, 6)])
    b = b.replace(obj_pos=b.obj_pos.double(), hand_pos=b.hand_pos.double(), hand_disp=b.hand_disp.double(),
                  obj_hist=b.obj_hist.double(), obj_next=b.obj_next.double())
    m = _model()
    assert b.future_obj is None
    got = unrolled_loss(m, b, m.obj_disp_scale).detach()
    want = scene_losses(m(b), b, m.obj_disp_scale)[0].mean().detach()
    # the same float64 operations on the same inputs, possibly in another reduction order: a few
    # ulps of a mean over O(100) terms (1e-12 relative is ~5000 ulps of float64, far below any
    # difference a wrong loss would make)
    assert abs(float(got) - float(want)) <= 1e-12 * abs(float(want))


def test_input_noise_has_the_stated_std_and_a_consistent_history():
    """X_t gets noise of std sigma per coordinate; the history is the difference of the perturbed
    frames, so walking back along it reaches X_{t-k} perturbed by the first walk step only
    (std sigma / sqrt(k+1)); the target is not perturbed."""
    sigma, k = 2e-4, 3
    eps = pushing_episodes(1, seed=5)
    ws = WindowSet(eps, history=k)
    opts = SampleOptions(history=k, noise_std=sigma)
    clean = ws.sample(4, SampleOptions(history=k))
    rng = np.random.default_rng(0)
    pos_noise, first, hist_noise = [], [], []
    for _ in range(200):
        s = ws.sample(4, opts, rng)
        np.testing.assert_array_equal(s.obj_next, clean.obj_next)
        pos_noise.append(s.obj_pos - clean.obj_pos)
        hist_noise.append(s.obj_hist - clean.obj_hist)
        first.append((s.obj_pos - s.obj_hist.sum(1)) - (clean.obj_pos - clean.obj_hist.sum(1)))
    n = np.asarray(pos_noise).ravel()
    # sample std of N normal values: relative standard error 1/sqrt(2N) (N ~ 2e4 here: 0.5%); 4 of them
    rel = 4 / np.sqrt(2 * n.size)
    assert abs(n.std() / sigma - 1) < rel and abs(n.mean()) < 4 * sigma / np.sqrt(n.size)
    step = sigma / np.sqrt(k + 1)
    assert abs(np.asarray(first).std() / step - 1) < rel
    assert abs(np.asarray(hist_noise).std() / step - 1) < rel
    # successive walk steps are independent: the history noises are uncorrelated
    h = np.asarray(hist_noise)
    assert abs(np.corrcoef(h[..., 0, 0].ravel(), h[..., 1, 0].ravel())[0, 1]) < 0.1


def test_noise_is_training_only_and_options_are_checked():
    eps = pushing_episodes(4, seed=6)
    cfg = DataConfig(sources=[SourceConfig(path="mem", domain="sim")], history=1, noise_std=1e-4, val_fraction=0.25)
    mix = Mixture(cfg, episodes_by_source=[eps], unroll=2)
    assert mix.train_opts.noise_std == 1e-4 and mix.eval_opts.noise_std == 0.0
    assert mix.train_sets[0].unroll == 2 and mix.val_sets[0].unroll == 1
    assert mix.train_sample(mix.sampler.epoch(0)[0]).future_obj.shape[0] == 1
    with pytest.raises(ConfigError, match="noise_std"):
        DataConfig(sources=[SourceConfig(path="mem")], noise_std=-1.0).validate()
    tc = TrainConfig(data=DataConfig(sources=[SourceConfig(path="mem")]))
    tc.loss.unroll = 0
    with pytest.raises(ConfigError, match="loss.unroll"):
        tc.validate()
    tc.loss.unroll, tc.loss.first_step_weight = 3, 0.0
    with pytest.raises(ConfigError, match="loss.first_step_weight"):
        tc.validate()
