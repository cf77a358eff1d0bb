"""Every way an episode file can be wrong gives a SchemaError that names the file and the problem."""
from __future__ import annotations

import re

import h5py
import numpy as np
import pytest

from crosshand.core.errors import SchemaError
from crosshand.core.io import EpisodeFile, read_episode, synthetic_episode, validate_episode, write_episode


@pytest.fixture()
def good(tmp_path):
    return write_episode(tmp_path / "good.h5", synthetic_episode(T=7))


def _edit(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)
    return path


def _replace(f, name, data):
    del f[name]
    f.create_dataset(name, data=data)


def _raises(path, pattern, reader=validate_episode):
    with pytest.raises(SchemaError) as e:
        reader(path)
    msg = str(e.value)
    assert msg.startswith(str(path)), msg
    assert re.search(pattern, msg), msg
    return msg


def test_valid_file_passes(good):
    info = validate_episode(good)
    assert (info.n_frames, info.n_hand, info.n_object, info.n_dof, info.n_links, info.n_wrist) == (7, 40, 60, 4, 3, 7)


def test_truncated_file(good):
    data = good.read_bytes()
    good.write_bytes(data[: len(data) // 2])
    _raises(good, "cannot open as HDF5 \\(truncated")
    _raises(good, "truncated", reader=read_episode)


def test_not_hdf5_and_missing(tmp_path):
    (tmp_path / "x.h5").write_text("hello")
    _raises(tmp_path / "x.h5", "cannot open as HDF5")
    _raises(tmp_path / "nope.h5", "not found")


def test_wrong_schema_version(good):
    _edit(good, lambda f: f.attrs.__setitem__("schema_version", np.int64(2)))
    _raises(good, "schema_version 2 is not supported by this reader \\(version 1; written by a newer crosshand")


def test_not_a_crosshand_file(tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    _raises(tmp_path / "other.h5", "not a crosshand episode file")


def test_missing_dataset(good):
    _edit(good, lambda f: f.__delitem__("contact"))
    _raises(good, "missing dataset contact")


def test_missing_attribute(good):
    _edit(good, lambda f: f.attrs.__delitem__("dt"))
    _raises(good, "missing root attribute 'dt'")


def test_inconsistent_frame_count(good):
    _edit(good, lambda f: _replace(f, "object/particles", np.zeros((8, 60, 3), np.float32)))
    _raises(good, r"dataset object/particles axis 0 is 8, expected T=7 \(from hand/particles shape \(7, 40, 3\)\)")


def test_actions_must_have_one_row_per_transition(good):
    _edit(good, lambda f: _replace(f, "action/qpos", np.zeros((7, 4), np.float32)))
    _raises(good, r"dataset action/qpos axis 0 is 7, expected T-1=6")


def test_wrong_dtype_and_bad_rank_listed_together(good):
    def edit(f):
        _replace(f, "hand/particles", np.zeros((7, 40, 3), np.float64))
        _replace(f, "hand/wrist_pose", np.zeros((7, 7, 1), np.float32))
    _edit(good, edit)
    msg = _raises(good, "dataset hand/particles has dtype float64, expected float32")
    assert "dataset hand/wrist_pose has shape (7, 7, 1), expected rank 2" in msg


def test_nan_in_data_names_dataset_and_frame(good):
    def edit(f):
        x = f["object/particles"][()]
        x[4, 10, 1] = np.nan
        f["object/particles"][...] = x
    _edit(good, edit)
    _raises(good, "dataset object/particles has 1 NaN/inf values, first at frame 4")
    _raises(good, "first at frame 4", reader=read_episode)
    with EpisodeFile(good) as f:  # windows check what they read: frames 0-3 are fine
        assert f.read(slice(0, 4)).n_frames == 4
        with pytest.raises(SchemaError, match="first at frame 4"):
            f.read(slice(3, 6))


def test_link_names_must_match_contact_columns(good):
    _edit(good, lambda f: f["hand/link_ids"].attrs.__setitem__(
        "link_names", np.array(["a", "b"], dtype=h5py.string_dtype())))
    _raises(good, "contact has 3 link columns but hand/link_ids attribute link_names lists 2 links")


def test_wrist_width_must_match_kind(good):
    _edit(good, lambda f: f["action/wrist"].attrs.__setitem__("kind", "delta"))
    _raises(good, "action/wrist has width 7 but action/wrist attribute kind 'delta' needs 6")


def test_displacement_must_match_hand_particles(good):
    def edit(f):
        d = f["action/hand_displacement"][()]
        d[2] += 0.001
        f["action/hand_displacement"][...] = d
    _edit(good, edit)
    _raises(good, r"action/hand_displacement differs .* by 0.001 m at transition 2")


# ---- the writer refuses what the reader would reject, and writes nothing ----

def _refused(tmp_path, ep, pattern):
    path = tmp_path / "bad.h5"
    with pytest.raises(SchemaError) as e:
        write_episode(path, ep)
    assert str(e.value).startswith(f"refusing to write {path}") and re.search(pattern, str(e.value)), str(e.value)
    assert not path.exists() and list(tmp_path.iterdir()) == []


def test_writer_refuses_nan_naming_dataset_and_frame(tmp_path):
    ep = synthetic_episode()
    ep.hand_qpos[2, 1] = np.inf
    _refused(tmp_path, ep, "dataset hand/qpos has 1 NaN/inf values, first at frame 2")
    ep = synthetic_episode()
    ep.action_wrist[3, 0] = np.nan
    _refused(tmp_path, ep, "dataset action/wrist has 1 NaN/inf values, first at transition 3")


def test_writer_refuses_bad_shapes_and_meta(tmp_path):
    ep = synthetic_episode()
    ep.action_qpos = ep.action_qpos[:-1]
    ep.meta.domain = "simulated"
    ep.meta.joint_names = ["j0"]
    msg_parts = ["meta.domain is 'simulated'", "action/qpos axis 0 is 4, expected T-1=5",
                 "hand/qpos has 4 joints but meta.joint_names lists 1"]
    _refused(tmp_path, ep, ".*".join(map(re.escape, msg_parts)))


def test_writer_refuses_single_frame_and_bad_quaternion_and_ids(tmp_path):
    _refused(tmp_path, synthetic_episode(T=1), "at least 2 frames")
    ep = synthetic_episode()
    ep.wrist_pose[1, 3:] = [0.5, 0, 0, 0]
    _refused(tmp_path, ep, r"hand/wrist_pose quaternion .* not unit at frame 1 \(norm 0.5\)")
    ep = synthetic_episode()
    ep.hand_link_ids[0] = 3
    _refused(tmp_path, ep, r"hand/link_ids has values in \[0, 3\], outside \[0, 3\)")
    ep = synthetic_episode()
    ep.extra = {"mask": np.ones((5, 60), bool)}
    _refused(tmp_path, ep, "per-frame extra 'mask' has shape \\(5, 60\\), expected \\[T=6")
