"""The push-out contact rule of the rigid bases (physics_prior.push_out_displacement,
model.base_contact_rule): closed forms on a box of particles, the model wiring, the old default."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.learn.model import ParticleWorldModel, WorldModelConfig
from crosshand.learn.model.batch import ParticleBatch
from crosshand.learn.model.particle_model import feature_spec
from crosshand.learn.model.physics_prior import follows_hand_displacement, push_out_displacement
from support.tolerance import rounding_atol

SHELL = 0.02  # m
# a 2 x 2 x 2 box of particles 2 cm apart: its hull is the cube [-1, 1]^3 cm
BOX = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.01, 0.01) for z in (-0.01, 0.01)])
X, Y, Z = np.eye(3)
LEFT = np.array([-0.01, 0.0, 0.0])    # the centre of the face x = -1 cm
BOTTOM = np.array([0.0, 0.0, -0.01])  # the centre of the face z = -1 cm

# one scene per case: (hand particles [k, 3], their displacements [k, 3], the box's displacement by the
# rule's closed form p = max(0, min(d, g_now) - g_next) along the face's inward normal)
CASES = {
    # inside the shell, 1.5 cm from the face, 3 mm straight in: the gap closes by 3 mm
    "push inside the shell": ([LEFT - 0.015 * X], [0.003 * X], 0.003 * X),
    # from 2.5 cm (outside) to 1.8 cm: only the 2 mm that enter the 2 cm shell push
    "entering the shell": ([LEFT - 0.025 * X], [0.007 * X], 0.002 * X),
    # 3 mm in and 3 mm sideways: the face is pushed 3 mm along its normal, the sideways part slides
    "oblique push": ([LEFT - 0.015 * X], [0.003 * (X + Y)], 0.003 * X),
    # 1 cm from the face, from its centre to the line of two particles: the gap to the face stays 1 cm
    # (the nearest particle comes 1.73 -> 1.41 cm closer, which a nearest-particle gap would push)
    "sliding along the face": ([LEFT - 0.01 * X], [-0.01 * Y], np.zeros(3)),
    "moving away": ([LEFT - 0.015 * X], [-0.003 * X], np.zeros(3)),
    "outside the shell after the step": ([LEFT - 0.04 * X], [0.015 * X], np.zeros(3)),
    # inside the hull (the box lags the hand in a rollout): deeper by 2 mm, pushed 2 mm
    "inside the object": ([LEFT + 0.005 * X], [0.002 * X], 0.002 * X),
    # two pushers, 3 mm along +x and 1 mm along +z (1.0 -> 0.9 cm below the bottom face): their mean
    "two pushers": ([LEFT - 0.015 * X, BOTTOM - 0.010 * Z], [0.003 * X, 0.001 * Z], (0.003 * X + 0.001 * Z) / 2),
    # a pusher and a particle sliding under the bottom face: only the pusher counts in the mean
    "pusher and slider": ([LEFT - 0.015 * X, BOTTOM - 0.012 * Z], [0.003 * X, 0.002 * X], 0.003 * X),
}


def _batch(names, dtype=torch.float64) -> ParticleBatch:
    obj, obj_b, hand, disp, hand_b = [], [], [], [], []
    for k, name in enumerate(names):
        h, u, _ = CASES[name]
        obj.append(BOX)
        obj_b += [k] * len(BOX)
        hand += list(h)
        disp += list(u)
        hand_b += [k] * len(h)
    t = lambda a: torch.tensor(np.asarray(a), dtype=dtype)  # noqa: E731
    return ParticleBatch(obj_pos=t(np.concatenate(obj)), obj_batch=torch.tensor(obj_b), hand_pos=t(hand),
                         hand_disp=t(disp), hand_batch=torch.tensor(hand_b), num_graphs=len(names))


def test_push_out_closed_forms():
    names = list(CASES)
    b = _batch(names)
    got = push_out_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                SHELL)
    for k, name in enumerate(names):
        want = np.broadcast_to(CASES[name][2], BOX.shape)
        # float64: Qhull's plane equations (unit normals and offsets of a 2 cm cube, a few roundings),
        # the two gaps (a 3-term dot product plus the offset, < 5 cm) and their difference, times the
        # normal: ~10 roundings of 5 cm
        np.testing.assert_allclose(got[b.obj_batch == k].numpy(), want, rtol=0,
                                   atol=rounding_atol(np.float64, 0.05, 10), err_msg=name)


def test_push_out_differs_from_the_distance_rule_where_it_should():
    """The distance rule at the same 2 cm moves the box with a sliding hand and by the hand's whole
    step (the rule argument, if ignored, would fail here)."""
    b = _batch(["sliding along the face", "oblique push"])
    dist = follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                     SHELL, rigid=True)
    # (the next positions are 1.41 and 1.71 cm from their nearest particles: in contact at 2 cm)
    np.testing.assert_allclose(dist[b.obj_batch == 0].numpy()[0], -0.01 * Y, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dist[b.obj_batch == 1].numpy()[0], 0.003 * (X + Y), rtol=0, atol=1e-15)
    push = follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                     SHELL, rigid=True, rule="push_out")
    assert float(push[b.obj_batch == 0].abs().max()) == 0.0
    np.testing.assert_allclose(push[b.obj_batch == 1].numpy()[0], 0.003 * X, rtol=0,
                               atol=rounding_atol(np.float64, 0.05, 10))


def test_push_out_otherwise_fills_unpushed_scenes():
    b = _batch(["moving away", "push inside the shell"])
    other = torch.full_like(b.obj_pos, 0.5)
    got = push_out_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                SHELL, otherwise=other)
    assert torch.equal(got[b.obj_batch == 0], other[b.obj_batch == 0])
    np.testing.assert_allclose(got[b.obj_batch == 1].numpy()[0], 0.003 * X, rtol=0,
                               atol=rounding_atol(np.float64, 0.05, 10))


def _model(rule: str) -> ParticleWorldModel:
    torch.manual_seed(0)
    cfg = WorldModelConfig(radius_object=0.03, radius_hand=0.03, max_neighbors=8, n_clusters=4, hidden=32,
                           base="follows_hand_rigid", base_contact_distance=SHELL, base_contact_rule=rule)
    m = ParticleWorldModel(cfg).double()
    m.set_stats({"hand_disp_rms": 0.004, "object_disp_rms": 0.002})
    torch.nn.init.zeros_(m.net.decoder[-1].weight)  # a zero correction: the model is its base
    torch.nn.init.zeros_(m.net.decoder[-1].bias)
    return m.eval()


@pytest.mark.parametrize("rule", ["distance", "push_out"])
def test_zero_correction_model_is_its_contact_rule(rule):
    names = ["push inside the shell", "sliding along the face", "entering the shell"]
    b = _batch(names)
    with torch.no_grad():
        pred = _model(rule).predict_displacement(b).double()
    want = follows_hand_displacement(b.obj_pos, b.obj_batch, b.hand_pos, b.hand_disp, b.hand_batch, b.num_graphs,
                                     SHELL, rigid=True, rule=rule)
    # (base / s_o) * s_o and predict_displacement's float32 result: 2 float32 roundings of 1 cm
    np.testing.assert_allclose(pred.numpy(), want.numpy(), rtol=0, atol=rounding_atol(np.float32, 0.01, 2))
    assert float(want.abs().max()) > 1e-3  # moving scenes are compared, not only zeros


def test_old_default_and_its_feature_spec_are_unchanged():
    """Checkpoints written before the option have no base_contact_rule: loaded, they get the distance
    rule and the same feature spec as before (checked on load), so they predict the same."""
    old = WorldModelConfig(base="follows_hand_rigid")
    assert old.base_contact_rule == "distance"
    assert "base_contact_rule" not in feature_spec(old)["prior"]
    new = WorldModelConfig(base="follows_hand_rigid", base_contact_rule="push_out")
    assert feature_spec(new)["prior"]["base_contact_rule"] == "push_out"


def test_push_out_needs_a_solid_object():
    b = _batch(["push inside the shell"])
    flat = b.replace(obj_pos=b.obj_pos * torch.tensor([1.0, 1.0, 0.0], dtype=b.obj_pos.dtype))  # all in z = 0
    with pytest.raises(ValueError, match="convex hull"):
        push_out_displacement(flat.obj_pos, flat.obj_batch, flat.hand_pos, flat.hand_disp, flat.hand_batch,
                              flat.num_graphs, SHELL)


def test_push_out_configuration_errors():
    with pytest.raises(ValueError, match="known: distance, push_out"):
        WorldModelConfig(base="follows_hand_rigid", base_contact_rule="nearest").validate()
    with pytest.raises(ValueError, match="rigid"):
        WorldModelConfig(base="follows_hand", base_contact_rule="push_out").validate()
    with pytest.raises(ValueError, match="rigid"):
        WorldModelConfig(base="follows_hand_rigid", prior_inputs=["follows_hand"], base_contact_rule="push_out").validate()
    # no follows-hand base: the rule is unused, not an error (push.yaml with model.base=none)
    WorldModelConfig(base="none", base_contact_rule="push_out").validate()
    WorldModelConfig(base="velocity_or_follows_hand_rigid", history=1, base_contact_rule="push_out").validate()
    with pytest.raises(ValueError, match="rigid"):
        follows_hand_displacement(torch.zeros(1, 3), torch.zeros(1, dtype=torch.long), torch.zeros(1, 3),
                                  torch.zeros(1, 3), torch.zeros(1, dtype=torch.long), 1, SHELL, rigid=False,
                                  rule="push_out")
