"""A dead link in the coupled env (a non-finite MPM reaction, or a link pose SAPIEN returned
non-finite) stops the step with a SimulationError naming the scene and the link, with `scenes`
set so the generator reruns the other scenes, before it corrupts SAPIEN or the material. Without
the check a NaN reaction reached SAPIEN and came back as a ConfigError about a collider pose."""
from __future__ import annotations

import numpy as np
import pytest

TINY = "configs/envs/plasticine_tiny.yaml"


@pytest.fixture(scope="module")
def env(ti_backend):
    from crosshand.sim.envs import load_env_config, make_env

    # dough.settle_max_time = 0: both checks stop the step before the MPM substep runs, so a reset without
    # settling never compiles this two-scene solver model (the assertions do not involve the dough's rest)
    e = make_env(load_env_config(TINY, ["batch=2", "dough.settle_max_time=0"]))
    yield e
    e.close()


def test_nonfinite_reaction_is_refused_before_sapien_sees_it(env):
    from crosshand.core.errors import SimulationError
    from crosshand.sim.envs.base import Action

    obs = env.reset(0)
    before = [sh.articulation.get_qpos().copy() for sh in env.hands]
    st = env.coupling.get_state()
    link = env.coupling.colliders.link_names[3]
    st.force[1, 3] = [np.nan, 0.0, 0.0]
    env.coupling.set_state(st)
    with pytest.raises(SimulationError, match=f"scene 1: hand link '{link}' is dead: the MPM reaction") as info:
        env.step(Action(obs.qpos, obs.wrist_pose))
    assert info.value.scenes == [1]
    for sh, q in zip(env.hands, before):  # nothing stepped: both articulations are as they were
        np.testing.assert_array_equal(sh.articulation.get_qpos(), q)


def test_nonfinite_link_pose_after_the_sapien_step_names_its_scene(env):
    from crosshand.core.errors import SimulationError
    from crosshand.sim.envs.base import Action

    obs = env.reset(0)
    x0 = env.solver.get_state().x.copy()
    q = env.hands[0].articulation.get_qpos().copy()
    q[-1] = np.nan  # scene 0's articulation is broken
    env.hands[0].articulation.set_qpos(q)
    with pytest.raises(SimulationError, match="scene 0: hand link '.*' is dead: its pose is not finite") as info:
        env.step(Action(obs.qpos, obs.wrist_pose))
    assert info.value.scenes == [0]
    np.testing.assert_array_equal(env.solver.get_state().x, x0)  # the material never saw it
