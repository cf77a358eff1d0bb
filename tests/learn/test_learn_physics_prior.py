"""Residual-on-baseline models and the rigid projection (crosshand.learn.model.physics_prior)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.learn.data.synthetic import pushing_episodes
from crosshand.learn.data.windows import SampleOptions, WindowSet, collate
from crosshand.learn.evaluate.baselines import follow_displacement
from crosshand.learn.model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.model.physics_prior import rigid_projection
from support.tolerance import rounding_atol

CONTACT = 0.01  # m


def _model(**kw) -> ParticleWorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4, hidden=32,
                           base_contact_distance=CONTACT, **kw)
    m = ParticleWorldModel(cfg).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    torch.nn.init.zeros_(m.net.decoder[-1].weight)  # a zero correction
    torch.nn.init.zeros_(m.net.decoder[-1].bias)
    return m.eval()


def _contact_batch(history: int = 0):
    """Windows of toy pushing episodes where the hand touches the box (and one where it does not)."""
    eps = pushing_episodes(3, seed=4, embodiment="ball")
    ws = WindowSet(eps, history=history)
    opts = SampleOptions(history=history, n_clusters=4)
    rows, touching = [], 0
    for i in range(len(ws)):
        e, t = ws.index[i]
        ep = eps[e]
        near = np.linalg.norm(ep.hand[t + 1][:, None] - ep.obj[t][None], axis=-1).min() <= CONTACT
        if near and touching < 3:
            rows.append(i)
            touching += 1
        elif not near and len(rows) - touching < 1:
            rows.append(i)
    assert touching == 3 and len(rows) == 4, "the toy episodes must give contact and free windows"
    samples = [ws.sample(i, opts) for i in rows]
    b = collate(samples)
    b = b.replace(obj_pos=b.obj_pos.double(), hand_pos=b.hand_pos.double(), hand_disp=b.hand_disp.double(),
                  obj_hist=None if b.obj_hist is None else b.obj_hist.double())
    return b, samples


@pytest.mark.parametrize("base,rigid", [("follows_hand_rigid", True), ("follows_hand", False)])
def test_zero_correction_model_is_the_follows_hand_baseline(base, rigid):
    """With the decoder's last layer at zero the model predicts the evaluation's baseline
    (learn/evaluate/baselines.py, a separate numpy implementation) scene by scene."""
    m = _model(base=base)
    b, samples = _contact_batch()
    with torch.no_grad():
        pred = m.predict_displacement(b).double()
    moved = 0
    for k, s in enumerate(samples):
        want = follow_displacement(s.obj_pos.astype(np.float64), s.hand_pos.astype(np.float64),
                                   s.hand_disp.astype(np.float64), CONTACT, rigid)
        got = pred[b.obj_batch == k].numpy()
        # the same float64 arithmetic on the same inputs (rigid: the same mean), then (base / s_o) * s_o
        # and predict_displacement's float32 result: 2 float32 roundings of the displacement
        np.testing.assert_allclose(got, want, rtol=0, atol=rounding_atol(np.float32, np.abs(want).max() + 1e-12, 2))
        moved += bool(np.abs(want).max() > 0)
    assert moved >= 3  # the comparison covers moving scenes, not only zeros


def test_nonzero_correction_moves_away_from_the_base():
    """A wrong wiring that ignored the network output would pass the test above: with a non-zero
    decoder, the prediction differs from the base by exactly the network's output."""
    m = _model(base="follows_hand_rigid")
    torch.nn.init.normal_(m.net.decoder[-1].weight, std=0.1)
    b, _ = _contact_batch()
    with torch.no_grad():
        raw = m.net(m.build_graph(b)) * m.obj_disp_scale
        m0 = _model(base="follows_hand_rigid")
        base = m0.predict_displacement(b)
        got = m.predict_displacement(b)
    assert float(raw.abs().max()) > 1e-4
    # three float32 results (displacements below 1 cm) added: 3 float32 roundings of 1 cm
    np.testing.assert_allclose(got.numpy(), (base + raw).numpy(), rtol=0, atol=rounding_atol(np.float32, 0.01, 3))


def test_constant_velocity_base_is_the_last_displacement():
    m = _model(base="constant_velocity", history=2)
    b, samples = _contact_batch(history=2)
    with torch.no_grad():
        pred = m.predict_displacement(b)
    want = np.concatenate([s.obj_hist[:, 0] for s in samples])
    # (hist / s_o) * s_o returned in float32: 2 float32 roundings
    np.testing.assert_allclose(pred.numpy(), want, rtol=0, atol=rounding_atol(np.float32, np.abs(want).max(), 2))


def test_base_configuration_errors():
    with pytest.raises(ValueError, match="history >= 1"):
        WorldModelConfig(base="constant_velocity").validate()
    with pytest.raises(ValueError, match="known: none"):
        WorldModelConfig(base="gravity").validate()
    with pytest.raises(ValueError, match="base_contact_distance"):
        WorldModelConfig(base="follows_hand", base_contact_distance=0.0).validate()


def _rotation(axis, angle):
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _two_scenes(seed=0):
    rng = np.random.default_rng(seed)
    cube = np.stack(np.meshgrid(*[np.linspace(-0.02, 0.02, 4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    blob = rng.normal(scale=0.015, size=(40, 3)) + [0.1, 0.0, 0.02]
    pos = np.concatenate([cube + [0.0, 0.0, 0.02], blob])
    batch = np.repeat([0, 1], [len(cube), len(blob)])
    return pos, batch


def _pairwise(x):
    return np.linalg.norm(x[:, None] - x[None], axis=-1)


def test_rigid_projection_output_is_a_rigid_motion():
    """Whatever the input field, the projected positions keep every pairwise distance of a scene."""
    pos, batch = _two_scenes()
    rng = np.random.default_rng(1)
    disp = rng.normal(scale=0.003, size=pos.shape)
    out = rigid_projection(torch.from_numpy(pos), torch.from_numpy(disp), torch.from_numpy(batch), 2).numpy()
    for k in (0, 1):
        p = pos[batch == k]
        # positions of ~0.1 m through a 3x3 rotation and two sums: ~8 roundings of 0.1 m
        np.testing.assert_allclose(_pairwise(p + out[batch == k]), _pairwise(p), rtol=0,
                                   atol=rounding_atol(np.float64, 0.1, 16))
        assert np.abs(out[batch == k] - disp[batch == k]).max() > 1e-3  # the noise was removed


def test_rigid_projection_keeps_rigid_motions():
    """A translation comes back exactly (to rounding); a small rotation + translation comes back to
    the second-order error of the linearised fit, |omega|^2 |r| ~ 1e-6 * 0.03 m for 1e-3 rad."""
    pos, batch = _two_scenes()
    t = np.array([0.002, -0.001, 0.0005])
    out = rigid_projection(torch.from_numpy(pos), torch.from_numpy(np.tile(t, (len(pos), 1))),
                           torch.from_numpy(batch), 2).numpy()
    np.testing.assert_allclose(out, np.tile(t, (len(pos), 1)), rtol=0, atol=rounding_atol(np.float64, 0.1, 16))
    disp = np.zeros_like(pos)
    for k, (axis, angle) in enumerate([((0, 0, 1), 1e-3), ((1, 2, 0.5), -8e-4)]):
        p = pos[batch == k]
        c = p.mean(0)
        disp[batch == k] = (p - c) @ _rotation(axis, angle).T + c + t - p
    out = rigid_projection(torch.from_numpy(pos), torch.from_numpy(disp), torch.from_numpy(batch), 2).numpy()
    np.testing.assert_allclose(out, disp, rtol=0, atol=3e-8)
    # and a rotation is not a translation: the bound above is far below the rotation's own size
    assert np.abs(disp - t).max() > 1e-5


def test_rigid_projection_has_finite_gradients_on_a_symmetric_cube():
    """A cube's inertia tensor has three equal eigenvalues (where an SVD's gradient is undefined)."""
    pos, batch = _two_scenes()
    d = torch.from_numpy(np.random.default_rng(2).normal(scale=1e-3, size=pos.shape)).requires_grad_(True)
    out = rigid_projection(torch.from_numpy(pos), d, torch.from_numpy(batch), 2)
    (out ** 2).sum().backward()
    assert torch.isfinite(d.grad).all() and float(d.grad.abs().max()) > 0


def test_rigid_model_rollout_keeps_the_object_rigid():
    m = _model(base="follows_hand_rigid", rigid_projection=True)
    torch.nn.init.normal_(m.net.decoder[-1].weight, std=0.1)
    b, _ = _contact_batch()
    steps = torch.from_numpy(np.random.default_rng(3).normal(scale=0.003, size=(6,) + tuple(b.hand_disp.shape)))
    traj = m.rollout(b, steps).numpy()
    step = float(np.abs(np.diff(traj, axis=0)).max())
    assert step > 1e-4  # it moves
    for k in range(b.num_graphs):
        sel = (b.obj_batch == k).numpy()
        # each step's rigid displacement is returned in float32 (predict_displacement): per step 2
        # float32 roundings of a displacement of at most `step`, for both ends of a distance, 6 steps
        np.testing.assert_allclose(_pairwise(traj[-1][sel]), _pairwise(b.obj_pos.numpy()[sel]), rtol=0,
                                   atol=rounding_atol(np.float32, step, 2 * 2 * 6))


def test_rigid_projection_at_inference_projects_in_eval_mode_only():
    """Training mode: the per-particle field, as without the option (the same weights); eval mode: that
    field projected onto a rigid motion, so a one-step prediction keeps the box's pairwise distances."""
    plain = _model(base="follows_hand_rigid")
    m = _model(base="follows_hand_rigid", rigid_projection_at_inference=True)
    for net in (plain, m):
        torch.manual_seed(5)
        torch.nn.init.normal_(net.net.decoder[-1].weight, std=0.1)
    b, _ = _contact_batch()
    s = float(m.obj_disp_scale)
    with torch.no_grad():
        field = m.train()(b)
        np.testing.assert_array_equal(field.numpy(), plain.train()(b).numpy())
        np.testing.assert_array_equal(plain.eval()(b).numpy(), field.numpy())  # no option: eval unchanged
        rigid = m.eval()(b)
    want = rigid_projection(b.obj_pos, field * s, b.obj_batch, b.num_graphs) / s
    # the reference re-scales the field (x s, then / s after the projection): 2 float64 roundings of the
    # normalised field (|f| <= ~10), carried through the projection's 3x3 solve and rotation (~8 more)
    mag = float(field.abs().max())
    np.testing.assert_allclose(rigid.numpy(), want.numpy(), rtol=0, atol=rounding_atol(np.float64, mag, 16))
    assert float((rigid - field).abs().max()) > 1e-3 * mag  # the projection changed the field
    for k in range(b.num_graphs):
        sel = (b.obj_batch == k).numpy()
        p = b.obj_pos.numpy()[sel]
        # positions of ~0.1 m plus displacements of s * mag: the projection's rounding (as above)
        np.testing.assert_allclose(_pairwise(p + rigid.numpy()[sel] * s), _pairwise(p), rtol=0,
                                   atol=rounding_atol(np.float64, 0.1, 16))


def test_rigid_projection_at_inference_configuration():
    with pytest.raises(ValueError, match="rigid_projection_at_inference only without"):
        WorldModelConfig(rigid_projection=True, rigid_projection_at_inference=True).validate()
    from crosshand.learn.model.particle_model import feature_spec

    # the option is named in the feature spec (a checkpoint says how its predictions were made)
    assert feature_spec(WorldModelConfig(rigid_projection_at_inference=True))["prior"]["rigid_projection_at_inference"]
    assert "prior" not in feature_spec(WorldModelConfig())  # older specs unchanged


def test_the_base_is_a_node_input_of_the_object_particles():
    m = _model(base="follows_hand_rigid")
    b, _ = _contact_batch()
    spec = m.describe()["feature_spec"]
    cols = [i for i, name in enumerate(spec["node"]) if name.startswith("base_disp_")]
    assert len(cols) == 3 and spec["prior"]["base"] == "follows_hand_rigid"
    with torch.no_grad():
        feat = m.node_features(b)
        base = m.base_displacement(b)
    No = b.obj_pos.shape[0]
    np.testing.assert_array_equal(feat[:No, cols].numpy(), (base / m.obj_disp_scale).numpy())
    assert float(feat[No:, cols].abs().max()) == 0.0  # hand nodes carry no base
    assert "prior" not in _model().describe()["feature_spec"]  # default models keep their old spec


def test_prior_inputs_are_node_inputs_compared_with_the_numpy_baseline():
    """model.prior_inputs: the follows-hand displacement of every object particle (numpy reference,
    learn/evaluate/baselines.py) appears in its own three node columns, while the output stays the
    constant-velocity base (the prior input is not added)."""
    m = _model(base="constant_velocity", history=1, prior_inputs=["follows_hand_rigid"])
    b, samples = _contact_batch(history=1)
    spec = m.describe()["feature_spec"]
    cols = [i for i, name in enumerate(spec["node"]) if name.startswith("follows_hand_rigid_disp_")]
    assert len(cols) == 3 and spec["prior"]["inputs"] == ["follows_hand_rigid"]
    with torch.no_grad():
        feat = m.node_features(b)
        pred = m.predict_displacement(b)
    No = b.obj_pos.shape[0]
    moved = 0
    for k, s in enumerate(samples):
        want = follow_displacement(s.obj_pos.astype(np.float64), s.hand_pos.astype(np.float64),
                                   s.hand_disp.astype(np.float64), CONTACT, True)
        got = feat[:No][b.obj_batch == k][:, cols].numpy() * float(m.obj_disp_scale)
        # float64 mean of the same hand displacements, then (x / s_o) * s_o: 2 float64 roundings
        np.testing.assert_allclose(got, want, rtol=0, atol=rounding_atol(np.float64, np.abs(want).max() + 1e-12, 2))
        moved += bool(np.abs(want).max() > 0)
    assert moved >= 3
    assert float(feat[No:, cols].abs().max()) == 0.0  # hand nodes carry none
    want_out = np.concatenate([s.obj_hist[:, 0] for s in samples])  # the base alone (zero correction)
    np.testing.assert_allclose(pred.numpy(), want_out, rtol=0, atol=rounding_atol(np.float32, np.abs(want_out).max(), 2))


def test_prior_inputs_change_the_prediction_and_are_recomputed_along_a_rollout():
    """The extra columns reach the network (a model that dropped them would predict the same with
    and without), and a rollout recomputes them every step from the moved scene (a rollout that
    kept the first step's value would differ from stepping the model by hand)."""
    m = _model(base="constant_velocity", history=1, prior_inputs=["follows_hand_rigid"])
    torch.nn.init.normal_(m.net.decoder[-1].weight, std=0.1)
    b, _ = _contact_batch(history=1)
    b = b.replace(obj_prior=m.prior_input_displacements(b))  # as a caller that cached it would pass
    disps = torch.stack([b.hand_disp, 0.5 * b.hand_disp])
    with torch.no_grad():
        zeroed = m.predict_displacement(b.replace(obj_prior=torch.zeros_like(b.obj_prior)))
        assert float((m.predict_displacement(b) - zeroed).abs().max()) > 1e-6
        traj = m.rollout(b, disps)
        x1 = m.step(b)
        b2 = b.replace(obj_pos=x1, hand_pos=b.hand_pos + b.hand_disp, hand_disp=disps[1],
                       obj_hist=(x1 - b.obj_pos)[:, None], obj_prior=None)
        x2 = m.step(b2)
        stale = m.step(b2.replace(obj_prior=b.obj_prior))
    assert float((b.obj_prior - m.prior_input_displacements(b2)).abs().max()) > 1e-6  # the prior changes
    assert float((x2 - stale).abs().max()) > 1e-6  # so a stale one would show
    # the same float64 operations in the same order, but the rollout's x1 + d is added in float64
    # while step returns float32-rounded displacements: a few float32 roundings of a 1 cm step
    np.testing.assert_allclose(traj[1].numpy(), x2.numpy(), rtol=0, atol=rounding_atol(np.float32, 0.1, 4))


def test_prior_input_configuration_errors():
    with pytest.raises(ValueError, match="unknown predictor"):
        WorldModelConfig(prior_inputs=["gravity"]).validate()
    with pytest.raises(ValueError, match="already the base"):
        WorldModelConfig(base="follows_hand", prior_inputs=["follows_hand"]).validate()
    with pytest.raises(ValueError, match="history >= 1"):
        WorldModelConfig(prior_inputs=["constant_velocity"]).validate()
    with pytest.raises(ValueError, match="twice"):
        WorldModelConfig(history=1, prior_inputs=["constant_velocity", "constant_velocity"]).validate()


@pytest.mark.parametrize("rigid", [True, False])
def test_velocity_or_follows_hand_base_against_numpy(rigid):
    """Zero correction: particles in contact (rigid: every particle of a touched scene) move with
    the hand as in the numpy baseline, the others keep their last displacement; both cases occur."""
    from crosshand.learn.evaluate.baselines import _nearest, hand_in_contact

    import dataclasses

    name = "velocity_or_follows_hand" + ("_rigid" if rigid else "")
    m = _model(base=name, history=1)
    _, samples = _contact_batch(history=1)
    # a moving object with the hand 1 m away: untouched, with a non-zero last displacement (a base
    # that left free particles at rest would fail here)
    samples = samples + [dataclasses.replace(samples[-1], hand_pos=samples[-1].hand_pos + 1.0)]
    b = collate(samples)
    b = b.replace(obj_pos=b.obj_pos.double(), hand_pos=b.hand_pos.double(), hand_disp=b.hand_disp.double(),
                  obj_hist=b.obj_hist.double())
    with torch.no_grad():
        pred = m.predict_displacement(b).double()
    kinds, free_motion = set(), 0.0
    for k, s in enumerate(samples):
        obj, hand, disp = (s.obj_pos.astype(np.float64), s.hand_pos.astype(np.float64), s.hand_disp.astype(np.float64))
        follow = follow_displacement(obj, hand, disp, CONTACT, rigid)
        if rigid:
            touched = np.full(len(obj), hand_in_contact(obj, hand, disp, CONTACT).any())
        else:
            touched = _nearest(hand + disp, obj)[0] <= CONTACT
        want = np.where(touched[:, None], follow, s.obj_hist[:, 0].astype(np.float64))
        kinds |= set(touched.tolist())
        free_motion = max(free_motion, float(np.abs(s.obj_hist[~touched, 0]).max(initial=0.0)))
        got = pred[b.obj_batch == k].numpy()
        np.testing.assert_allclose(got, want, rtol=0, atol=rounding_atol(np.float32, np.abs(want).max() + 1e-12, 2))
    assert kinds == {True, False} and free_motion > 1e-4  # both branches, with free particles that move
    with pytest.raises(ValueError, match="history >= 1"):
        WorldModelConfig(base=name).validate()


@pytest.mark.parametrize("rigid", [True, False])
def test_gated_base_blends_velocity_and_follows_hand_by_the_gate_output(rigid):
    """Zero correction and a gate logit z (the decoder's fourth bias, weights zero): every particle
    moves by sigmoid(z) * last displacement + (1 - sigmoid(z)) * follows-hand (numpy baseline);
    the node inputs carry both candidates; z -> -inf gives the follows-hand baseline back."""
    name = "gated_velocity_follows_hand" + ("_rigid" if rigid else "")
    m = _model(base=name, history=1)
    spec = m.describe()["feature_spec"]
    assert len(spec["output"]) == 4 and m.net.decoder[-1].bias.shape == (4,)
    cols = [i for i, n in enumerate(spec["node"]) if n.startswith("base_")]
    assert len(cols) == 6
    b, samples = _contact_batch(history=1)
    z = 0.7
    g = 1.0 / (1.0 + np.exp(-z))
    with torch.no_grad():
        m.net.decoder[-1].bias[3] = z
        pred = m.predict_displacement(b).double()
        feat = m.node_features(b)
    No = b.obj_pos.shape[0]
    touched = 0
    for k, s in enumerate(samples):
        obj, hand, disp = (s.obj_pos.astype(np.float64), s.hand_pos.astype(np.float64), s.hand_disp.astype(np.float64))
        follow = follow_displacement(obj, hand, disp, CONTACT, rigid)
        velocity = s.obj_hist[:, 0].astype(np.float64)
        want = g * velocity + (1 - g) * follow
        touched += bool(np.abs(follow).max() > 0)
        scale = np.abs(np.concatenate([follow, velocity])).max() + 1e-12
        # sigmoid, two products and a sum in float64, returned in float32: 2 float32 roundings dominate
        np.testing.assert_allclose(pred[b.obj_batch == k].numpy(), want, rtol=0,
                                   atol=rounding_atol(np.float32, scale, 2))
        sel = (b.obj_batch == k).numpy()
        got_in = feat[:No][sel][:, cols].numpy() * float(m.obj_disp_scale)
        # (x / s_o) * s_o in float64: 2 float64 roundings
        np.testing.assert_allclose(got_in, np.concatenate([velocity, follow], 1), rtol=0,
                                   atol=rounding_atol(np.float64, scale, 2))
    assert touched >= 3 and float(feat[No:, cols].abs().max()) == 0.0
    with torch.no_grad():  # a closed gate: the follows-hand base alone
        m.net.decoder[-1].bias[3] = -60.0
        closed = m.predict_displacement(b).double()
    ref = _model(base="follows_hand" + ("_rigid" if rigid else ""))
    with torch.no_grad():
        want_closed = ref.predict_displacement(b).double()
    # sigmoid(-60) ~ 1e-26 of a velocity of at most mm: far below the float32 output rounding
    np.testing.assert_allclose(closed.numpy(), want_closed.numpy(), rtol=0,
                               atol=rounding_atol(np.float32, float(want_closed.abs().max()) + 1e-12, 2))
    with pytest.raises(ValueError, match="history >= 1"):
        WorldModelConfig(base=name).validate()
