"""Rig calibration files: round trip, validation, and the shipped simulated rig."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.core.paths import REPO_ROOT
from crosshand.real.perception.rig import load_rig, rig_from_observer, save_rig
from crosshand.sim.observe import ring_cameras
from crosshand.sim.observe.camera import PinholeCamera


def test_rig_file_round_trips_to_the_same_cameras(tmp_path):
    rig = rig_from_observer(ring_cameras(3), name="three")
    path = save_rig(rig, tmp_path / "three.yaml")
    back = load_rig(path)
    for a, b, cfg in zip(rig.pinhole_cameras(), back.pinhole_cameras(), ring_cameras(3)):
        sim = PinholeCamera.from_config(cfg)
        np.testing.assert_array_equal(a.K, b.K)  # YAML floats round-trip exactly (repr)
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        np.testing.assert_array_equal(b.T_world_cam, sim.T_world_cam)


def test_bad_calibrations_are_refused(tmp_path):
    rig = rig_from_observer(ring_cameras(1))
    rig.cameras[0].T_world_cam = (np.diag([1.0, 1.0, -1.0, 1.0])).tolist()  # a reflection
    with pytest.raises(ConfigError, match="proper rotation"):
        save_rig(rig, tmp_path / "bad.yaml")
    with pytest.raises(ConfigError, match="not found"):
        load_rig(tmp_path / "missing.yaml")
    good = save_rig(rig_from_observer(ring_cameras(1)), tmp_path / "good.yaml")
    with pytest.raises(ConfigError, match="K"):
        load_rig(good, ["cameras=[{K: [[1, 0], [0, 1]]}]"])


def test_shipped_sim_rig_is_the_observers_ring():
    rig = load_rig(REPO_ROOT / "configs" / "real" / "sim_ring4.yaml")
    for cam, cfg in zip(rig.pinhole_cameras(), ring_cameras(4)):
        np.testing.assert_allclose(cam.T_world_cam, PinholeCamera.from_config(cfg).T_world_cam, atol=1e-12)
