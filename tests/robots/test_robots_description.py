"""HandDescription decoding/validation and the generator plumbing of the hand registry."""
from __future__ import annotations

import pytest

from crosshand.core.config import decode_config
from crosshand.core.errors import ConfigError, RegistryError
from crosshand.robots.description import HandDescription
from crosshand.robots import registry


def _minimal(**extra):
    d = {"uid": "toy", "urdf": "toy.urdf", "dof": 2, "joints": ["a", "b"], "base_link": "base"}
    d.update(extra)
    return d


def test_decode_fills_defaults_and_overrides():
    d = decode_config(HandDescription, _minimal(pd={"stiffness": 2.0, "overrides": {"b": {"damping": 0.5}}}))
    assert d.pd.gains("a").stiffness == 2.0 and d.pd.gains("a").damping == 0.05
    assert d.pd.gains("b").stiffness == 2.0 and d.pd.gains("b").damping == 0.5
    assert d.wrist_mount.quat == [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("extra, words", [
    ({"colour": "red"}, "colour"),
    ({"dof": 3}, "dof is 3"),
    ({"rest_pose": {"zz": 0.1}}, "'zz'"),
    ({"primitives": {"Pinch": {}}}, "known primitives"),
    ({"primitives": {"PalmPress": {"bounds": {"yaw": [0, 1]}}}}, "PalmPress.bounds"),
    ({"primitives": {"PalmPress": {"bounds": {"yaw": [1, 0], "dz": [0, 0]}}}}, "low <= high"),
    ({"fingers": {"index": {"joints": ["q"], "tip_link": "t"}}}, "fingers.index"),
    ({"particles": {"geometry": "surface"}}, "particles.geometry"),
    ({"primitives": {"PalmPress": {"bounds": {"yaw": [0, 1], "dz": [-0.01, 0]}, "start_pitch": 2.0}}},
     "PalmPress.start_pitch"),
    # a pinch without its descent (the maps written before pinches had one) is refused by name
    ({"primitives": {"ThumbPinch": {"bounds": {"yaw": [0, 1], "close": [0, 1]}}}}, r"\['close', 'dz', 'yaw'\]"),
    ({"primitives": {"ThumbPinch": {"bounds": {"yaw": [0, 1], "close": [0, 1], "dz": [-0.02, -0.01]},
                                    "yaw_pivot": [0.1]}}}, "ThumbPinch.yaw_pivot"),
])
def test_bad_descriptions_name_the_key(extra, words):
    with pytest.raises(ConfigError, match=words):
        decode_config(HandDescription, _minimal(**extra))


def test_generator_receives_the_argument_and_unknown_uid_lists_known(monkeypatch):
    monkeypatch.setattr(registry, "HAND_GENERATORS", registry.Registry("hand generator"))
    seen = []

    @registry.register_generator("toygen")
    def toygen(arg):
        seen.append(arg)
        return decode_config(HandDescription, _minimal(uid=f"toygen/{arg}"))

    assert registry.get_description("toygen/7").uid == "toygen/7"
    assert seen == ["7"]
    with pytest.raises(RegistryError) as e:
        registry.get_description("no_such_hand")
    assert "toygen" in str(e.value) and "no_such_hand" in str(e.value)
