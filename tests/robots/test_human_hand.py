"""The generated human hand: joint structure, cited anthropometry, mass properties, loading in
pytorch-kinematics and SAPIEN with agreeing FK, the wrist convention, and its error paths."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.robots.human import anthropometry as A
from crosshand.robots.human.generator import human_description
from crosshand.robots.human.hand import FINGERS, HumanHandParams, human_hand_spec
from crosshand.robots.procedural.build import build_hand
from crosshand.robots.procedural.checks import link_poses, mesh_overlaps
from crosshand.robots.registry import get_description
from support.urdf_loading import load_in_pk_and_sapien, worst_fk_gap


pytestmark = pytest.mark.usefixtures("isolated_cache")


@pytest.fixture(scope="module")
def human():
    return get_description("human")


def _joints(urdf: str) -> dict[str, ET.Element]:
    return {j.get("name"): j for j in ET.parse(urdf).getroot().findall("joint")}


def _xyz(el: ET.Element) -> np.ndarray:
    return np.array([float(v) for v in el.find("origin").get("xyz").split()])


def test_five_fingers_with_anatomical_joint_structure(human):
    assert list(human.fingers) == ["thumb", "index", "middle", "ring", "little"]
    assert [f for f, s in human.fingers.items() if s.is_thumb] == ["thumb"]
    assert human.fingers["thumb"].joints == ["thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp", "thumb_ip"]
    for f in FINGERS:
        assert human.fingers[f].joints == [f"{f}_mcp_abd", f"{f}_mcp_flex", f"{f}_pip", f"{f}_dip"]
        assert human.fingers[f].spread_joints == [f"{f}_mcp_abd"]
    assert human.dof == 20 and len(human.joints) == 20
    js = _joints(human.urdf)
    assert sum(j.get("type") == "revolute" for j in js.values()) == 20
    # The two MCP axes (and the two CMC axes) meet at one point and are orthogonal.
    for a, b in [("index_mcp_abd", "index_mcp_flex"), ("thumb_cmc_abd", "thumb_cmc_flex")]:
        assert np.allclose(_xyz(js[b]), 0.0)
        ax_a = np.array([float(v) for v in js[a].find("axis").get("xyz").split()])
        ax_b = np.array([float(v) for v in js[b].find("axis").get("xyz").split()])
        assert abs(ax_a @ ax_b) < 1e-12


def test_coupled_dip_is_a_two_thirds_mimic_of_pip():
    d = get_description("human/couple_dip=true")
    assert d.dof == 16 and not any(j.endswith("_dip") for j in d.joints)
    js = _joints(d.urdf)
    for f in FINGERS:
        m = js[f"{f}_dip"].find("mimic")
        assert m.get("joint") == f"{f}_pip"
        assert math.isclose(float(m.get("multiplier")), 2 / 3, rel_tol=1e-8)
    assert _joints(get_description("human").urdf)["index_dip"].find("mimic") is None


def test_segment_lengths_follow_buchholz_ratios_of_hand_length():
    # A non-default hand length catches numbers hard-coded for the 0.19 m hand.
    HL, HB = 0.17, 0.078
    d = human_description(HumanHandParams(hand_length=HL, hand_breadth=HB))
    js = _joints(d.urdf)
    for f in FINGERS:
        r = A.SEGMENT_LENGTH_RATIOS[f]
        # joint -> next joint along the finger, then the last joint -> fingertip site
        got = [np.linalg.norm(_xyz(js[n])) for n in (f"{f}_pip", f"{f}_dip", f"{f}_tip_joint")]
        assert np.allclose(got, np.array(r[1:]) * HL, atol=1e-9), f
    r = A.SEGMENT_LENGTH_RATIOS["thumb"]
    got = [np.linalg.norm(_xyz(js[n])) for n in ("thumb_mcp", "thumb_ip", "thumb_tip_joint")]
    assert np.allclose(got, np.array(r) * HL, atol=1e-9)
    # Metacarpals: every MCP lies its metacarpal length distal of the common CMC row, and the
    # middle fingertip of the open hand is exactly one hand length from the wrist crease.
    z_cmc = HL * (1 - sum(A.SEGMENT_LENGTH_RATIOS["middle"]))
    for f in FINGERS:
        assert math.isclose(_xyz(js[f"{f}_mcp_abd"])[2], z_cmc + A.SEGMENT_LENGTH_RATIOS[f][0] * HL, abs_tol=1e-9)
    tips = link_poses(build_hand(human_hand_spec(HumanHandParams(hand_length=HL, hand_breadth=HB))).model)
    assert np.allclose(tips["middle_tip"][:3, 3], [0.0, HB / 8, HL], atol=1e-9)
    # Finger spacing across the metacarpal breadth: MCP centres HB/4 apart.
    ys = [_xyz(js[f"{f}_mcp_abd"])[1] for f in FINGERS]
    assert np.allclose(np.diff(ys), -HB / 4, atol=1e-9)


def test_segment_widths_and_joint_limits_are_the_cited_values():
    spec = human_hand_spec()
    built = build_hand(spec)
    HB = A.DEFAULT_HAND_BREADTH
    for f in FINGERS + ("thumb",):
        names = [s.name for s in next(x for x in spec.fingers if x.name == f).segments]
        for name, ratio in zip(names, A.SEGMENT_BREADTH_RATIOS[f]):
            lo, hi = built.meshes[name].bounds
            # radial-ulnar extent = breadth, dorsal-volar = depth (tessellation lies inside: <2 %)
            assert 0.98 * ratio * HB <= hi[1] - lo[1] <= ratio * HB + 2e-7, name
            assert 0.98 * A.DEPTH_TO_BREADTH * ratio * HB <= hi[0] - lo[0] <= A.DEPTH_TO_BREADTH * ratio * HB + 2e-7
    lim = {j.name: (j.lower, j.upper) for j in built.model.joints if j.type == "revolute"}
    deg = lambda r: tuple(round(math.degrees(x), 6) for x in r)  # noqa: E731
    assert deg(lim["index_mcp_flex"]) == (-45, 90) and deg(lim["ring_pip"]) == (0, 100)
    assert deg(lim["little_dip"]) == (0, 90) and deg(lim["middle_mcp_abd"]) == (-20, 20)
    assert deg(lim["thumb_mcp"]) == (0, 50) and deg(lim["thumb_ip"]) == (-20, 80)
    assert deg(lim["thumb_cmc_flex"])[1] - deg(lim["thumb_cmc_flex"])[0] == 53  # Cooney 1981 arc


def test_masses_are_mesh_volume_times_density_with_physical_inertias(human):
    import trimesh

    root = ET.parse(human.urdf).getroot()
    total = 0.0
    for link in root.findall("link"):
        mass = float(link.find("inertial/mass").get("value"))
        total += mass
        mesh_el = link.find("collision/geometry/mesh")
        if mesh_el is None:
            assert mass <= 1e-4  # geometry-free joint intermediates and tip sites
            continue
        mesh = trimesh.load(Path(human.urdf).parent / mesh_el.get("filename"), force="mesh")
        assert mesh.is_watertight and mesh.is_convex
        assert math.isclose(mass, mesh.volume * 1100.0, rel_tol=1e-6)
        i = link.find("inertial/inertia")
        I = np.array([[float(i.get(a)) for a in row] for row in
                      (("ixx", "ixy", "ixz"), ("ixy", "iyy", "iyz"), ("ixz", "iyz", "izz"))])
        ev = np.sort(np.linalg.eigvalsh(I))
        assert ev[0] > 0 and ev[0] + ev[1] >= ev[2]
        com = np.array([float(v) for v in link.find("inertial/origin").get("xyz").split()])
        assert np.allclose(com, mesh.center_mass, atol=1e-7)
    # Whole-hand mass of the order of the literature's ~0.4-0.5 kg (0.6 % of body mass); our
    # hand starts at the wrist crease and carries no carpus, hence the lower bound.
    assert 0.2 < total < 0.6


def test_no_links_interpenetrate_at_rest_or_over_the_cmc_range():
    spec = human_hand_spec()
    built = build_hand(spec)
    consecutive = {frozenset((a.name, b.name)) for f in spec.fingers for a, b in zip(f.segments, f.segments[1:])}
    assert mesh_overlaps(built.meshes, link_poses(built.model), consecutive) == []
    js = {j.name: j for j in built.model.joints if j.type == "revolute"}
    for a in ("lower", "upper"):
        for b in ("lower", "upper"):
            q = {"thumb_cmc_abd": getattr(js["thumb_cmc_abd"], a), "thumb_cmc_flex": getattr(js["thumb_cmc_flex"], b)}
            assert [h for h in mesh_overlaps(built.meshes, link_poses(built.model, q), consecutive)
                    if "palm" in h] == []
    # Proximal phalanges never enter the palm over the MCP flexion range.
    for f in FINGERS:
        for lim in ("lower", "upper"):
            q = {f"{f}_mcp_flex": getattr(js[f"{f}_mcp_flex"], lim)}
            assert [h for h in mesh_overlaps(built.meshes, link_poses(built.model, q), consecutive)
                    if "palm" in h] == []


def test_thumb_tip_reaches_the_index_tip():
    """Opposition: a thumb-index tip pinch lies inside the joint limits."""
    from scipy.optimize import minimize

    built = build_hand(human_hand_spec())
    js = {j.name: j for j in built.model.joints if j.type == "revolute"}
    names = [n for n in js if n.startswith(("thumb", "index"))]
    bounds = [(js[n].lower, js[n].upper) for n in names]

    def gap(x):
        P = link_poses(built.model, dict(zip(names, x)))
        return float(np.linalg.norm(P["thumb_tip"][:3, 3] - P["index_tip"][:3, 3]))

    x0 = [lo + 0.4 * (hi - lo) for lo, hi in bounds]
    assert gap(x0) > 0.02
    assert minimize(gap, x0, bounds=bounds, method="L-BFGS-B").fun < 0.003


def test_loads_in_pytorch_kinematics_and_sapien_with_agreeing_fk(human):
    chain, names, _, art = load_in_pk_and_sapien(human.urdf)
    assert sorted(names) == sorted(human.joints)
    assert art.dof == 20
    assert worst_fk_gap(chain, names, art, np.random.default_rng(3), 8) < 1e-5


def test_wrist_mount_puts_palm_down_and_fingers_forward(human):
    from crosshand.core.frames import quat_to_matrix

    R = quat_to_matrix(np.array(human.wrist_mount.quat))
    assert np.allclose(R @ [1, 0, 0], [0, 0, -1])   # palm normal (hand +x) -> world -z
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])    # fingers (hand +z) -> world +x
    assert np.allclose(R @ [0, 1, 0], [0, 1, 0])    # thumb side -> +y (a right hand, palm down)


def test_same_parameters_give_identical_files_and_reuse_the_cache(tmp_path, monkeypatch):
    from crosshand.robots.procedural.export import cache_key

    a = human_description()
    monkeypatch.setenv("CROSSHAND_CACHE", str(tmp_path))
    b = human_description()
    assert a.urdf != b.urdf and Path(a.urdf).read_bytes() == Path(b.urdf).read_bytes()
    for m in (Path(a.urdf).parent / "meshes").iterdir():
        assert m.read_bytes() == (Path(b.urdf).parent / "meshes" / m.name).read_bytes()
    stamp = Path(b.urdf).stat().st_mtime_ns
    assert human_description().urdf == b.urdf and Path(b.urdf).stat().st_mtime_ns == stamp
    assert cache_key("human", 1, {"a": 1}) != cache_key("human", 2, {"a": 1})


@pytest.mark.parametrize("arg, words", [
    ("hand_length=2.0", "hand_length"),
    ("hand_breadth=0.11,hand_length=0.13", "hand_breadth / hand_length"),
    ("wingspan=3", "wingspan"),
    ("couple_dip=maybe", "couple_dip"),
    ("hand_length", "not of the form"),
])
def test_bad_parameters_name_the_parameter(arg, words):
    with pytest.raises(ConfigError, match=words):
        get_description(f"human/{arg}")
