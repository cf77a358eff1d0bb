"""The generated hands through the core's pipeline, as every other part of the project uses them:
registry -> Hand (URDF checked against the description) -> batched FK + particles, primitives,
and the headless SAPIEN articulation (with self-collision on: nothing may touch at rest)."""
from __future__ import annotations

import numpy as np
import pytest


pytestmark = pytest.mark.usefixtures("isolated_cache")


def _hand(uid):
    from crosshand.robots.hand import Hand
    from crosshand.robots.registry import get_description

    return Hand(get_description(uid))   # not get_hand: its lru cache would outlive the tmp cache


def test_human_follows_the_wrist_convention_through_the_core_fk():
    hand = _hand("human")
    kin = hand.kinematics("cpu", "float64")
    idx = {n: i for i, n in enumerate(hand.link_names)}
    q = np.zeros((2, hand.dof))
    q[1, hand.joint_names.index("index_mcp_flex")] = 1.0
    T = kin.link_poses(q).numpy()                                   # identity wrist
    tip, knuckle = T[0, idx["middle_tip"], :3, 3], T[0, idx["middle_proximal"], :3, 3]
    assert tip[0] - knuckle[0] > 0.09                                # fingers along +x
    assert T[0, idx["thumb_tip"], 1, 3] > T[0, idx["little_tip"], 1, 3] + 0.1   # thumb on +y
    drop = T[1, idx["index_tip"], 2, 3] - T[0, idx["index_tip"], 2, 3]
    assert drop < -0.05                                              # closing moves along -z (palm down)


def test_particles_cover_every_link_with_geometry_and_only_those():
    hand = _hand("human")
    counts = hand.particles().counts_per_link()
    geometric = {n for n in hand.link_names if hand.urdf.links[n].collisions}
    assert {n for n, c in counts.items() if c > 0} == geometric
    assert min(counts[n] for n in geometric) >= hand.description.particles.min_per_link
    assert sum(counts.values()) == hand.description.particles.count


def test_derived_primitives_exist_and_stay_inside_the_limits():
    rng = np.random.default_rng(0)
    for uid in ("human", "human/couple_dip=true", "procedural/0", "procedural/5"):
        hand = _hand(uid)
        prims = hand.primitives()
        has_thumb = any(f.is_thumb for f in hand.description.fingers.values())
        expect = {"FingersPinch", "PalmPress", "Push"} | ({"ThumbPinch"} if has_thumb else set())
        assert set(prims) == expect, uid
        for p in prims.values():
            for params in p.sample(4, rng):
                q = p.trajectory(params, steps=6).q
                assert np.all(q >= hand.lower - 1e-9) and np.all(q <= hand.upper + 1e-9), (uid, p.name)


@pytest.mark.parametrize("uid", ["human", "human/couple_dip=true", "procedural/2", "procedural/3"])
def test_sapien_articulation_matches_fk_and_holds_still_at_rest(uid):
    from crosshand.robots.sapien_hand import SapienHand, SapienHandConfig, create_headless_scene

    hand = _hand(uid)
    scene = create_headless_scene()
    sh = SapienHand(scene, hand, SapienHandConfig(self_collision=True))
    kin = hand.kinematics("cpu", "float64")
    for q in hand.sample_q(3, seed=1):
        sh.set_qpos(q)
        fk = kin.link_poses(q[None]).numpy()[0]
        assert np.abs(sh.link_poses()[:, :3, 3] - fk[:, :3, 3]).max() < 1e-5
    # Rest pose with self-collision on: no contact impulses, joints stay where they were put.
    sh.set_qpos(hand.rest_q)
    for _ in range(20):
        scene.step()
    assert all(np.abs(p.impulse).max() == 0 for c in scene.get_contacts() for p in c.points)
    assert np.abs(sh.joint_q() - hand.rest_q).max() < 1e-3
    if "couple_dip" in uid:   # mimic DIP follows 2/3 of PIP in the articulation
        q = hand.rest_q.copy()
        q[hand.joint_names.index("ring_pip")] = 1.2
        sh.set_joint_target(q)
        for _ in range(240):
            scene.step()
        full = sh.full_joint_q()
        assert abs(full["ring_pip"] - 1.2) < 0.05
        assert abs(full["ring_dip"] - 2 / 3 * full["ring_pip"]) < 0.02
