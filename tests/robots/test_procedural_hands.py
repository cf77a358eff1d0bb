"""Procedural hands: ranges, determinism, distinctness, collision-free layout, loading in
pytorch-kinematics and SAPIEN with agreeing FK, and the error paths of the generator."""
from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.robots.procedural.build import build_hand, finger_semantics
from crosshand.robots.procedural.checks import link_poses, mesh_overlaps
from crosshand.robots.procedural.generator import ProceduralHandConfig, procedural_hand_spec
from crosshand.robots.procedural.hands import procedural_description
from crosshand.robots.registry import get_description
from support.urdf_loading import load_in_pk_and_sapien, worst_fk_gap

DEG = math.pi / 180


pytestmark = pytest.mark.usefixtures("isolated_cache")


@pytest.fixture(scope="module")
def many_specs():
    return [procedural_hand_spec(s) for s in range(100)]


def test_counts_and_limits_stay_in_their_ranges_and_cover_them(many_specs):
    n_fingers, n_phal, thumbs = Counter(), Counter(), 0
    for spec in many_specs:
        n_fingers[len(spec.fingers)] += 1
        t = [f for f in spec.fingers if f.is_thumb]
        assert len(t) <= 1 and (not t or spec.fingers[0].is_thumb)   # the thumb comes first
        thumbs += len(t)
        for f in spec.fingers:
            n_phal[len(f.segments)] += 1
            for k, s in enumerate(f.segments):
                for j in s.joints:
                    if j.kind == "abd":
                        assert j.lower == -j.upper and 10 * DEG <= j.upper <= 25 * DEG
                    elif j.name.endswith("_j0_abd"):        # thumb palmar abduction
                        assert -13 * DEG <= j.lower < 0 < j.upper <= 50 * DEG
                    else:
                        assert -30 * DEG <= j.lower <= 0 and 50 * DEG <= j.upper <= 100 * DEG
                    assert abs(j.axis[2]) < 1e-12      # axes stay perpendicular to the segment
    assert set(n_fingers) == {2, 3, 4, 5}
    assert set(n_phal) == {2, 3, 4}
    assert 0.55 < thumbs / len(many_specs) < 0.85     # thumb_probability 0.7


def test_fingers_sit_side_by_side_without_overlapping_at_rest(many_specs):
    for spec in many_specs[:40]:
        edge = [f for f in spec.fingers if not f.is_thumb]
        ys = [f.base_xyz[1] for f in edge]
        assert ys == sorted(ys, reverse=True)                     # radial -> ulnar
        for a, b in zip(edge, edge[1:]):
            assert a.base_xyz[1] - b.base_xyz[1] > (a.segments[0].breadth + b.segments[0].breadth) / 2
    # Mesh check, independent of the generator's capsule approximation.
    for spec in many_specs[:12]:
        built = build_hand(spec)
        consecutive = {frozenset((a.name, b.name)) for f in spec.fingers for a, b in zip(f.segments, f.segments[1:])}
        assert mesh_overlaps(built.meshes, link_poses(built.model), consecutive) == [], spec.name


def test_same_seed_gives_byte_identical_files(tmp_path, monkeypatch):
    a = procedural_description(7)
    monkeypatch.setenv("CROSSHAND_CACHE", str(tmp_path))
    b = procedural_description(7)
    assert a.urdf != b.urdf
    assert Path(a.urdf).read_bytes() == Path(b.urdf).read_bytes()
    meshes = sorted(p.name for p in (Path(a.urdf).parent / "meshes").iterdir())
    assert meshes == sorted(p.name for p in (Path(b.urdf).parent / "meshes").iterdir())
    for m in meshes:
        assert (Path(a.urdf).parent / "meshes" / m).read_bytes() == (Path(b.urdf).parent / "meshes" / m).read_bytes()
    assert procedural_hand_spec(7) == procedural_hand_spec(7)


def test_different_seeds_give_different_hands():
    texts = {Path(procedural_description(s).urdf).read_text() for s in range(8)}
    assert len(texts) == 8
    assert procedural_hand_spec(3) != procedural_hand_spec(4)


def test_config_ranges_are_respected():
    cfg = ProceduralHandConfig(max_fingers=3, min_phalanges=3, max_phalanges=3, thumb_probability=0.0)
    for s in range(20):
        spec = procedural_hand_spec(s, cfg)
        assert 2 <= len(spec.fingers) <= 3 and not any(f.is_thumb for f in spec.fingers)
        assert all(len(f.segments) == 3 for f in spec.fingers)
    d = get_description("procedural/5,max_fingers=2,thumb_probability=1.0")
    assert list(d.fingers) == ["thumb", "finger1"] and d.fingers["thumb"].is_thumb


def test_description_semantics_match_the_urdf():
    import xml.etree.ElementTree as ET

    for s in range(6):
        d = get_description(f"procedural/{s}")
        root = ET.parse(d.urdf).getroot()
        links = {l.get("name") for l in root.findall("link")}
        revolute = [j.get("name") for j in root.findall("joint") if j.get("type") == "revolute"]
        assert d.dof == len(revolute) == len(d.joints) and sorted(d.joints) == sorted(revolute)
        assert d.base_link == "palm" and d.source == f"generated: procedural seed {s}"
        spec = procedural_hand_spec(s)
        assert list(d.fingers) == [f.name for f in spec.fingers]
        for sem in finger_semantics(spec):
            f = d.fingers[sem.name]
            assert f.tip_link in links and f.is_thumb == sem.is_thumb
            assert [j for j in f.joints if j not in f.spread_joints] == sem.flex_joints


def _sapien_vs_pk(d, rng, n_configs=3) -> float:
    chain, names, scene, art = load_in_pk_and_sapien(d.urdf)
    assert sorted(names) == sorted(d.joints)
    assert art is not None and art.dof == d.dof
    # At rest nothing interpenetrates: one step produces no contact impulse.
    art.set_qpos(np.zeros(art.dof, dtype=np.float32))
    scene.step()
    assert all(np.abs(p.impulse).max() == 0 for c in scene.get_contacts() for p in c.points), d.uid
    return worst_fk_gap(chain, names, art, rng, n_configs)


@pytest.mark.parametrize("seeds", [
    range(10),
    pytest.param(range(50), marks=pytest.mark.slow),
], ids=["10-seeds", "50-seeds"])
def test_procedural_hands_load_in_pytorch_kinematics_and_sapien(seeds):
    rng = np.random.default_rng(0)
    for s in seeds:
        assert _sapien_vs_pk(get_description(f"procedural/{s}"), rng) < 1e-5, s


@pytest.mark.parametrize("uid, words", [
    ("procedural", "need a seed"),
    ("procedural/abc", "seed 'abc' must be a non-negative integer"),
    ("procedural/-3", "non-negative integer"),
    ("procedural/3,min_fingers=1", "min_fingers = 1 must be an integer in \\[2, 5\\]"),
    ("procedural/3,max_phalanges=7", "max_phalanges"),
    ("procedural/3,min_fingers=5,max_fingers=3", "min_fingers = 5 exceeds max_fingers = 3"),
    ("procedural/3,thumb_probability=1.5", "thumb_probability"),
    ("procedural/3,palm_length=[0.1,0.05]", "palm_length"),
    ("procedural/3,palm_breadth=0.08", "palm_breadth"),
    ("procedural/3,n_legs=4", "n_legs"),
])
def test_malformed_generator_parameters_give_a_clear_error(uid, words):
    with pytest.raises(ConfigError, match=words):
        get_description(uid)


def test_bad_seed_types_are_rejected_in_python():
    for seed in (-1, 2.5, "7", True):
        with pytest.raises(ConfigError, match="seed"):
            procedural_hand_spec(seed)


def test_opposable_thumbs_can_reach_a_fingertip():
    """An opposable thumb is one whose tip meets some fingertip inside the joint limits."""
    from scipy.optimize import minimize

    from crosshand.robots.procedural.clearance import finger_capsules

    def tip(f, q):
        p0, p1, _, r1 = finger_capsules(f, q)[-1]
        return p1 + (p1 - p0) / np.linalg.norm(p1 - p0) * r1

    checked = 0
    for s in range(12):
        spec = procedural_hand_spec(s)
        if not spec.fingers[0].is_thumb:
            continue
        thumb, best = spec.fingers[0], np.inf
        for f in spec.fingers[1:]:
            js = [j for seg in thumb.segments + f.segments for j in seg.joints]
            bounds = [(j.lower, j.upper) for j in js]

            def gap(x):
                q = {j.name: v for j, v in zip(js, x)}
                return float(np.linalg.norm(tip(thumb, q) - tip(f, q)))

            best = min(best, minimize(gap, [lo + 0.4 * (hi - lo) for lo, hi in bounds], bounds=bounds,
                                      method="L-BFGS-B").fun)
            if best < 0.01:
                break
        assert best < 0.01, spec.name
        checked += 1
        if checked == 2:
            break
    assert checked == 2
