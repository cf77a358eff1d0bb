"""Perception's memory (crosshand.real.perception.memory): what no camera sees now is carried from
the frame before, except where the hand now is.

Closed forms on one camera and hand-made depth images (the evidence rule), a box's signed distance,
then a simulated scene: the simulator's dough cube on the 4-camera ring (as test_perception_object),
first seen whole (frame A), then with a plate (the "hand", its mesh given to perception as a robot
hand's FK mesh would be) over the half y < 0 of its top (frame B)."""
from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from crosshand.real.drivers.sim_render import SimDepthConfig, render_depth
from crosshand.real.perception.cloud import chamfer
from crosshand.real.perception.memory import carried, evidence, signed_distance_to_mesh
from crosshand.real.perception.object import ObjectPerceptionConfig, perceive_object
from crosshand.real.perception.rig import rig_from_observer
from crosshand.real.perception.surface import farthest_points
from crosshand.sim.envs.config import DoughConfig
from crosshand.sim.envs.dough import sample_dough
from crosshand.sim.observe import ring_cameras
from support.real_scenes import ball_union_surface

RADIUS = 0.003  # m: the balls the cameras see around the dough's particles
COUNT = 300
TOL = ObjectPerceptionConfig().memory_tolerance


def _box(extents, centre):
    import trimesh

    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def _one_pixel_image(cam, point, measured):
    """A depth image that is 0 (no return) everywhere but at the pixel `point` projects to."""
    (u, v), = np.floor(cam.project(point[None])[0]).astype(int)
    img = np.zeros((cam.height, cam.width), np.float32)
    img[v, u] = measured
    return img


def test_a_return_at_or_beyond_a_remembered_point_is_evidence_a_nearer_one_or_none_is_not():
    cam = rig_from_observer(ring_cameras(1)).pinhole_cameras()[0]
    p = np.array([0.0, 0.0, 0.02])
    z = float(cam.project(p[None])[1][0])
    cases = {z: True,                    # seen again
             z + 0.5 * TOL: True,        # seen again, within the noise
             z + 0.05: True,             # seen through: free space where the point was
             z - 0.5 * TOL: True,        # nearer, but within the noise: still the point
             z - 2 * TOL: False,         # something in front of it
             0.0: False}                 # no return
    for measured, told in cases.items():
        depth = _one_pixel_image(cam, p, measured)
        assert evidence(p[None], [depth], [cam], TOL)[0] == told, (measured - z, told)
    # behind the camera: out of its view, no evidence whatever the image holds
    behind = cam.eye + (cam.eye - p)
    assert not evidence(behind[None], [np.full((cam.height, cam.width), z, np.float32)], [cam], TOL)[0]
    # one camera with evidence is enough among several without
    seen, blind = _one_pixel_image(cam, p, z), _one_pixel_image(cam, p, 0.0)
    assert evidence(p[None], [blind, seen, blind], [cam, cam, cam], TOL)[0]


def test_signed_distance_of_a_box_and_of_overlapping_pieces():
    """A 4 x 6 x 8 cm box at the origin: inside, the distance to the nearest face, negative; outside
    along x, the gap. Two overlapping copies (a hand's link pieces overlap at the joints) are still
    inside by the same amount (the winding number is 2 there, the sign stays negative)."""
    v, f = _box((0.04, 0.06, 0.08), (0.0, 0.0, 0.0))
    pts = np.array([[0.0, 0.0, 0.0], [0.015, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.1]])
    want = np.array([-0.02, -0.005, 0.03, 0.06])
    # float32 vertices and queries (warp): ~1e-9 m rounding on centimetre coordinates
    np.testing.assert_allclose(signed_distance_to_mesh(pts, v, f), want, atol=1e-6)
    v2, f2 = np.concatenate([v, v]), np.concatenate([f, f + len(v)])
    np.testing.assert_allclose(signed_distance_to_mesh(pts[:2], v2, f2), want[:2], atol=1e-6)


def test_a_hidden_point_is_carried_unless_the_hand_now_holds_it():
    cam = rig_from_observer(ring_cameras(1)).pinhole_cameras()[0]
    p = np.array([0.0, 0.0, 0.02])
    z = float(cam.project(p[None])[1][0])
    hidden = _one_pixel_image(cam, p, z - 0.03)  # the hand 3 cm in front of it
    far_box = _box((0.01, 0.01, 0.01), (0.0, 0.05, 0.05))
    around = _box((0.01, 0.01, 0.01), tuple(p))
    assert carried(p[None], [hidden], [cam], TOL, far_box)[0]
    assert not carried(p[None], [hidden], [cam], TOL, around)[0]
    assert not carried(p[None], [_one_pixel_image(cam, p, z)], [cam], TOL, far_box)[0]


@functools.lru_cache(maxsize=1)
def _scene():
    rng = np.random.default_rng(0)
    x, _, _ = sample_dough(DoughConfig(shape="cube", size=[0.05, 0.05], jitter=0.0), 0.005, rng)
    rig = rig_from_observer(ring_cameras(4))
    cams = rig.pinhole_cameras()
    render = SimDepthConfig(surface_radius=RADIUS)
    cfg = ObjectPerceptionConfig(count=COUNT)
    first = perceive_object([render_depth(c, x, render, rng) for c in cams], cams, cfg, rig.workspace_lo,
                            rig.workspace_hi)
    top = float(x[:, 2].max()) + RADIUS

    def with_plate(bottom: float):
        """Frame B: a 9 x 5 x 0.6 cm plate with its bottom at `bottom`, over y in [-5, 0] cm."""
        plate = _box((0.09, 0.05, 0.006), (0.0, -0.025, bottom + 0.003))
        depths = [render_depth(c, x, render, rng, hand_mesh=plate) for c in cams]
        return plate, depths

    return x, rig, cams, cfg, first, top, with_plate


def _uncovered(reference: np.ndarray, cloud: np.ndarray, radius: float = 0.003) -> float:
    """Share of the reference cloud's points with no point of `cloud` within radius (3 mm: about two
    return spacings of a 640 x 480 D435 at 0.55 m, so a surface seen again is covered)."""
    return float(np.mean(cKDTree(cloud).query(reference, distance_upper_bound=radius)[0] > radius))


def test_without_a_hand_almost_nothing_is_carried():
    """The same dough seen again: a remembered point is carried only if every camera that has it in
    view reads nearer by more than TOL; for a point seen again that takes a noise excursion of
    TOL / (sqrt 2 sigma) ~ 2.2 standard deviations (sigma <= 1.9 mm at the farthest 0.6 m), a 1.4 %
    chance for a point one camera sees, less for more: at most 2 % of the cloud."""
    x, rig, cams, cfg, first, top, _ = _scene()
    rng = np.random.default_rng(5)
    again = perceive_object([render_depth(c, x, SimDepthConfig(surface_radius=RADIUS), rng) for c in cams], cams,
                            cfg, rig.workspace_lo, rig.workspace_hi, previous=first)
    assert again.counts["carried"] <= 0.02 * len(first.cloud)


def test_the_part_the_hand_hides_is_remembered_exactly():
    """Plate 6 mm over the top: without memory a large share of frame A's cloud has no point near it
    in frame B's; with memory the hidden points are A's own (distance 0), so almost all is covered."""
    x, rig, cams, cfg, first, top, with_plate = _scene()
    plate, depths = with_plate(top + 0.006)
    alone = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi, hand_mesh=plate)
    remembered = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi, hand_mesh=plate,
                                 previous=first)
    assert _uncovered(first.cloud, alone.cloud) > 0.2
    assert _uncovered(first.cloud, remembered.cloud) < 0.02
    # what was carried is frame A's points themselves, bit for bit
    d = cKDTree(first.cloud).query(remembered.cloud)[0]
    assert np.count_nonzero(d == 0.0) >= remembered.counts["carried"] > 0.2 * len(first.cloud)


def test_what_the_hand_now_occupies_is_not_remembered_and_the_estimate_stays_whole():
    """Plate pushed 4 mm into the top: frame A's points inside it are dropped, the rest of the hidden
    half is carried. Bound on the particles: that of test_perception_object (floor + (sigma_far + h)
    / 2 against the true surface); without memory the hidden half is missing and the estimate
    exceeds it."""
    x, rig, cams, cfg, first, top, with_plate = _scene()
    plate, depths = with_plate(top - 0.004)
    assert np.count_nonzero(signed_distance_to_mesh(first.cloud, *plate) < 0) > 100
    alone = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi, hand_mesh=plate)
    remembered = perceive_object(depths, cams, cfg, rig.workspace_lo, rig.workspace_hi, hand_mesh=plate,
                                 previous=first)
    assert signed_distance_to_mesh(remembered.cloud, *plate).min() >= 0.0
    truth = ball_union_surface(x, RADIUS, np.random.default_rng(1))
    floor = chamfer(truth[farthest_points(truth, COUNT)], truth)
    z_far = max(float(np.max(np.linalg.norm(x - c.eye, axis=1))) for c in cams)
    bound = floor + 0.5 * (float(SimDepthConfig().noise.sigma(z_far)) + cfg.grid_spacing)
    assert chamfer(remembered.points, truth) < bound < chamfer(alone.points, truth)


def test_memory_off_or_a_bad_tolerance():
    from crosshand.core.errors import ConfigError

    x, rig, cams, cfg, first, top, with_plate = _scene()
    plate, depths = with_plate(top + 0.006)
    off = ObjectPerceptionConfig(count=COUNT, memory=False)
    est = perceive_object(depths, cams, off, rig.workspace_lo, rig.workspace_hi, hand_mesh=plate, previous=first)
    assert "carried" not in est.counts
    with pytest.raises(ConfigError, match="memory_tolerance"):
        ObjectPerceptionConfig(memory_tolerance=0.0).validate()
