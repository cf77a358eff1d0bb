"""The shared URDF writer: round trip through a URDF parser, rpy conversion, determinism, errors."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from crosshand.core.errors import AssetError
from crosshand.robots.urdf_writer import (Inertial, Joint, Link, Mimic, UrdfModel, fmt, matrix_to_rpy,
                                rpy_to_matrix, urdf_string, write_urdf)


def _inertial():
    return Inertial(0.01, np.zeros(3), np.diag([1e-6, 1e-6, 1e-6]))


def _model(**joint_kw):
    j = dict(name="j1", type="revolute", parent="a", child="b", lower=-1.0, upper=1.0)
    j.update(joint_kw)
    return UrdfModel("toy", [Link("a", _inertial()), Link("b", _inertial()), Link("c", _inertial())],
                     [Joint(**j), Joint("j2", "revolute", "b", "c", np.array([0, 0, 0.05]), lower=0, upper=1,
                                        mimic=Mimic("j1", 0.5))])


def test_rpy_round_trip_including_gimbal_lock():
    rng = np.random.default_rng(0)
    for rpy in list(rng.uniform(-3, 3, (50, 3))) + [np.array([0.3, np.pi / 2, -0.2])]:
        R = rpy_to_matrix(rpy)
        assert np.allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-9)
    # URDF convention: fixed axes, R = Rz(y) Ry(p) Rx(r): a pure yaw of 90 deg maps x to y
    assert np.allclose(rpy_to_matrix([0, 0, np.pi / 2]) @ [1, 0, 0], [0, 1, 0])


def test_written_urdf_parses_back_with_the_same_numbers(tmp_path):
    import pytorch_kinematics as pk

    path = write_urdf(_model(xyz=np.array([0.01, -0.02, 0.03]), rpy=np.array([0.1, -0.2, 0.3])), tmp_path / "t.urdf")
    root = ET.parse(path).getroot()
    j1 = root.find("joint[@name='j1']")
    assert [float(v) for v in j1.find("origin").get("xyz").split()] == [0.01, -0.02, 0.03]
    assert float(j1.find("limit").get("lower")) == -1.0
    m = root.find("joint[@name='j2']/mimic")
    assert m.get("joint") == "j1" and float(m.get("multiplier")) == 0.5
    chain = pk.build_chain_from_urdf(path.read_bytes())
    assert chain.get_joint_parameter_names() == ["j1", "j2"]


def test_output_is_byte_stable_and_has_no_negative_zero():
    assert urdf_string(_model()) == urdf_string(_model())
    assert fmt(-0.0) == "0" and fmt(-1e-20) == "0" and fmt(0.1) == "0.1"
    assert "-0 " not in urdf_string(_model(xyz=np.array([-0.0, 0.0, -0.0])))


@pytest.mark.parametrize("kw, words", [
    (dict(parent="zz"), "link 'zz' does not exist"),
    (dict(lower=1.0, upper=-1.0), "lower limit"),
    (dict(axis=np.array([0.0, 0.0, 2.0])), "not a unit vector"),
    (dict(type="ball"), "type 'ball'"),
    (dict(child="c"), "link .c. has two parent joints"),
])
def test_malformed_models_name_the_joint(kw, words):
    with pytest.raises(AssetError, match=words):
        urdf_string(_model(**kw))


def test_unphysical_inertia_and_bad_mimic_are_rejected():
    m = _model()
    m.links[1].inertial = Inertial(0.01, np.zeros(3), np.diag([1e-6, 1e-6, 5e-6]))  # 1+1 < 5
    with pytest.raises(AssetError, match="link 'b': inertia is not physical"):
        urdf_string(m)
    m = _model()
    m.joints[1].mimic = Mimic("nope")
    with pytest.raises(AssetError, match="mimic leader 'nope'"):
        urdf_string(m)


def test_a_closed_loop_has_no_root():
    m = _model()
    m.joints.append(Joint("j3", "fixed", "c", "a"))
    with pytest.raises(AssetError, match="expected one root link"):
        urdf_string(m)
