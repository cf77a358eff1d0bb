"""Hand meshes -> hand particles whose correspondences hold over the sequence."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from crosshand.core.errors import ConfigError
from crosshand.core.frames import axis_angle_to_quat, quat_to_matrix
from crosshand.real.perception.hand import HandParticleTracker, load_mesh_sequence


def _sequence(T=5):
    """A 'hand' mesh (an icosphere) moved rigidly and stretched along x over T frames."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V0, F = np.asarray(m.vertices), np.asarray(m.faces)
    frames, transforms = [], []
    for t in range(T):
        A = quat_to_matrix(axis_angle_to_quat(np.array([0.0, 0.0, 1.0]), 0.2 * t)) @ np.diag([1 + 0.1 * t, 1, 1])
        b = np.array([0.01 * t, 0.0, 0.02])
        frames.append(V0 @ A.T + b)
        transforms.append((A, b))
    return np.stack(frames), F, transforms


def test_particles_are_carried_with_the_surface():
    """An affine motion of the mesh moves every particle by the same affine map: particle i of
    frame t is A_t A_0^-1 (x_i(0) - b_0) + b_t (float64, ~10 roundings of values ~0.1 m)."""
    V, F, tr = _sequence()
    tracker = HandParticleTracker.from_first_frame(V[0], F, count=200, seed=0)
    X = tracker.particles(V)
    assert X.shape == (5, 200, 3)
    A0, b0 = tr[0]
    for t, (A, b) in enumerate(tr):
        expected = (X[0] - b0) @ np.linalg.inv(A0).T @ A.T + b
        np.testing.assert_allclose(X[t], expected, atol=10 * np.finfo(float).eps * 0.1)
    # on the surface of the first frame: the sphere of radius 0.05 m, within the chord sag of an
    # icosphere of subdivision 2 (edge ~0.016 m: sag < edge^2 / (8 R) ~ 0.7 mm)
    r = np.linalg.norm(X[0] - b0, axis=1)
    assert np.all((r <= 0.05 + 1e-12) & (r > 0.05 - 1e-3))


def test_particles_are_spread_and_labelled_by_vertex_segments():
    V, F, _ = _sequence(1)
    labels = (V[0][:, 0] > 0).astype(int)  # two halves
    tracker = HandParticleTracker.from_first_frame(V[0], F, 100, vertex_labels=labels, label_names=["left", "right"])
    X = tracker.particles(V[0])
    assert tracker.link_names == ["left", "right"]
    # a particle takes the label of its face's heaviest vertex: on the right half x > 0 (up to one face)
    assert np.all(X[tracker.link_ids == 1][:, 0] > -0.02) and np.all(X[tracker.link_ids == 0][:, 0] < 0.02)
    # FPS spreads them: the smallest pairwise distance is far above what 100 random points give
    d = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.eye(100)
    assert d.min() > 0.005


def test_topology_changes_and_bad_meshes_are_refused():
    V, F, _ = _sequence(2)
    tracker = HandParticleTracker.from_first_frame(V[0], F, 50)
    with pytest.raises(ConfigError, match="vertices"):
        tracker.particles(V[1][:-1])
    with pytest.raises(ConfigError, match="faces differ"):
        tracker.particles(V[1], F[::-1])
    with pytest.raises(ConfigError, match="index vertices"):
        HandParticleTracker.from_first_frame(V[0][:10], F, 50)


def test_mesh_files_round_trip_with_vertex_order(tmp_path):
    V, F, _ = _sequence(3)
    paths = []
    for t in range(3):
        p = tmp_path / f"frame{t}.ply"
        trimesh.Trimesh(V[t], F, process=False).export(p)
        paths.append(p)
    V2, F2 = load_mesh_sequence(paths)
    np.testing.assert_array_equal(F2, F)
    np.testing.assert_allclose(V2, V, atol=1e-7)  # ply stores float32 vertices: 0.1 m * 2^-24
    with pytest.raises(ConfigError, match="not a readable mesh"):
        load_mesh_sequence([tmp_path / "nope.ply"])  # missing
    other = tmp_path / "other.ply"
    trimesh.creation.icosphere(subdivisions=1, radius=0.05).export(other)
    with pytest.raises(ConfigError, match="faces differ"):
        load_mesh_sequence([paths[0], other])
