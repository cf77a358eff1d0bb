"""PLY export/import: exact round-trip of points and attributes, foreign files, clear errors."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.sim.render import PlyError, RenderInputError, read_ply, write_ply


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("point_dtype", [np.float32, np.float64])
def test_round_trip_exact_with_attributes(tmp_path, point_dtype):
    rng = np.random.default_rng(0)
    n = 257
    points = rng.normal(size=(n, 3)).astype(point_dtype)
    points[5] = [np.nan, -0.0, np.inf]  # bits survive, NaN included
    attrs = {
        "material": rng.integers(0, 4, n).astype(np.int32),
        "particle_id": rng.integers(-2**31, 2**31 - 1, n).astype(np.int64),
        "velocity": rng.normal(size=(n, 3)).astype(np.float32),
        "F": rng.normal(size=(n, 9)),  # float64 [N, 9]
        "Jp": rng.random(n).astype(np.float64),
        "on_surface": rng.random(n) > 0.5,
        "rgba": rng.integers(0, 256, (n, 4), dtype=np.uint8),
        "one_col": rng.normal(size=(n, 1)).astype(np.float32),
    }
    path = write_ply(tmp_path / "state.ply", points, attrs)
    assert b"format binary_little_endian 1.0" in path.read_bytes()[:200]
    got_points, got = read_ply(path)
    assert _same_bits(got_points, points)
    assert set(got) == set(attrs)
    for k in attrs:
        assert _same_bits(got[k], attrs[k]), k


def test_empty_point_set_round_trips(tmp_path):
    pts, attrs = read_ply(write_ply(tmp_path / "e.ply", np.zeros((0, 3), np.float32), {"m": np.zeros(0, np.int32)}))
    assert pts.shape == (0, 3) and attrs["m"].shape == (0,)


def test_reads_foreign_big_endian_file(tmp_path):
    header = ("ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar red\nend_header\n").encode()
    body = np.array([(1.0, 2.0, 3.0, 7), (4.0, 5.0, 6.0, 9)],
                    dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("red", "u1")]).tobytes()
    (tmp_path / "f.ply").write_bytes(header + body)
    pts, attrs = read_ply(tmp_path / "f.ply")
    assert np.array_equal(pts, [[1, 2, 3], [4, 5, 6]]) and pts.dtype == np.float32
    assert np.array_equal(attrs["red"], [7, 9]) and attrs["red"].dtype == np.uint8


def test_bad_input_errors(tmp_path):
    with pytest.raises(RenderInputError, match=r"attribute 'm' has shape \(3,\), expected \[4\]"):
        write_ply(tmp_path / "a.ply", np.zeros((4, 3)), {"m": np.zeros(3)})
    with pytest.raises(RenderInputError, match="outside int32"):
        write_ply(tmp_path / "a.ply", np.zeros((1, 3)), {"id": np.array([2**40])})
    with pytest.raises(RenderInputError, match="identifier"):
        write_ply(tmp_path / "a.ply", np.zeros((1, 3)), {"x": np.zeros(1)})
    with pytest.raises(RenderInputError, match="appears twice"):
        write_ply(tmp_path / "a.ply", np.zeros((1, 3)), {"v": np.zeros((1, 2)), "v_0": np.zeros(1)})
    assert not (tmp_path / "a.ply").exists()


def test_truncated_and_ascii_files_are_clear_errors(tmp_path):
    path = write_ply(tmp_path / "t.ply", np.zeros((10, 3), np.float32))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(PlyError, match="truncated"):
        read_ply(path)
    (tmp_path / "a.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(PlyError, match="ascii"):
        read_ply(tmp_path / "a.ply")
    with pytest.raises(PlyError, match="not found"):
        read_ply(tmp_path / "missing.ply")
