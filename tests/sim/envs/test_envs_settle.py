"""The settle's configuration and the shapes it settles (no simulation: the settle itself runs in
tests/sim/envs/test_envs_plasticine.py, on that module's env)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from crosshand.core.errors import ConfigError

TINY = "configs/envs/plasticine_tiny.yaml"


@pytest.mark.parametrize("override, key", [
    ("dough.settle_drift=-1e-5", "settle_drift"),
    ("dough.settle_max_time=-0.1", "settle_max_time"),
    ("dough.settle_max_time=.nan", "settle_max_time"),
    ("dough.settle_max_time=.inf", "settle_max_time"),
    ("dough.settle_check_time=-0.001", "settle_check_time"),
    ("dough.settle_drift=0", "settle_drift"),           # settling on, nothing could ever pass
    ("dough.settle_check_time=0", "settle_check_time"),  # settling on, no reading interval
    ("dough.settle_check_frames=0", "settle_check_frames"),
    ("dough.settle_unsettled=ignore", "settle_unsettled"),
    ("dough.blob_flat=-0.1", "blob_flat"),
    ("dough.blob_flat=0.5", "blob_flat"),
])
def test_settle_config_errors_name_the_key(override, key):
    from crosshand.sim.envs import load_env_config

    with pytest.raises(ConfigError, match=key):
        load_env_config(TINY, [override])


def test_no_settle_needs_no_criterion():
    from crosshand.sim.envs import load_env_config

    cfg = load_env_config(TINY, ["dough.settle_max_time=0", "dough.settle_drift=0", "dough.settle_check_time=0"])
    assert cfg.dough.settle_max_time == 0


def test_footprint_margin_closed_forms():
    """A square face of side a with the centre of mass over its centre: the hull's inradius a / 2
    over the equivalent radius sqrt(a^2 / pi) = sqrt(pi) / 2; the centre of mass moved by a / 4
    towards one edge: half that; beyond the edge: negative. A face of one point or a line: -inf."""
    from crosshand.sim.envs.dough import footprint_margin

    a, s = 0.04, 0.0025
    g = (np.arange(17) / 16 - 0.5) * a                      # 17 x 17 points spanning exactly a
    X, Y = np.meshgrid(g, g, indexing="ij")
    layer = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    top = layer + [0.0, 0.0, 0.01]                           # a second layer above: not in the footprint
    pts = np.concatenate([layer, top])
    # float64 geometry of exact lattice values: qhull's facet equations are exact to ~1e-15 m
    assert footprint_margin(pts, s) == pytest.approx(math.sqrt(math.pi) / 2, rel=1e-9)
    # move the upper layer by a / 2: the centre of mass of the two (equal) layers moves by a / 4
    shifted = np.concatenate([layer, top + [a / 2, 0.0, 0.0]])
    assert footprint_margin(shifted, s) == pytest.approx(math.sqrt(math.pi) / 4, rel=1e-9)
    assert footprint_margin(np.concatenate([layer, top + [2 * a, 0.0, 0.0]]), s) < 0
    assert footprint_margin(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]]), s) == -math.inf
    line = np.stack([g, np.zeros_like(g), np.zeros_like(g)], axis=1)
    assert footprint_margin(line, s) == -math.inf


def test_every_blob_rests_on_a_flat_face_over_its_centre_of_mass():
    """Blobs of the paper preset's size range (3-6 cm, 5 mm grid) on 40 seeds: the bottom layer is
    a face (its equivalent radius at least 0.65 of the blob's half width: measured 0.75-0.93; the
    curved underside uncut gave 0.27-0.59), the centre of mass lies FOOTPRINT_MARGIN inside it, and the cut removes no
    more than 30% of the blob (a cut at a fifth of the height of a sphere: 10%)."""
    from crosshand.sim.envs.config import DoughConfig
    from crosshand.sim.envs.dough import FOOTPRINT_MARGIN, footprint_margin, sample_dough

    dx = 0.005
    cfg = DoughConfig(shape="blob")
    uncut = DoughConfig(shape="blob", blob_flat=0.0)
    s = cfg.particle_spacing(dx)
    for seed in range(40):
        x, _, _ = sample_dough(cfg, dx, np.random.default_rng(seed))
        x0, _, _ = sample_dough(uncut, dx, np.random.default_rng(seed))
        assert footprint_margin(x, s) >= FOOTPRINT_MARGIN, seed
        foot = x[x[:, 2] < x[:, 2].min() + s]
        half_width = (x[:, 0].max() - x[:, 0].min()) / 2
        from scipy.spatial import ConvexHull

        assert math.sqrt(ConvexHull(foot[:, :2]).volume / math.pi) > 0.65 * half_width, seed
        assert 0.7 * len(x0) < len(x) < len(x0), seed
        assert x[:, 2].min() == pytest.approx(s / 2)   # on the table like every shape
