"""A finger flexing into a stiff elastic block of MPM material feels it: the reaction stalls the
finger short of its target (one-way coupling, same scene: the finger reaches its target)."""
from __future__ import annotations

import numpy as np
import pytest

TINY = "configs/envs/plasticine_tiny.yaml"


def flex_index_finger(env, two_way: bool):
    from crosshand.sim.envs.base import Action

    env.coupling.config.two_way = two_way
    names, ids = env.link_names, env.spec.hand_link_ids
    obs = env.reset(0)
    top = float(env.dough_particles(0)[:, 2].max())
    H = obs.hand_particles[0]
    index = np.isin(ids, [names.index("index_L1"), names.index("index_L2")])
    shift = np.zeros(3)
    shift[:2] = -H[ids == names.index("index_L2")][:, :2].mean(0)  # index finger over the block centre
    shift[2] = top + 0.004 - H[index, 2].min()                     # 4 mm above the block
    w = obs.wrist_pose.copy()
    w[0, :3] += shift
    obs = env.set_hand(obs.qpos, w)
    H = obs.hand_particles[0]
    over = np.all(np.abs(H[:, :2]) < 0.025, axis=1)
    assert H[over, 2].min() > top + 0.003, "setup: nothing but the fingers may be near the block"
    j = env.hand.joint_names.index("index_q1")
    q0 = obs.qpos.copy()
    target = float(env.hand.upper[j])
    qs, forces = [], []
    for k in range(16):
        q = q0.copy()
        q[0, j] = q0[0, j] + min(1.0, (k + 1) / 8) * (target - q0[0, j])
        obs = env.step(Action(q, w))
        qs.append(float(obs.qpos[0, j]))
        f = env.coupling.state.force[0, [names.index("index_L1"), names.index("index_L2")]]  # [2, 3] N
        forces.append(float(np.linalg.norm(f, axis=1).sum()))
    stiffness = env.hand.description.pd.gains("index_q1").stiffness
    return np.array(qs), np.array(forces), target, stiffness


@pytest.fixture(scope="module")
def runs(ti_backend):
    from crosshand.sim.envs import load_env_config, make_env

    cfg = load_env_config(TINY, ["dough.height_ratio=[1.5, 1.5]"])  # a 4 x 4 x 6 cm block
    env = make_env(cfg)
    # very stiff elastic: von Mises far from yield; E as stiff as the substep allows (CFL)
    env.solver.set_param("plasticine.E", 6.0e5)
    env.solver.set_param("plasticine.yield_stress", 1.0e9)
    out = {"free": flex_index_finger(env, two_way=False), "coupled": flex_index_finger(env, two_way=True)}
    env.close()
    return out


def test_free_finger_reaches_its_target(runs):
    qs, _, target, _ = runs["free"]
    assert abs(qs[-1] - target) < 0.05, (qs[-1], target)


def test_finger_pressing_the_block_stalls_with_a_reaction(runs):
    qs, forces, target, k = runs["coupled"]
    qf, _, _, _ = runs["free"]
    assert qs[-1] < target - 0.4, f"finger at {qs[-1]:.3f} rad, target {target:.3f}: did not stall"
    ramp = (target - qf[0]) / 8  # rad per step the targets moved while ramping
    assert abs(qs[-1] - qs[-2]) < 0.15 * ramp, f"still moving: {qs[-4:]}"  # stalled (elastic settling only)
    # the drive pushes with k (q_target - q): far more than in free motion, and the block answers
    assert k * (target - qs[-1]) > 5 * k * abs(target - qf[-1]) + 1.0
    assert forces[-1] > 10.0, forces[-1]
