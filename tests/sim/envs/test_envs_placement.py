"""Where the reset puts the hand: over the object by its palm and fingers (not a forearm), tilted
by the task primitives' shared start_pitch."""
from __future__ import annotations

import numpy as np
import pytest


def make(preset: str, overrides=()):
    from crosshand.sim.envs import load_env_config, make_env

    return make_env(load_env_config(preset, list(overrides)))


def test_working_part_is_the_palm_and_fingers_not_the_forearm(ti_backend):
    env = make("configs/envs/push_tiny.yaml", ["hand=shadow"])
    m, ids = env.working_mask(), env.spec.hand_link_ids
    out = {env.link_names[i] for i in ids[~m]}
    inside = {env.link_names[i] for i in ids[m]}
    assert out == {"forearm", "wrist"}, out
    assert {"palm", "ffdistal", "thdistal", "lfdistal"} <= inside
    env.close()


def test_plasticine_centres_the_palm_and_fingers_over_the_dough(ti_backend):
    # dough.settle_max_time = 0: placement runs on the dough as sampled, the same code path as on a
    # settled one, and no MPM step runs, so this hand's solver model is never compiled
    env = make("configs/envs/plasticine_tiny.yaml", ["hand=shadow", "dough.settle_max_time=0"])
    obs = env.reset(0)
    H = obs.hand_particles[0].astype(np.float64)
    W = H[env.working_mask()]
    centre = (W[:, :2].min(0) + W[:, :2].max(0)) / 2
    np.testing.assert_allclose(centre, np.asarray(env.config.dough.center) + env.config.wrist_start[:2], atol=2e-4)
    x = env.dough_particles(0)
    over = np.all((H[:, :2] > x.min(0)[:2]) & (H[:, :2] < x.max(0)[:2]), axis=1)
    assert "forearm" not in {env.link_names[i] for i in env.spec.hand_link_ids[over]}
    env.close()


def test_task_primitives_must_agree_on_start_pitch(ti_backend):
    from crosshand.core.errors import ConfigError

    env = make("configs/envs/plasticine_tiny.yaml")
    spec = env.hand.primitives()["PalmPress"].spec
    old = spec.start_pitch
    try:
        spec.start_pitch = old + 0.1
        with pytest.raises(ConfigError, match="disagree on start_pitch"):
            env.start_quaternion()
    finally:
        spec.start_pitch = old
    env.close()
