"""A batched plasticine env (B = 2, one batched MPM solver, two SAPIEN scenes) equals two
single-scene envs reset with the per-scene seeds and given the same per-scene actions."""
from __future__ import annotations

import numpy as np
import pytest

TINY = "configs/envs/plasticine_tiny.yaml"


@pytest.mark.slow
def test_batched_plasticine_env_equals_two_single_scene_envs(ti_backend):
    from crosshand.sim.envs import load_env_config, make_env

    params = [{"yaw": 0.2, "dz": -0.03}, {"yaw": -0.3, "dz": -0.02}]
    both = make_env(load_env_config(TINY, ["batch=2"]))
    both.reset(7)
    out2 = both.rollout(both.primitive_actions("PalmPress", params, 8))
    both.close()
    for b in range(2):
        one = make_env(load_env_config(TINY))
        one.reset(7 + b)
        out1 = one.rollout(one.primitive_actions("PalmPress", params[b:b + 1], 8))
        assert any(o.contact.any() for o in out1), "the press should reach the dough"
        for o1, o2 in zip(out1, out2):
            s = o2.scene(b)
            for field in ("hand_particles", "object_particles", "qpos", "wrist_pose"):
                np.testing.assert_allclose(getattr(s, field), getattr(o1, field), atol=1e-4, err_msg=f"scene {b} {field}")
        one.close()
