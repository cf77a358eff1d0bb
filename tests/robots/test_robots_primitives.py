"""Motion primitives: inside joint limits, closed-form end states, derivation from finger semantics."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.robots.description import Finger, PrimitiveSpec
from crosshand.robots.hand import Hand
from crosshand.robots.primitives import derive_primitive_specs, get_primitive
from crosshand.robots.registry import get_description, get_hand

HANDS = ["ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"]


@pytest.mark.parametrize("uid", HANDS)
def test_sampled_trajectories_stay_inside_joint_limits(uid):
    h = get_hand(uid)
    rng = np.random.default_rng(0)
    for name, prim in h.primitives().items():
        params = prim.sample(64, rng)
        assert np.all(params >= prim.low) and np.all(params <= prim.high)
        traj = prim.trajectory(params, steps=12)
        assert traj.q.shape == (64, 12, h.dof) and traj.wrist.shape == (64, 12, 4, 4)
        assert np.all(traj.q >= h.lower - 1e-12) and np.all(traj.q <= h.upper + 1e-12), name
        R = traj.wrist[..., :3, :3]
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        np.testing.assert_allclose(traj.wrist[..., 2, :3], np.broadcast_to([0, 0, 1], R.shape[:-1]), atol=1e-12)


def test_end_states_in_closed_form():
    h = get_hand("ability")
    start = np.eye(4)
    start[:3, 3] = [0.1, 0.2, 0.3]
    pinch = get_primitive(h, "FingersPinch")
    t = pinch.trajectory(np.array([0.5, 1.0, -0.02]), steps=11, start_wrist=start)
    closed = {**pinch.spec.groups["index"], **pinch.spec.groups["thumb"]}
    for j, v in closed.items():
        assert t.q[-1, h.joint_names.index(j)] == pytest.approx(v)
    np.testing.assert_allclose(t.q[0], h.rest_q)
    assert np.arctan2(t.wrist[-1, 1, 0], t.wrist[-1, 0, 0]) == pytest.approx(0.5)
    # the pinch's descent: z(s) = z0 + a(s) dz with a(s) = min(1, s / r) (the approach), x and y fixed
    s = np.linspace(0, 1, 11)
    a = np.minimum(1.0, s / pinch.spec.rotate_fraction)
    np.testing.assert_allclose(t.wrist[:, 2, 3], 0.3 - 0.02 * a, atol=1e-15)
    # the yaw turns the hand about the vertical line through its pivot c: W(s) c keeps its x, y
    c = pinch.pivot
    pivot_world = np.einsum("tij,j->ti", t.wrist[:, :3, :3], c) + t.wrist[:, :3, 3]
    np.testing.assert_allclose(pivot_world[:, :2], np.broadcast_to(start[:2, 3] + c[:2], (11, 2)), atol=1e-15)
    assert np.linalg.norm(c[:2]) > 0.02  # the palm and fingers' centre lies well ahead of the flange
    closing = t.q[:, h.joint_names.index("index_q1")] - h.rest_q[h.joint_names.index("index_q1")]
    assert np.all(closing[a < 1] == 0) and np.all(np.diff(closing) >= 0)  # fingers close after the approach
    half = pinch.trajectory(np.array([0.0, 0.5, -0.01]), steps=3)
    j = h.joint_names.index("index_q1")
    assert half.q[-1, j] == pytest.approx(h.rest_q[j] + 0.5 * (closed["index_q1"] - h.rest_q[j]))

    press = get_primitive(h, "PalmPress").trajectory(np.array([0.0, -0.02]), steps=5, start_wrist=start)
    assert press.wrist[-1, 2, 3] == pytest.approx(0.28)
    np.testing.assert_allclose(press.q, np.broadcast_to(h.rest_q, press.q.shape))

    push = get_primitive(h, "Push")
    t = push.trajectory(np.array([0.03, -0.01, 2]), steps=6)
    np.testing.assert_allclose(t.wrist[-1, :2, 3], [0.03, -0.01])
    groups = list(push.spec.groups.items())
    for k, (g, joints) in enumerate(groups):
        for j, v in joints.items():
            expect = h.rest_q[h.joint_names.index(j)] if k < 2 else v  # first 2 fingers touch, others curl
            assert t.q[-1, h.joint_names.index(j)] == pytest.approx(expect), g


def test_yaw_pivot_default_explicit_and_batched_starts():
    from crosshand.robots.primitives import working_centre

    d = get_description("shadow")
    h = Hand(d)
    pinch = get_primitive(h, "ThumbPinch")
    np.testing.assert_allclose(pinch.pivot, working_centre(h, pinch.q0))
    prims = dict(d.primitives)
    prims["ThumbPinch"] = dataclasses.replace(prims["ThumbPinch"], yaw_pivot=[0.0, 0.0])
    at_wrist = get_primitive(Hand(dataclasses.replace(d, primitives=prims)), "ThumbPinch")
    t = at_wrist.trajectory(np.array([0.6, 0.5, 0.0]), steps=5)
    np.testing.assert_allclose(t.wrist[:, :2, 3], 0.0, atol=1e-15)  # [0, 0]: about the flange, as before
    # one start pose per parameter row equals row-by-row calls
    rng = np.random.default_rng(3)
    P = pinch.sample(4, rng)
    starts = np.stack([np.eye(4)] * 4)
    for k in range(4):
        starts[k, :3, 3] = rng.uniform(-0.1, 0.1, 3)
        c, s_ = np.cos(0.3 * k), np.sin(0.3 * k)
        starts[k, :2, :2] = [[c, -s_], [s_, c]]
    batched = pinch.trajectory(P, 6, start_wrist=starts)
    for k in range(4):
        one = pinch.trajectory(P[k], 6, start_wrist=starts[k])
        np.testing.assert_allclose(batched.wrist[k], one.wrist, atol=1e-15)
    bad = dataclasses.replace(prims["ThumbPinch"], yaw_pivot=[0.1])
    with pytest.raises(ConfigError, match="yaw_pivot"):
        dataclasses.replace(d, primitives={**prims, "ThumbPinch": bad}).validate()


def test_push_samples_integer_finger_counts():
    p = get_primitive(get_hand("allegro"), "Push")
    n = p.sample(200, np.random.default_rng(1))[:, 2]
    assert set(np.unique(n)) == {1.0, 2.0, 3.0}


def test_out_of_limit_map_is_an_error_naming_the_key():
    d = get_description("ability")
    prims = dict(d.primitives)
    prims["ThumbPinch"] = dataclasses.replace(prims["ThumbPinch"], groups={"thumb": {"thumb_q2": 3.5}})
    with pytest.raises(ConfigError, match=r"primitives.ThumbPinch.groups.thumb.thumb_q2 = 3.5 is outside"):
        Hand(dataclasses.replace(d, primitives=prims)).primitives()
    with pytest.raises(ConfigError, match="known primitive"):
        get_primitive(get_hand("ability"), "Wave")


def test_derivation_from_finger_semantics():
    fingers = {"thumb": Finger(["t_cmc_abd", "t_cmc", "t_ip"], "t_tip", True),
               "index": Finger(["i_abd", "i_mcp", "i_pip"], "i_tip", False, ["i_abd"]),
               "middle": Finger(["m_mcp", "m_pip"], "m_tip")}
    names = [j for f in fingers.values() for j in f.joints]
    lower = {j: -0.2 for j in names}
    upper = {j: 1.5 for j in names}
    s = derive_primitive_specs(fingers, lower, upper)
    assert set(s) == {"FingersPinch", "ThumbPinch", "PalmPress", "Push"}
    assert set(s["FingersPinch"].groups) == {"index", "thumb"}
    assert "i_abd" not in s["FingersPinch"].groups["index"]  # spread joints do not close
    assert s["FingersPinch"].groups["thumb"]["t_cmc_abd"] > 0  # the thumb's abduction does (opposition)
    assert all(0.0 < v <= 1.5 for g in s["Push"].groups.values() for v in g.values())
    assert s["Push"].bounds["n_fingers"] == [1, 2]
    thumbless = derive_primitive_specs({k: v for k, v in fingers.items() if k != "thumb"}, lower, upper)
    assert "ThumbPinch" not in thumbless and set(thumbless["FingersPinch"].groups) == {"index", "middle"}


def test_hand_without_maps_derives_them():
    d = get_description("allegro")
    prims = Hand(dataclasses.replace(d, primitives={})).primitives()
    assert set(prims) == {"FingersPinch", "ThumbPinch", "PalmPress", "Push"}
    assert isinstance(prims["Push"].spec, PrimitiveSpec) and len(prims["Push"].group_names) == 3


def test_fitted_maps_round_towards_the_inside_of_the_limits():
    # a fitted target sitting exactly on a limit: plain rounding to 4 digits would leave the range
    from crosshand.robots.primitive_fit import _round_inside

    lo, hi = -0.26179939, 1.5707963
    assert round(lo, 4) < lo
    assert lo <= _round_inside(lo, lo, hi) <= hi
    assert lo <= _round_inside(hi, lo, hi) <= hi
    assert _round_inside(0.123456, lo, hi) == 0.1235
