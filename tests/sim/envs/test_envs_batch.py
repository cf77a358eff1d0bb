"""A batched plasticine env (B = 2, one batched MPM solver, two SAPIEN scenes) equals two
single-scene envs reset with the per-scene seeds and given the same per-scene actions.

Tolerance: not a rounding bound. The two paths sum the same particle-to-grid contributions with
float32 atomics in another order, and the settling (600 substeps, each scene's own: its settled
state is kept when its own check passes) plus ~400 pressing substeps of an elastoplastic body
carry those differences on (a return map near the yield surface can switch sides). Measured on
this 2-core CPU with the former 1500-substep settle: scene 0 bitwise equal, scene 1 at most 9.1e-7 m (particles),
2.0e-7 rad (joints). The bound, 1e-4 m / rad (a hundred times that, for other machines' and CUDA's
atomic orders; a hundredth of the 1 cm cell), is checked against a wrong batching: scene 0
compared with the other seed's single-scene run differs by 4.8e-2 m, over 100x the bound, so the test fails if scenes are mixed up or if one scene's
actions reach the other."""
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
    atol = 1e-4  # [m, rad]: see the module docstring
    singles = []
    for b in range(2):
        one = make_env(load_env_config(TINY))
        one.reset(7 + b)
        singles.append(one.rollout(one.primitive_actions("PalmPress", params[b:b + 1], 8)))
        one.close()
    for b, out1 in enumerate(singles):
        assert any(o.contact.any() for o in out1), "the press should reach the dough"
        for o1, o2 in zip(out1, out2):
            s = o2.scene(b)
            for field in ("hand_particles", "object_particles", "qpos", "wrist_pose"):
                np.testing.assert_allclose(getattr(s, field), getattr(o1, field), atol=atol, err_msg=f"scene {b} {field}")
    # the wrong pairing (scene 0 of the batch against the single run of scene 1) is far outside
    wrong = max(np.abs(o2.scene(0).object_particles - o1.object_particles).max() for o1, o2 in zip(singles[1], out2))
    assert wrong > 100 * atol, f"scene 0 vs the other seed's run differs by only {wrong:.2e} m"
