import numpy as np

from crosshand.core import frames


def test_quaternion_matrix_roundtrip_and_composition():
    rng = np.random.default_rng(0)
    q = frames.quat_normalize(rng.normal(size=(50, 4)))
    q *= np.where(q[:, :1] < 0, -1, 1)
    R = frames.quat_to_matrix(q)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(frames.matrix_to_quat(R), q, atol=1e-10)
    a, b = q[:25], q[25:]
    assert np.allclose(frames.quat_to_matrix(frames.quat_multiply(a, b)),
                       frames.quat_to_matrix(a) @ frames.quat_to_matrix(b), atol=1e-12)


def test_axis_angle_is_right_handed():
    q = frames.axis_angle_to_quat([0, 0, 1], np.pi / 2)
    assert np.allclose(frames.quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    T = frames.pose_to_matrix(np.array([1.0, 2, 3]), q)
    assert np.allclose(frames.transform_points(T, np.array([[1.0, 0, 0]])), [[1, 3, 3]])


def test_slerp_ends_midpoint_and_shortest_arc():
    q0 = frames.axis_angle_to_quat([0, 0, 1], 0.2)
    q1 = frames.axis_angle_to_quat([0, 0, 1], 1.4)
    assert np.allclose(frames.quat_slerp(q0, q1, 0.0), q0)
    assert np.allclose(frames.quat_slerp(q0, q1, 1.0), q1)
    assert np.allclose(frames.quat_slerp(q0, q1, 0.5), frames.axis_angle_to_quat([0, 0, 1], 0.8))
    # -q1 is the same rotation: the interpolation takes the short way round, not a 2 pi detour
    mid = frames.quat_slerp(q0, -q1, 0.5)
    assert np.allclose(frames.quat_to_matrix(mid), frames.quat_to_matrix(frames.axis_angle_to_quat([0, 0, 1], 0.8)))
    # batched with a trailing lam axis, and identical inputs (0/0 weights) stay finite
    lam = np.array([0.25, 0.75])[:, None]
    out = frames.quat_slerp(np.stack([q0, q0]), np.stack([q0, q0]), lam)
    assert np.allclose(out, q0)
