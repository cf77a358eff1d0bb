"""Multi-step (unrolled) training on measured clouds: windows of observed future frames and the
K-step set-distance loss along the model's own rollout (learn/data/windows.py, learn/train/objective.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.core.errors import ConfigError
from crosshand.learn.data.episodes import Episode
from crosshand.learn.data.mixture import DataConfig, Mixture, SourceConfig
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.train.objective import unrolled_loss
from support.tolerance import rounding_atol

V = np.array([1.0e-3, -0.5e-3, 0.25e-3])  # m per frame: the cloud's constant velocity
SPACING = 0.02  # m between neighbouring cloud points, far more than K |bias| (nearest stays the same point)


def _moving_cloud(T: int = 12, seed: int = 0, name: str = "real-000.h5") -> Episode:
    """A measured episode (no correspondences) whose cloud translates by V every frame; the points of a
    frame are shuffled (a camera's order), so only a set distance can compare two frames."""
    rng = np.random.default_rng(seed)
    g = np.arange(4) * SPACING
    base = np.stack(np.meshgrid(g, g, g[:2], indexing="ij"), -1).reshape(-1, 3)  # 32 points
    obj = np.stack([rng.permutation(base + t * V) for t in range(T)]).astype(np.float32)
    hand = np.stack([np.full((5, 3), 1.0) + t * 1e-3 for t in range(T)]).astype(np.float32)  # far away, moving
    return Episode(hand=hand, obj=obj, hand_disp=np.diff(hand, axis=0), domain="real", embodiment="human",
                   task="plasticine", has_correspondence=False, name=name)


class ConstantDisplacement(torch.nn.Module):
    """A stand-in network: every object point moves by d metres per step (normalised by scale s)."""

    def __init__(self, d: np.ndarray, s: float):
        super().__init__()
        self.d = torch.tensor(d / s, dtype=torch.float64)

    def forward(self, b):
        return self.d.expand(b.obj_pos.shape[0], 3)


def _batch(K: int, rows=(0, 3), resample: int = 0):
    ws = WindowSet([_moving_cloud()], history=1, unroll=K)
    opts = SampleOptions(history=1, unroll=K, resample_points=resample)
    b = collate([ws.sample(i, opts, np.random.default_rng(i)) for i in rows])
    return b.replace(obj_pos=b.obj_pos.double(), obj_next=b.obj_next.double(), future_obj=b.future_obj.double(),
                     hand_pos=b.hand_pos.double(), hand_disp=b.hand_disp.double(),
                     future_hand_disp=b.future_hand_disp.double(), obj_hist=b.obj_hist.double())


def test_measured_windows_carry_observed_future_frames():
    ep = _moving_cloud()
    ws = WindowSet([ep], history=1, unroll=4)
    assert len(ws) == ep.num_frames - 4 - 1
    e, t = ws.index[-1]
    s = ws.sample(len(ws) - 1, SampleOptions(history=1, unroll=4))
    np.testing.assert_array_equal(s.future_obj, ep.obj[t + 2:t + 5])
    # resampled: n points per future frame, each drawn from that frame, independently of the others
    r = ws.sample(len(ws) - 1, SampleOptions(history=1, unroll=4, resample_points=10), np.random.default_rng(1))
    assert r.future_obj.shape == (3, 10, 3) and r.obj_pos.shape == (10, 3)
    for j in range(3):
        frame = {tuple(p) for p in ep.obj[t + 2 + j].tolist()}
        assert all(tuple(p) in frame for p in r.future_obj[j].tolist())
    orders = [np.argsort(np.linalg.norm(r.future_obj[j] - (t + 2 + j) * V, axis=1)) for j in range(3)]
    rel = [r.future_obj[j][o] - (t + 2 + j) * V for j, o in enumerate(orders)]
    assert not np.allclose(rel[0], rel[1])  # not the same points shifted: a fresh draw per frame
    with pytest.raises(ValueError, match="random generator"):
        ws.sample(0, SampleOptions(history=1, unroll=4, resample_points=10))


@pytest.mark.parametrize("no_corr,resample", [("chamfer", 0), ("sinkhorn", 0), ("chamfer", 32)])
def test_k_step_loss_is_zero_for_the_true_motion_and_grows_with_a_bias(no_corr, resample):
    """Squared set distance, in units of s: the true model (V per step) gives 0 at every step (also
    with every frame's 32 points redrawn, which permutes them independently per frame). A
    model biased by delta per step is k delta off after k steps; with |k delta| << SPACING every
    point's nearest target is its own point, so the squared Chamfer is 2 k^2 |delta|^2 / s^2 (both
    directions) and the squared-cost transport cost k^2 |delta|^2 / s^2 (a bijection, once), and the
    K-step loss is their mean over k = 1..K."""
    K, s = 4, 1e-3
    b = _batch(K, resample=resample)
    scale = torch.tensor(s, dtype=torch.float64)
    exact = unrolled_loss(ConstantDisplacement(V, s), b, scale, no_corr)
    # the loss is computed in float32 (objective.scene_losses) on coordinates < 0.08 m = 80 units of s:
    # a point's offset from its target carries a few roundings of 80 per coordinate (the stored start
    # and target frames, the division by s, the step's addition: 4)
    err = rounding_atol(np.float32, 0.08 / s, 4)
    per_set = 2.0 if no_corr == "chamfer" else 1.0
    assert abs(float(exact)) <= per_set * 3 * err ** 2
    delta = np.array([2e-4, 0.0, -1e-4])
    biased = unrolled_loss(ConstantDisplacement(V + delta, s), b, scale, no_corr)
    want = per_set * np.mean([(k * np.linalg.norm(delta) / s) ** 2 for k in range(1, K + 1)])
    # |k delta / s + e|^2 - |k delta / s|^2 <= 2 |k delta / s| |e| + |e|^2 with |e| <= sqrt(3) err
    atol = per_set * (2 * K * np.linalg.norm(delta) / s * np.sqrt(3) * err + 3 * err ** 2)
    # Sinkhorn is entropic: its plan is near, not exactly, the identity matching (2% allowed); a wrong
    # unroll (targets of the wrong frame, no feedback of the prediction) is off by |V| / |delta| ~ 5x
    rtol = 0.0 if no_corr == "chamfer" else 2e-2
    assert abs(float(biased) - want) <= atol + rtol * want
    one_step = per_set * (np.linalg.norm(delta) / s) ** 2
    assert float(biased) > 2 * one_step  # the error accumulated over the rollout is what is penalised


def test_mixture_builds_k_step_windows_of_measured_sources():
    eps = [_moving_cloud(seed=i, name=f"real-{i:03d}.h5") for i in range(4)]
    cfg = DataConfig(sources=[SourceConfig(path="mem", domain="real")], history=1, val_fraction=0.0, resample_points=8)
    mix = Mixture(cfg, episodes_by_source=[eps], unroll=3)
    s = mix.train_sample(mix.sampler.epoch(0)[0])
    assert s.future_obj.shape == (2, 8, 3) and s.future_hand_disp.shape == (2, 5, 3) and not s.has_corr


class LearnedDisplacement(torch.nn.Module):
    """One learned displacement p (units of s) for every point and step."""

    def __init__(self, p: np.ndarray):
        super().__init__()
        self.p = torch.nn.Parameter(torch.tensor(p, dtype=torch.float64))

    def forward(self, b):
        return self.p.expand(b.obj_pos.shape[0], 3)


def test_k_step_set_distance_backpropagates_through_the_fed_back_positions():
    """After k steps the cloud is k (p - V/s) off, so the squared Chamfer of step k is
    2 k^2 |p - V/s|^2 and its gradient in p is 4 k^2 (p - V/s): k^2, not k, because the step-k
    position is the sum of the k predictions. A loss that cut the gradient at the fed-back
    positions would give 4 k (p - V/s)."""
    K, s = 4, 1e-3
    b = _batch(K)
    off = np.array([0.2, 0.0, -0.1])  # units of s
    net = LearnedDisplacement(V / s + off)
    unrolled_loss(net, b, torch.tensor(s, dtype=torch.float64), "chamfer").backward()
    want = np.mean([4 * k ** 2 for k in range(1, K + 1)]) * off
    truncated = np.mean([4 * k for k in range(1, K + 1)]) * off
    # float32 loss (objective.scene_losses): offsets of 80 units carry a few roundings (as above)
    err = rounding_atol(np.float32, 0.08 / s, 4)
    np.testing.assert_allclose(net.p.grad.numpy(), want, rtol=0, atol=8 * K * err)
    assert np.abs(want - truncated).max() > 100 * 8 * K * err


def _static_sphere(n_points: int = 2000, T: int = 6) -> Episode:
    """A measured episode of a cloud that never moves: n_points on a sphere of radius 18 mm."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(n_points, 3))
    pts = (0.018 * u / np.linalg.norm(u, axis=1, keepdims=True) + [0.0, 0.0, 0.02]).astype(np.float32)
    hand = np.stack([np.full((5, 3), 1.0) + t * 1e-3 for t in range(T)]).astype(np.float32)
    return Episode(hand=hand, obj=np.stack([pts] * T), hand_disp=np.diff(hand, axis=0), domain="real",
                   embodiment="human", task="plasticine", has_correspondence=False, name="sphere.h5")


def test_reference_draw_is_a_disjoint_second_sample_of_frame_t():
    ep = _static_sphere()
    ws = WindowSet([ep], history=1, unroll=3)
    s = ws.sample(1, SampleOptions(history=1, unroll=3, resample_points=100, reference=True, rotate_z=True),
                  np.random.default_rng(3))
    assert s.obj_ref.shape == (100, 3)
    # rotated with the input (about z through the input's centroid): on the input's sphere, whose
    # centre a linear least-squares fit to the input finds (|x|^2 = 2 c.x + r^2 - |c|^2)
    x = s.obj_pos.astype(np.float64)
    sol = np.linalg.lstsq(np.c_[2 * x, np.ones(len(x))], (x ** 2).sum(1), rcond=None)[0]
    np.testing.assert_allclose(np.linalg.norm(s.obj_ref - sol[:3], axis=1), 0.018, rtol=0, atol=1e-5)
    assert abs(sol[2] - 0.02) < 1e-5 and np.abs(sol[:2]).max() > 1e-4  # moved in x, y: it was rotated
    d = np.linalg.norm(s.obj_pos[:, None] - s.obj_ref[None], axis=2)
    assert d.min() > 0
    plain = ws.sample(1, SampleOptions(history=1, unroll=3, resample_points=100), np.random.default_rng(3))
    assert plain.obj_ref is None
    np.testing.assert_array_equal(plain.obj_pos, ws.sample(1, SampleOptions(
        history=1, unroll=3, resample_points=100, reference=True), np.random.default_rng(3)).obj_pos)
    with pytest.raises(ValueError, match="needs 2002 per frame"):
        ws.sample(0, SampleOptions(history=1, resample_points=1001, reference=True), np.random.default_rng(0))
    with pytest.raises(ValueError, match="resample_points > 0"):
        ws.sample(0, SampleOptions(history=1, reference=True), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="sampling_debias"):
        Mixture(DataConfig(sources=[SourceConfig(path="mem", domain="real")], val_fraction=0.0, resample_points=1500),
                episodes_by_source=[[ep]], reference=True)


class PerPointDisplacement(torch.nn.Module):
    def __init__(self, n: int):
        super().__init__()
        self.p = torch.nn.Parameter(torch.zeros(n, 3))

    def forward(self, b):
        return self.p


def _radial_pull(reference: bool, draws: int = 200) -> np.ndarray:
    """Per draw: the mean radial component of the loss's descent direction at 'nothing moves' on the
    static sphere (100 points drawn per frame), over the mean length of that direction; all draws
    are the scenes of one batch (the loss is their mean, so each scene's gradient is its own)."""
    ws = WindowSet([_static_sphere()], history=0)
    samples = [ws.sample(i % len(ws), SampleOptions(resample_points=100, reference=reference), np.random.default_rng(i))
               for i in range(draws)]
    net = PerPointDisplacement(100 * draws)
    unrolled_loss(net, collate(samples), torch.tensor(1e-3), "chamfer").backward()
    d = -net.p.grad.numpy().reshape(draws, 100, 3)
    x = np.stack([s.obj_pos for s in samples])
    r = x - x.mean(1, keepdims=True)
    radial = (d * r / np.linalg.norm(r, axis=2, keepdims=True)).sum(2).mean(1)
    return radial / np.linalg.norm(d, axis=2).mean(1)


def test_sampling_debias_removes_the_inward_pull_of_sparse_draws():
    """Nothing moves, so the true displacement is 0; the plain squared Chamfer between two draws of
    100 of the sphere's 2000 points still pulls 'nothing moves' inward (measured: -0.133 of the
    direction's length, standard error 0.0007 over 200 draws); the control variate leaves a pull
    of less than a sixth of it (measured +0.007, standard error 0.001)."""
    plain, debiased = _radial_pull(False), _radial_pull(True)
    se = debiased.std() / np.sqrt(debiased.size)
    assert plain.mean() < -0.1 and plain.mean() + 4 * plain.std() / np.sqrt(plain.size) < -0.1
    assert abs(debiased.mean()) < abs(plain.mean()) / 6 and se < 0.005


def test_sampling_debias_subtracts_the_linear_term_of_the_accumulated_displacement():
    """loss_debiased - loss_plain = -(1/K) sum_k <g, k p> (batch mean) for a constant displacement p:
    the correction uses the displacement accumulated since frame t at every step, not the last one."""
    from crosshand.learn.train.objective import sampling_bias_gradient

    K, s = 3, 1e-3
    ws = WindowSet([_static_sphere()], history=1, unroll=K)
    opts = SampleOptions(history=1, unroll=K, resample_points=100, reference=True)
    b = collate([ws.sample(i, opts, np.random.default_rng(i)) for i in (0, 1)])
    scale = torch.tensor(s)
    p = np.array([0.3, -0.2, 0.1])
    net = ConstantDisplacement(p * s, s)
    debiased = float(unrolled_loss(net, b, scale, "chamfer"))
    plain = float(unrolled_loss(net, b.replace(obj_ref=None), scale, "chamfer"))
    g = sampling_bias_gradient(b, scale, "chamfer").double().numpy()
    per_scene = [(g[b.obj_batch.numpy() == k] @ p).sum() for k in range(2)]
    want = -np.mean([k * np.mean(per_scene) for k in range(1, K + 1)])
    assert abs(want) > 1e-3
    # float32 sums of 200 terms of size |g| |p| (rounding ~ 200 eps |terms|), plus the float32 plain losses
    tol = rounding_atol(np.float32, float(np.abs(g).sum(1).max() * np.abs(p).sum()) * 200, 8) + 1e-5 * abs(plain)
    assert abs((debiased - plain) - want) <= tol
