"""Object perception on virtual-camera depth images of simulator scenes, against the simulator's truth.

Scene: a plasticine piece from the simulator's own dough sampler (crosshand.sim.envs.dough) on
the table, seen by the 4-camera ring of crosshand.sim.observe (640 x 480, D435 intrinsics, 0.55 m,
40 deg elevation) with the D435 noise model and 1 mm depth units (crosshand.real.drivers.sim_render).
Truth: the surface of the union of balls the cameras see (support.real_scenes), densely sampled.

Chamfer threshold (CD = mean NN distance both ways, m), derived:
  floor   = CD(FPS of `count` points of the true surface, the dense truth): what a perfect
            estimate scores; it is the sampling term (about half the particle spacing), computed
            here, not assumed.
  surface = each direction of the CD also sees the mean displacement e of the estimated surface.
            One return is off by mean |N(0, sigma)| = 0.8 sigma, sigma(z_far) = sigma_a + sigma_b z_far^2
            at the farthest camera distance; Poisson fits one smooth surface to the >= 10 returns of
            each cell, so its mean error is well under sigma / 4. The one-cell Gaussian smoothing rounds
            the edges by ~h, but only the strips within h of an edge (a few h / L of the area), so
            its mean share is under h / 4. e < (sigma_far + h) / 4, and threshold = floor + 2 e =
            floor + (sigma_far + h) / 2 (4.5 mm here against a measured 3.2-3.6 mm). A camera 1 cm
            off its calibration (a second, shifted shell: 5.2 mm measured), a table left in the
            cloud or a missing face exceed it.
"""
from __future__ import annotations

import copy
import functools

import numpy as np
import pytest

from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth
from crosshand.real.perception.cloud import chamfer
from crosshand.real.perception.object import ObjectPerceptionConfig, perceive_object
from crosshand.real.perception.rig import rig_from_observer
from crosshand.real.perception.surface import farthest_points, open3d_available
from crosshand.sim.envs.config import DoughConfig
from crosshand.sim.envs.dough import sample_dough
from crosshand.sim.observe import ring_cameras
from support.real_scenes import ball_union_surface

RADIUS = 0.003  # m: ball radius (the observer's default surface_radius)
DX = 0.005      # m: the simulator's default grid, particle spacing dx / 2 = 2.5 mm
COUNT = 300


def _scene(shape: str, seed: int = 0):
    x, rig, depths, truth, sigma = _rendered_scene(shape, seed)
    rig = copy.deepcopy(rig)
    return x, rig, rig.pinhole_cameras(), depths, truth, sigma


@functools.lru_cache(maxsize=2)
def _rendered_scene(shape: str, seed: int):
    rng = np.random.default_rng(seed)
    x, _, _ = sample_dough(DoughConfig(shape=shape, size=[0.05, 0.05], jitter=0.0), DX, rng)
    rig = rig_from_observer(ring_cameras(4))
    cams = rig.pinhole_cameras()
    render = SimDepthConfig(surface_radius=RADIUS)
    depths = [render_depth(c, x, render, rng) for c in cams]
    truth = ball_union_surface(x, RADIUS, np.random.default_rng(seed + 1))
    z_far = max(float(np.max(np.linalg.norm(x - c.eye, axis=1))) for c in cams)
    return x, rig, depths, truth, float(render.noise.sigma(z_far))


def _threshold(truth: np.ndarray, sigma_far: float, h: float) -> tuple[float, float]:
    floor = chamfer(truth[farthest_points(truth, COUNT)], truth)
    return floor, floor + 0.5 * (sigma_far + h)


@pytest.mark.parametrize("shape", ["cube", "cylinder"])
def test_grid_poisson_recovers_the_simulated_object_within_the_threshold(shape):
    x, rig, cams, depths, truth, sigma_far = _scene(shape)
    cfg = ObjectPerceptionConfig(count=COUNT, method="grid")
    est = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi)
    assert est.points.shape == (COUNT, 3) and est.points.dtype == np.float32
    floor, bound = _threshold(truth, sigma_far, cfg.grid_spacing)
    cd = chamfer(est.points, truth)
    assert cd < bound, f"{shape}: Chamfer {cd * 1e3:.2f} mm >= bound {bound * 1e3:.2f} mm (floor {floor * 1e3:.2f})"
    # the table was found where it is (z = 0 within a tenth of the RANSAC band) and is gone
    assert abs(est.table.offset) < 0.1 * cfg.plane_threshold and est.table.normal[2] > 0.9999
    assert est.points[:, 2].min() > -cfg.plane_threshold


def test_a_miscalibrated_camera_is_caught_by_the_threshold():
    """The same images perceived with camera 0's extrinsics 1 cm off (a bumped camera): its points
    form a second, displaced shell; the bound separates that from a good estimate."""
    x, rig, cams, depths, truth, sigma_far = _scene("cube")
    T = np.asarray(rig.cameras[0].T_world_cam)
    T[0, 3] += 0.01
    rig.cameras[0].T_world_cam = T.tolist()
    cfg = ObjectPerceptionConfig(count=COUNT, method="grid")
    est = perceive_object(depths, rig.pinhole_cameras(), cfg, rig.workspace_lo, rig.workspace_hi)
    _, bound = _threshold(truth, sigma_far, cfg.grid_spacing)
    assert chamfer(est.points, truth) > bound


def test_the_bottom_face_is_closed_on_the_table():
    """No camera sees the bottom; closing it on the table inside the footprint gives the estimate
    as large a share of points on the table as the truth has (within a third), and without the
    closure that share collapses."""
    x, rig, cams, depths, truth, sigma_far = _scene("cube")
    band = 0.002  # m: "on the table"

    def share_on_table(points):
        return float(np.mean(points[:, 2] < band))

    truth_share = share_on_table(truth[farthest_points(truth, COUNT)])
    closed = perceive_object(depths, cams, ObjectPerceptionConfig(count=COUNT), rig.workspace_lo, rig.workspace_hi)
    open_ = perceive_object(depths, cams, ObjectPerceptionConfig(count=COUNT, close_bottom=False),
                            rig.workspace_lo, rig.workspace_hi)
    assert abs(share_on_table(closed.points) - truth_share) < truth_share / 3
    assert share_on_table(open_.points) < truth_share / 3


def test_volume_sampling_fills_the_object_like_the_simulators_particles():
    """sample = volume: FPS of the interior, compared with the simulator's own particles (the
    volume representation of the env's object). Bound: the floor of an ideal volume sample plus the
    skin the balls add outside the outermost centres (radius r) plus h."""
    x, rig, cams, depths, truth, sigma_far = _scene("cube")
    cfg = ObjectPerceptionConfig(count=COUNT, method="grid", sample="volume")
    est = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi)
    floor = chamfer(x[farthest_points(x, COUNT)], x)
    cd = chamfer(est.points, x)
    assert cd < floor + RADIUS + sigma_far + cfg.grid_spacing
    # and it is a filling, not the surface: the surface estimate scores worse against the volume
    surf = perceive_object(depths, cams, ObjectPerceptionConfig(count=COUNT), rig.workspace_lo, rig.workspace_hi)
    assert chamfer(surf.points, x) > cd


@pytest.mark.skipif(not open3d_available(), reason="open3d (optional extra) not installed or its libusb missing")
def test_open3d_poisson_recovers_the_simulated_object_within_the_threshold():
    x, rig, cams, depths, truth, sigma_far = _scene("cube")
    cfg = ObjectPerceptionConfig(count=COUNT, method="open3d")
    est = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi)
    # open3d's octree at depth 7 over the ~8 cm padded box: cells of ~0.7 mm, so h = grid_spacing bounds it
    _, bound = _threshold(truth, sigma_far, cfg.grid_spacing)
    assert chamfer(est.points, truth) < bound


def test_an_empty_workspace_is_a_clear_error():
    rig = rig_from_observer(ring_cameras(2))
    cams = rig.pinhole_cameras()
    depths = [render_depth(c, None, SimDepthConfig(), np.random.default_rng(0)) for c in cams]
    from crosshand.core.errors import ConfigError

    with pytest.raises(ConfigError, match="object points after cleaning"):
        perceive_object(depths, cams, ObjectPerceptionConfig(), rig.workspace_lo, rig.workspace_hi)
