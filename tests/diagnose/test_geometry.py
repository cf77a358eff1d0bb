"""Hand proxies, the fill of a measured cloud and the signed distance: closed forms and round trips."""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError, SchemaError
from crosshand.core.frames import quat_to_matrix
from crosshand.diagnose import hand_proxy as hp
from crosshand.diagnose import residuals as rs
from crosshand.diagnose.fill import fill_cloud
from crosshand.diagnose.replay import apply_measurement
from support.box_surface import lattice_and_visible_faces


def _rot(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    return quat_to_matrix(q)


def test_capsule_and_box_proxies_are_recovered_from_surface_samples():
    cap = hp.LinkProxy("f", "capsule", (0, 0, 0), 0.006, 0.012, np.zeros(3), np.eye(3))
    box = hp.LinkProxy("p", "box", (0.02, 0.01, 0.004), 0, 0, np.zeros(3), np.eye(3))
    R = _rot(0.7, [1, 2, 3])
    c = np.array([0.1, -0.05, 0.2])
    fc = hp.fit_link("f", hp.proxy_surface_points(cap, 0.002) @ R.T + c)
    assert fc.kind == "capsule"
    # the ring samples lie exactly on the radius; the caps' tips end the axis: exact up to float64
    # rounding of the SVD (~1e-15 m) times the sample count, far below 1e-9 m
    assert fc.radius == pytest.approx(0.006, abs=1e-9)
    assert fc.half_length == pytest.approx(0.012, abs=1e-9)
    assert np.allclose(fc.centre0, c, atol=1e-9)
    assert abs(abs(fc.rotation0[:, 2] @ R[:, 2]) - 1) < 1e-9  # capsule axis = local z
    fb = hp.fit_link("p", hp.proxy_surface_points(box, 0.002) @ R.T + c)
    assert fb.kind == "box"
    assert np.allclose(sorted(fb.half_extents), sorted(box.half_extents), atol=1e-9)


def test_link_poses_follow_a_rigid_motion_exactly():
    cap = hp.LinkProxy("f", "capsule", (0, 0, 0), 0.006, 0.012, np.zeros(3), np.eye(3))
    pts0 = hp.proxy_surface_points(cap, 0.002)
    R = _rot(0.4, [0, 1, 1])
    t = np.array([0.01, 0.02, -0.03])
    parts = np.stack([pts0, pts0 @ R.T + t])
    ids = np.zeros(len(pts0), int)
    proxies = hp.fit_hand(parts[0], ids, ["f"])
    pos, quat = hp.link_poses(proxies, parts, ids, ["f"])
    assert np.allclose(pos[1, 0], R @ proxies[0].centre0 + t, atol=1e-12)
    assert np.allclose(quat_to_matrix(quat[1, 0]), R @ proxies[0].rotation0, atol=1e-9)


def test_an_episode_whose_hand_starts_elsewhere_gets_its_proxy_where_its_hand_is():
    # the proxies are fitted on the first episode; a second episode starting 3 cm away and rotated
    # must have them there at its frame 0, not where the first episode's hand began (the bug until
    # session 12: each episode's motion was taken from its own frame 0 and applied to the first
    # episode's pose)
    cap = hp.LinkProxy("f", "capsule", (0, 0, 0), 0.006, 0.012, np.zeros(3), np.eye(3))
    pts0 = hp.proxy_surface_points(cap, 0.002) + np.array([0.0, 0.0, 0.05])
    ids = np.zeros(len(pts0), int)
    proxies = hp.fit_hand(pts0, ids, ["f"])
    R, t = _rot(0.3, [1, 0, 0]), np.array([0.03, -0.01, 0.0])
    other0 = pts0 @ R.T + t
    moved = other0 + np.array([0.0, 0.0, -0.02])                    # frame 1: 2 cm down
    pos, quat = hp.link_poses(proxies, np.stack([other0, moved]), ids, ["f"])
    assert np.allclose(pos[0, 0], R @ proxies[0].centre0 + t, atol=1e-12)
    assert np.allclose(pos[1, 0], pos[0, 0] + [0.0, 0.0, -0.02], atol=1e-12)
    assert np.allclose(quat_to_matrix(quat[0, 0]), R @ proxies[0].rotation0, atol=1e-9)
    # the proxy's surface lies on the episode's own particles (signed distance 0 to rounding)
    placed = hp.LinkProxy("f", proxies[0].kind, proxies[0].half_extents, proxies[0].radius, proxies[0].half_length,
                          pos[0, 0], quat_to_matrix(quat[0, 0]))
    assert np.abs(hp.proxy_sdf(placed, other0)).max() < 1e-9
    # another hand (a different particle set) cannot be followed by these proxies
    with pytest.raises(SchemaError, match="must share the hand's particle set"):
        hp.link_poses(proxies, np.stack([other0[:-3]]), ids[:-3], ["f"])


def test_link_without_particles_is_a_clear_error():
    with pytest.raises(SchemaError, match="at least 4"):
        hp.fit_link("x", np.zeros((2, 3)))


def test_signed_distance_outside_and_inside_a_lattice_block():
    s = 0.005
    g = np.arange(s / 2, 0.04, s)
    block = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    r = 0.5 * s
    top = block[:, 2].max()
    # above the centre of the top face by d: distance to the nearest particle minus r is d exactly
    pts = np.array([[g[3], g[3], top + r + 0.003], [g[3], g[3], top + r]])
    d = rs.signed_distance(pts, block, s)
    assert d == pytest.approx([0.003, 0.0], abs=1e-12)
    # at an interior particle 3 spacings below the top layer: depth 3 s + r below the surface;
    # at a top particle's centre: depth r; halfway up its ball: r / 2
    deep = np.array([[g[3], g[3], top - 3 * s], [g[3], g[3], top], [g[3], g[3], top + r / 2]])
    assert rs.signed_distance(deep, block, s) == pytest.approx([-(3 * s + r), -r, -r / 2], abs=1e-12)


def test_fill_recovers_a_box_lattice_from_its_surface():
    # exact samples of the top and the four sides of the offset box (the bottom is never seen)
    s, off = 0.005, 0.0045
    truth, cloud = lattice_and_visible_faces(s, off)
    x = fill_cloud(cloud, s, 0.0, offset=off)
    key = lambda a: set(map(tuple, np.round(a / 1e-6).astype(int)))
    assert key(x) == key(truth)


def test_fill_refuses_too_few_points():
    with pytest.raises(ConfigError, match="at least 8"):
        fill_cloud(np.zeros((3, 3)), 0.005)


def test_huber_residual_squares_are_the_huber_loss():
    r = np.array([-5.0, -1.0, 0.5, 2.0, 10.0])
    c = 2.0
    h = rs.huber_residual(r, c)
    loss = np.where(np.abs(r) <= c, r ** 2, 2 * c * np.abs(r) - c * c)
    assert np.allclose(h ** 2, loss, rtol=1e-12)
    assert np.all(np.sign(h) == np.sign(r))


def test_time_offset_interpolates_frames():
    frames = np.arange(5, dtype=float)[:, None, None] * np.ones((5, 2, 3))
    out = apply_measurement(frames, {"observe.time_offset": 0.5 * 0.02}, 0.02)
    # the camera sees the world half a frame earlier: frame k shows k - 0.5, the first held
    assert np.allclose(out[:, 0, 0], [0.0, 0.5, 1.5, 2.5, 3.5])
    assert apply_measurement(frames, {}, 0.02) is frames
