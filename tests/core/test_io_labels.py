"""Hidden parameters of measured-domain stand-ins live in label files, never in the data file."""
from __future__ import annotations

import json
import struct

import h5py
import numpy as np
import pytest

from crosshand.core.errors import SchemaError
from crosshand.core.io import (Hidden, find_hidden, read_episode, read_labels, split_hidden, synthetic_episode,
                    validate_episode, write_episode, write_labels)

SECRET_KEY = "secret_rate_dependence_zq"
SECRET_VALUE = 0.123456789012345


def _params():
    return {"material": {"E": 3.0e5, "yield_stress": Hidden(812.0)},
            "floor_friction": {"hidden": True, "mu": 0.41},
            "hidden": {SECRET_KEY: SECRET_VALUE},
            "gravity": 9.81}


def test_split_hidden():
    public, hidden = split_hidden(_params())
    assert public == {"material": {"E": 3.0e5}, "gravity": 9.81}
    assert hidden == {"material": {"yield_stress": 812.0}, "floor_friction": {"mu": 0.41}, SECRET_KEY: SECRET_VALUE}
    assert find_hidden(public) == []
    assert sorted(find_hidden(_params())) == ["params.floor_friction.hidden", "params.hidden",
                                              "params.material.yield_stress"]


def test_writer_refuses_hidden_params(tmp_path):
    ep = synthetic_episode(domain="real", embodiment="human")
    ep.meta.params = _params()
    with pytest.raises(SchemaError, match=r"params.material.yield_stress.*never go into the data file"):
        write_episode(tmp_path / "r.h5", ep)
    assert not (tmp_path / "r.h5").exists()


def test_labels_never_appear_in_the_data_file(tmp_path):
    data_dir, labels_dir = tmp_path / "data", tmp_path / "labels"
    ep = synthetic_episode(domain="real", embodiment="human")
    public, hidden = split_hidden(_params())
    ep.meta.params = public
    path = write_episode(data_dir / "human-plasticine-000000.h5", ep)
    label_file = write_labels(labels_dir, path, hidden)
    assert label_file == labels_dir / "human-plasticine-000000.json"
    assert read_labels(labels_dir, path) == json.loads(json.dumps(hidden))

    raw = path.read_bytes()
    for needle in (SECRET_KEY.encode(), repr(SECRET_VALUE).encode(), struct.pack("<d", SECRET_VALUE),
                   struct.pack("<f", SECRET_VALUE), b"yield_stress", b"0.41"):
        assert needle not in raw, needle
    seen = []
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: seen.extend([name, *obj.attrs.keys(), *map(str, obj.attrs.values())]))
        seen += [*f.attrs.keys(), *map(str, f.attrs.values())]
    assert not any(SECRET_KEY in s or "yield_stress" in s for s in seen)
    assert list(data_dir.iterdir()) == [path]  # nothing label-like beside the data
    assert read_episode(path).meta.params == public


def test_labels_refuse_the_episode_folder_and_report_missing(tmp_path):
    path = write_episode(tmp_path / "e.h5", synthetic_episode())
    with pytest.raises(SchemaError, match="folder other than the episode's own"):
        write_labels(tmp_path, path, {"mu": 0.3})
    with pytest.raises(SchemaError, match="no label file for episode e"):
        read_labels(tmp_path / "labels", path)
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "e.json").write_text('{"schema": "crosshand.labels", "schem')
    with pytest.raises(SchemaError, match="not valid JSON"):
        read_labels(tmp_path / "labels", path)


def test_data_file_with_hidden_markers_fails_validation(tmp_path):
    path = write_episode(tmp_path / "e.h5", synthetic_episode())
    with h5py.File(path, "r+") as f:
        f.attrs["params"] = json.dumps({"mu": {"hidden": True, "value": 0.3}})
    with pytest.raises(SchemaError, match=r"carries hidden parameters \['params.mu.hidden'\]"):
        validate_episode(path)


def test_labels_accept_numpy_values(tmp_path):
    write_labels(tmp_path / "labels", "ep", {"mu": np.float32(0.5), "g": np.array([0.0, 0.0, -9.81])})
    assert read_labels(tmp_path / "labels", "ep") == {"mu": 0.5, "g": [0.0, 0.0, -9.81]}
