"""URDF loading and hand registry error paths: each names the file/element/variable at fault."""
from __future__ import annotations

import pytest

from crosshand.robots.asset_paths import ASSET_ROOT_ENV
from crosshand.core.errors import AssetError, ConfigError, RegistryError
from crosshand.robots.urdf import load_urdf

GOOD = """<robot name="toy">
  <link name="base"><collision><geometry><box size="0.02 0.02 0.02"/></geometry></collision></link>
  <link name="finger"><visual><geometry><mesh filename="meshes/finger.obj"/></geometry></visual></link>
  <joint name="j1" type="{jtype}">
    <parent link="base"/><child link="finger"/>
    <origin xyz="0 0 0.01" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="1.5" effort="1" velocity="1"/>
  </joint>
</robot>"""


def _write(tmp_path, text, mesh=True):
    (tmp_path / "meshes").mkdir(exist_ok=True)
    if mesh:
        (tmp_path / "meshes" / "finger.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    p = tmp_path / "toy.urdf"
    p.write_text(text)
    return p


def test_good_urdf_parses(tmp_path):
    r = load_urdf(_write(tmp_path, GOOD.format(jtype="revolute")))
    assert r.root == "base" and r.link_order == ["base", "finger"]
    j = r.joints["j1"]
    assert (j.lower, j.upper) == (0.0, 1.5) and j.origin[2, 3] == pytest.approx(0.01)
    assert r.links["finger"].visuals[0].mesh_path.name == "finger.obj"


def test_malformed_xml_names_the_file(tmp_path):
    p = _write(tmp_path, GOOD.format(jtype="revolute").replace("</robot>", "</robt>"))
    with pytest.raises(AssetError, match="toy.urdf: malformed XML"):
        load_urdf(p)


def test_missing_mesh_names_file_link_and_mesh(tmp_path):
    p = _write(tmp_path, GOOD.format(jtype="revolute"), mesh=False)
    with pytest.raises(AssetError) as e:
        load_urdf(p)
    msg = str(e.value)
    assert "toy.urdf" in msg and "link 'finger'" in msg and "meshes/finger.obj" in msg and "missing" in msg


def test_unknown_joint_type_names_the_joint(tmp_path):
    p = _write(tmp_path, GOOD.format(jtype="screw"))
    with pytest.raises(AssetError, match=r"toy.urdf: joint 'j1' has unknown or unsupported type 'screw'"):
        load_urdf(p)


def test_joint_to_unknown_link_and_mimic_of_unknown_joint(tmp_path):
    p = _write(tmp_path, GOOD.format(jtype="revolute").replace('<child link="finger"/>', '<child link="nail"/>'))
    with pytest.raises(AssetError, match="joint 'j1' refers to unknown link 'nail'"):
        load_urdf(p)
    p = _write(tmp_path, GOOD.format(jtype="revolute").replace("</joint>", '<mimic joint="j9"/></joint>'))
    with pytest.raises(AssetError, match="j9"):
        load_urdf(p)


def test_missing_asset_root_names_the_variable(tmp_path, monkeypatch):
    from crosshand.robots.hand import Hand
    from crosshand.robots.registry import get_description

    monkeypatch.setenv(ASSET_ROOT_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(AssetError, match=ASSET_ROOT_ENV):
        Hand(get_description("ability"))
    monkeypatch.setenv(ASSET_ROOT_ENV, str(tmp_path))  # exists, but holds no URDF
    with pytest.raises(AssetError, match="ability_hand_right.urdf") as e:
        Hand(get_description("ability"))
    assert ASSET_ROOT_ENV in str(e.value)


def test_unknown_uid_lists_known_hands():
    from crosshand.robots.registry import get_hand

    with pytest.raises(RegistryError) as e:
        get_hand("ability_v2")
    for uid in ("ability", "allegro", "xhand", "leap", "shadow", "shadow_no_forearm"):
        assert uid in str(e.value)


def test_description_that_disagrees_with_its_urdf(tmp_path):
    import yaml

    from crosshand.robots.hand import Hand
    from crosshand.robots.registry import hands_config_dir, load_description_yaml

    data = yaml.safe_load((hands_config_dir() / "ability.yaml").read_text())
    data["joints"] = [j if j != "index_q1" else "index_q2" for j in data["joints"]]
    data["fingers"]["index"]["joints"] = ["index_q2"]
    data.pop("primitives")
    p = tmp_path / "ability_bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"not listed: \['index_q1'\].*not actuated in the URDF: \['index_q2'\]"):
        Hand(load_description_yaml(p))
