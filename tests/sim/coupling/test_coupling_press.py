"""A palm press into plasticine through the two-way coupling: the wrist goes down into the dough
and back up; no particle tunnels into a link; the volume is kept; the dough stays deformed."""
from __future__ import annotations

import numpy as np
import pytest

TINY = "configs/envs/plasticine_tiny.yaml"


@pytest.fixture(scope="module")
def press(ti_backend):
    from crosshand.sim.coupling.inspect import collider_sdf, max_penetration, material_volume
    from crosshand.sim.envs import load_env_config, make_env
    from crosshand.sim.envs.base import Action

    env = make_env(load_env_config(TINY))
    obs = env.reset(0)
    x0 = env.dough_particles(0)
    top0 = float(x0[:, 2].max())
    H = obs.hand_particles[0]
    lo, hi = x0.min(0), x0.max(0)
    over = np.all((H[:, :2] > lo[:2]) & (H[:, :2] < hi[:2]), axis=1)
    depth = float(H[over, 2].min() - top0) + 0.012  # the hand over the dough ends 1.2 cm below its top
    z0 = float(obs.wrist_pose[0, 2])
    q_hold, w0 = obs.qpos.copy(), obs.wrist_pose.copy()
    n_down, n_hold, n_up = 8, 3, 8
    offsets = list(np.linspace(0, depth, n_down + 1)[1:]) + [depth] * n_hold + list(np.linspace(depth, 0, n_up + 1)[1:]) + [0.0] * 2
    rec = {"z": [], "target": [], "pen": [], "vol": [], "contact": [], "fz": [], "flags": [], "gap": [],
           "ref_gap": [], "link_force": []}
    V0 = material_volume(env.solver.get_state(), 0)
    effect = env.solver.effects["hand"]
    for d in offsets:
        w = w0.copy()
        w[0, 2] = z0 - d
        obs = env.step(Action(q_hold, w))
        st = env.solver.get_state()
        rec["z"].append(float(obs.wrist_pose[0, 2]))
        rec["target"].append(z0 - d)
        rec["pen"].append(max_penetration(effect, 0, st.active_x(0)))
        rec["vol"].append(material_volume(st, 0) / V0)
        rec["contact"].append(bool(obs.contact.any()))
        rec["fz"].append(float(env.coupling.state.force[0, :, 2].sum()))
        # the reference gap per link: every active particle against every shape (no bounding-sphere
        # filter), by the inspection module's SDFs
        phi = collider_sdf(effect, 0, st.active_x(0)).min(axis=1)  # [S]
        ref = np.full(len(env.link_names), np.inf)
        np.minimum.at(ref, env.colliders.shape_link, phi)
        rec["flags"].append(obs.contact[0].copy())
        rec["gap"].append(env.coupling.state.gap[0].copy())
        rec["ref_gap"].append(ref)
        rec["link_force"].append(np.linalg.norm(env.coupling.state.force[0], axis=-1))
    rec.update(z0=z0, depth=depth, x0=x0, x1=env.dough_particles(0), dx=env.solver.dx,
               contact_distance=env.coupling.contact_distance, contact_force=env.coupling.config.contact_force,
               n_down=n_down, n_hold=n_hold)
    yield rec
    env.close()


def test_press_no_particle_tunnels_into_a_link(press):
    assert max(press["pen"]) < 0.5 * press["dx"], f"deepest particle {max(press['pen']):.4f} m inside a link"


def test_press_preserves_volume_within_5_percent(press):
    v = np.array(press["vol"])
    assert np.all(np.abs(v - 1.0) < 0.05), f"volume ratio range {v.min():.4f}..{v.max():.4f}"


def test_wrist_moves_down_into_the_dough_and_back_up(press):
    z, tgt = np.array(press["z"]), np.array(press["target"])
    bottom = press["n_down"] + press["n_hold"] - 1
    # down: the wrist reaches its target inside the dough (the dough resists, so a few mm lag at most)
    assert z[bottom] < press["z0"] - press["depth"] + 0.004, (z[bottom], press["z0"] - press["depth"])
    assert abs(z[-1] - press["z0"]) < 0.002, (z[-1], press["z0"])  # and back up
    # the dough pushed back on the hand while it was in contact
    assert any(press["contact"][press["n_down"] // 2:bottom + 1])
    assert max(press["fz"]) > 0.2, max(press["fz"])
    # back at the start height: no contact, and at most a graze of the contact layer (the dough,
    # flattened and wider, can reach into the dx / 2 skin): under 1e-4 of the peak push
    assert not press["contact"][-1] and abs(press["fz"][-1]) < 1e-4 * max(press["fz"])


def test_press_leaves_the_dough_flattened(press):
    """Plastic: after the hand left, the dough stays lower and wider than it was."""
    x0, x1 = press["x0"], press["x1"]
    msg = (f"mean z {x0[:, 2].mean():.4f} -> {x1[:, 2].mean():.4f}, 90% z {np.percentile(x0[:, 2], 90):.4f} -> "
           f"{np.percentile(x1[:, 2], 90):.4f}, xy spread {x0[:, :2].std():.4f} -> {x1[:, :2].std():.4f}")
    assert x1[:, 2].mean() < x0[:, 2].mean() - 0.002, msg
    assert x1[:, :2].std() > x0[:, :2].std() + 0.0005, msg  # floor friction 0.5 limits the spreading


def test_contact_means_a_particle_within_the_contact_distance_or_a_push(press):
    """No flag while no particle is within d_c = dx / 2 of a link's surface and the link's reaction
    is at most contact_force; the flag is on once either holds. The gap is compared with the
    reference (all particles, all shapes) to the rounding of a float64 SDF evaluation (~16
    roundings of 0.1 m values); a flag may differ from the reference only where the reference gap
    lies within that tolerance of d_c."""
    from support.tolerance import rounding_atol

    d_c = press["contact_distance"]
    assert d_c == 0.5 * press["dx"]
    atol = rounding_atol(np.float64, 0.1, 16)
    ref = np.array(press["ref_gap"])       # [T, L]
    gap = np.array(press["gap"])
    flags = np.array(press["flags"])
    near = ref < d_c                        # the gap is exact where a particle is within reach (d_c)
    np.testing.assert_allclose(gap[near], ref[near], atol=atol)
    assert np.all(gap[~near] >= ref[~near] - atol)  # beyond it particles are skipped, never misjudged
    force = np.array(press["link_force"])  # [T, L] N, the same numbers the flags saw
    F_c = press["contact_force"]
    decided = np.abs(ref - d_c) > atol
    np.testing.assert_array_equal(flags[decided], ((ref < d_c) | (force > F_c))[decided])
    assert (ref < d_c).any(), "the press should bring particles within the contact distance"
    # the reason for the definition: the grid pushes on links before any particle is that close
    # (nodes get mass from particles up to ~1.5 dx away), so a small reaction alone is not contact
    assert np.any((force > 1e-4) & ~flags), "expected reactions on links that no particle touches"
