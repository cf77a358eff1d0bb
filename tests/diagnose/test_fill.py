"""The fill of a measured cloud: a body of balls seen by noisy depth cameras is filled with its own
lattice (count, height, centre), as the benchmark's doughs are."""
import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.diagnose.fill import fill_cloud
from support.ball_surface import ball_surface_frames, dough_lattice

S, OFF, SIGMA = 0.005, 0.0045, 0.0008      # the benchmark's particles, rendered balls, depth noise


def _key(a):
    return set(map(tuple, np.round(a / 1e-6).astype(int)))



@pytest.mark.parametrize("seed, half, layers, phase", [
    (0, (0.018, 0.017), 4, (0.0013, -0.0007)),
    (1, (0.0165, 0.0195), 5, (-0.0021, 0.0016)),
    (2, (0.0195, 0.0160), 3, (0.0004, 0.0023)),
    (5, (0.017, 0.018), 4, (0.002, 0.001)),
])
def test_fill_of_a_noisy_body_of_balls_has_its_volume_and_centre(seed, half, layers, phase):
    # three static frames of 200 points (the benchmark's rest frames), the fill judged on all
    rng = np.random.default_rng(seed)
    truth = dough_lattice(half, layers, S, phase)
    frames = ball_surface_frames(truth, OFF, 3, 200, SIGMA, rng)
    x = fill_cloud(frames[0], S, 0.0, offset=OFF, evidence=np.concatenate(frames))
    # volume: every column's height is a whole number of layers, read from the points within 0.8
    # spacings of its centre: a layer is lost or gained only when their median errs by half a
    # spacing (2.5 mm); the top of a union of balls there lies at most r - sqrt(r^2 - (0.8 s)^2)
    # = 1.7 mm below the crest and the median of n points with 0.8 mm noise errs by ~0.8 / sqrt(n)
    # mm. A column is in the footprint when its centre lies 2 mm inside the hull of the points:
    # the outermost one lies r = 4.5 mm inside the body's outline, the next one out 0.5 mm
    # outside it. Both margins hold several noise sigmas: the count is exact
    assert len(x) == len(truth)
    # centre: the horizontal phase is the shift minimising the points' residual; ~150 points on
    # each pair of opposite sides, 0.5 mm of horizontal noise (0.8 mm along rays 50 degrees down):
    # a standard error of ~0.5 / sqrt(150) = 0.04 mm, plus half the fine search step (0.02 s / 2 =
    # 0.05 mm): 3 s.e. + 0.05 mm = 0.17 mm; the old rule (one frame, steps of 0.1 s) missed by
    # up to 0.54 mm on these bodies. The height has no such freedom: the bottom is the table's.
    err = x.mean(axis=0) - truth.mean(axis=0)
    assert np.abs(err[:2]).max() < 0.17e-3
    assert abs(err[2]) < 1e-12          # float64 rounding of the lattice arithmetic
    # and the fill is the true lattice moved by that phase error, particle for particle (exact up
    # to the 1e-6 m rounding of the comparison: float64 sums are ~1e-17 m off)
    assert _key(x - err) == _key(truth)


def test_fill_from_one_frame_is_cut_as_before_settling():
    # settle_drop: the lattice is cut as it was before the model's settle sank it; a body seen
    # `drop` lower than its lattice (settled) is filled with the lattice it came from
    rng = np.random.default_rng(3)
    truth = dough_lattice((0.017, 0.017), 4, S, (0.0, 0.0))
    drop = 0.0019
    frames = [f - np.array([0.0, 0.0, drop]) for f in ball_surface_frames(truth, OFF, 3, 200, SIGMA, rng)]
    x = fill_cloud(frames[0], S, 0.0, offset=OFF, evidence=np.concatenate(frames), settle_drop=drop)
    assert len(x) == len(truth)
    # without it, the top lies drop = 0.38 spacing lower: columns round to the truth still (the
    # boundary is half a spacing away), but a drop of 0.6 spacing must lose the top layer
    low = [f - np.array([0.0, 0.0, 0.6 * S]) for f in frames]
    y = fill_cloud(low[0], S, 0.0, offset=OFF, evidence=np.concatenate(low))
    assert len(y) == len(truth) * 3 // 4


def test_fill_refuses_a_footprint_without_columns():
    pts = np.random.default_rng(5).normal(0.0, 1e-4, (20, 3)) + np.array([0.0, 0.0, 0.01])
    with pytest.raises(ConfigError, match="no lattice column"):
        fill_cloud(pts, S, 0.0, offset=OFF)
