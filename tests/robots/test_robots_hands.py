"""The six robot hands: DoF, mimic joints, limits, wrist-mount convention, primitive maps load."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from crosshand.robots.registry import get_hand

DOF = {"ability": 6, "allegro": 16, "xhand": 12, "leap": 16, "shadow": 24, "shadow_no_forearm": 24}


@pytest.mark.parametrize("uid", sorted(DOF))
def test_dof_and_primitives(uid):
    h = get_hand(uid)
    assert h.dof == DOF[uid] == len(h.joint_names) == len(h.lower)
    assert np.all(h.lower <= h.rest_q) and np.all(h.rest_q <= h.upper)
    assert set(h.primitives()) == {"FingersPinch", "PalmPress", "ThumbPinch", "Push"}
    assert sum(f.is_thumb for f in h.description.fingers.values()) == 1


def test_ability_mimic_joints_and_effective_limits():
    h = get_hand("ability")
    assert sorted(m.follower for m in h.mimic) == ["index_q2", "middle_q2", "pinky_q2", "ring_q2"]
    m = h.mimic[0]
    # q1's range is narrowed so that q2 = 1.0585 q1 + 0.7235 stays <= 2.6586.
    i = h.joint_names.index(m.leader)
    assert h.upper[i] == pytest.approx((2.6586 - 0.72349796) / 1.05851325)
    full = h.full_joint_values(h.upper)
    assert full[m.follower] == pytest.approx(2.6586)


@pytest.mark.parametrize("uid", sorted(DOF))
def test_wrist_mount_convention_palm_down_fingers_forward(uid):
    """Identity wrist: fingertips lie ahead (+x) of the knuckles and closing moves them down (-z)."""
    h = get_hand(uid)
    kin = h.kinematics("cpu", "float64")
    fingers = [f for f in h.description.fingers.values() if not f.is_thumb]
    tips = [h.link_names.index(f.tip_link) for f in fingers]
    knuckles = [h.link_names.index(h.urdf.joints[f.joints[0]].child) for f in fingers]
    q_open = torch.tensor(h.rest_q)[None]
    q_closed = q_open.clone()
    for f in fingers:
        for j in f.joints:
            if j not in f.spread_joints:
                i = h.joint_names.index(j)
                q_closed[0, i] = h.rest_q[i] + 0.1 * (h.upper[i] - h.rest_q[i])  # small: tips move across the finger
    T0, T1 = kin.link_poses(q_open)[0].numpy(), kin.link_poses(q_closed)[0].numpy()
    forward = (T0[tips, :3, 3] - T0[knuckles, :3, 3]).mean(0)
    closing = (T1[tips, :3, 3] - T0[tips, :3, 3]).mean(0)
    assert forward[0] / np.linalg.norm(forward) > 0.95
    assert closing[2] / np.linalg.norm(closing) < -0.9
