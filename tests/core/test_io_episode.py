"""Episode files: exact round-trip of every field and attribute, windows, compression, atomicity."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from crosshand.core.errors import SchemaError
from crosshand.core.io import (DATASETS, SCHEMA_VERSION, Episode, EpisodeFile, completed_episodes, episode_path, read_episode,
                    synthetic_episode, validate_episode, write_episode)
from crosshand.core.paths import REPO_ROOT

ROOT = REPO_ROOT


def _full_episode() -> Episode:
    ep = synthetic_episode(T=7, n_hand=30, n_object=25, n_dof=5, n_links=4, seed=3)
    ep.meta.params = {"material": {"E": 3.1e5, "nu": 0.3, "yield_stress": 812.5}, "effects": ["gravity", "floor"],
                      "tiny": 1e-300, "name": "plasticine-é"}
    ep.meta.config = "mpm:\n  grid: 64\n  dt: 1.0e-4\n"
    ep.meta.seed = 2**40 + 7
    ep.meta.code_version = "crosshand test"
    ep.extra = {"object_visible": np.random.default_rng(0).random((7, 25)) > 0.3,
                "depth_noise": np.linspace(0, 1, 7).astype(np.float64)}
    ep.extra_static = {"camera_intrinsics": np.eye(3)[None].repeat(2, 0), "camera_ids": np.array([3, 9], np.int16)}
    return ep


def _assert_same(a: Episode, b: Episode) -> None:
    assert dataclasses.asdict(a.meta) == dataclasses.asdict(b.meta)
    for spec in DATASETS:
        x, y = getattr(a, spec.field), getattr(b, spec.field)
        assert x.dtype == y.dtype == spec.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), spec.path
    for table in ("extra", "extra_static"):
        ta, tb = getattr(a, table), getattr(b, table)
        assert ta.keys() == tb.keys()
        for k in ta:
            assert ta[k].dtype == tb[k].dtype and np.array_equal(ta[k], tb[k]), k


@pytest.mark.parametrize("compression", [None, "gzip", "lzf"])
def test_round_trip_exact(tmp_path, compression):
    ep = _full_episode()
    path = write_episode(tmp_path / "ep.h5", ep, compression=compression)
    back = read_episode(path)
    expected = ep.with_displacement()  # stored as written: f32 particles, displacement filled
    _assert_same(back, expected)
    assert back.meta.schema_version == SCHEMA_VERSION and back.meta.seed == 2**40 + 7
    assert back.meta.params["name"] == "plasticine-é" and back.meta.params["tiny"] == 1e-300
    assert np.array_equal(back.hand_displacement, ep.hand_particles[1:] - ep.hand_particles[:-1])
    with h5py.File(path) as f:  # the self-describing attributes are really in the file
        assert f.attrs["schema"] == "crosshand.episode" and f.attrs["units"].startswith("SI")
        assert f.attrs["frame"].startswith("world z-up") and f.attrs["dt"] == ep.meta.dt
        if compression:
            ds = f["object/particles"]
            assert ds.compression == compression and ds.chunks[1:] == (25, 3)  # chunked by whole frames


def test_created_and_code_version_are_filled(tmp_path):
    ep = synthetic_episode()
    ep.meta.created = None
    ep.meta.code_version = None
    back = read_episode(write_episode(tmp_path / "e.h5", ep))
    assert back.meta.created[:2] == "20" and back.meta.created.endswith("+00:00")
    assert back.meta.code_version.startswith("crosshand ")


@pytest.mark.parametrize("window", [slice(0, 2), slice(2, 5), slice(5, None), slice(-3, -1), 4])
def test_partial_reads_equal_slices_of_full_read(tmp_path, window):
    ep = _full_episode()
    path = write_episode(tmp_path / "ep.h5", ep, compression="gzip", chunk_frames=2)
    full = read_episode(path)
    part = read_episode(path, frames=window)
    a, b, _ = (window if isinstance(window, slice) else slice(window, window + 1)).indices(full.n_frames)
    assert np.array_equal(part.object_particles, full.object_particles[a:b])
    assert np.array_equal(part.hand_displacement, full.hand_displacement[a:b - 1])
    assert np.array_equal(part.extra["object_visible"], full.extra["object_visible"][a:b])
    _assert_same(part, full.frames(window))  # in-memory windows follow the same rule
    with EpisodeFile(path) as f:
        assert np.array_equal(f.dataset("action/qpos", window), full.action_qpos[a:b - 1])
        assert np.array_equal(f.dataset("extra/camera_intrinsics", window), full.extra_static["camera_intrinsics"])


def test_strided_window_is_refused(tmp_path):
    path = write_episode(tmp_path / "e.h5", synthetic_episode())
    with pytest.raises(ValueError, match="contiguous"):
        read_episode(path, frames=slice(0, 4, 2))


def test_failure_mid_write_leaves_previous_file_intact(tmp_path, monkeypatch):
    path = tmp_path / "ep.h5"
    first = synthetic_episode(seed=1)
    write_episode(path, first)
    real_create = h5py.Group.create_dataset
    calls = {"n": 0}

    def failing_create(self, name, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 4:
            raise OSError("simulated crash: disk full")
        return real_create(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing_create)
    with pytest.raises(OSError, match="simulated crash"):
        write_episode(path, synthetic_episode(seed=2))
    monkeypatch.undo()
    _assert_same(read_episode(path), first.with_displacement())
    assert [p.name for p in tmp_path.iterdir()] == ["ep.h5"]  # the temp file is gone too


def test_killed_writer_leaves_no_file_and_resume_cleans_up(tmp_path):
    path = episode_path(tmp_path, "toyhand", "push", 3)
    code = ("import os, h5py, crosshand.core.io as s\n"
            "real = h5py.Group.create_dataset\n"
            "def die(self, name, *a, **k):\n"
            "    if name == 'action/qpos': os._exit(7)  # hard kill halfway through the datasets\n"
            "    return real(self, name, *a, **k)\n"
            "h5py.Group.create_dataset = die\n"
            f"s.write_episode({str(path)!r}, s.synthetic_episode())\n")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 7
    assert not path.exists()
    leftovers = list(path.parent.iterdir())
    assert len(leftovers) == 1 and leftovers[0].name.endswith(".tmp")
    done = completed_episodes(tmp_path)
    assert done.paths == [] and done.removed_temp == leftovers and not leftovers[0].exists()
    write_episode(path, synthetic_episode())  # the resumed run writes it whole
    assert completed_episodes(tmp_path).paths == [path]
    assert validate_episode(path).n_frames == 6


def test_written_dtypes_follow_schema_whatever_the_input(tmp_path):
    ep = synthetic_episode()
    ep.hand_particles = ep.hand_particles.astype(np.float64)
    ep.hand_link_ids = ep.hand_link_ids.astype(np.int64)
    ep.contact = ep.contact.astype(np.uint8)
    back = read_episode(write_episode(tmp_path / "e.h5", ep))
    assert back.hand_particles.dtype == np.float32 and back.hand_link_ids.dtype == np.int32
    assert back.contact.dtype == np.bool_


def test_real_domain_episode_round_trips_without_correspondence(tmp_path):
    ep = synthetic_episode(domain="real", embodiment="human")
    back = read_episode(write_episode(tmp_path / "r.h5", ep))
    assert back.domain == "real" and back.has_correspondence is False
    info = validate_episode(tmp_path / "r.h5")
    assert (info.domain, info.embodiment, info.n_object) == ("real", "human", 60)
