"""The geometric contact of hand links (crosshand.sim.coupling.contact) against closed forms: a
particle's signed distance to an analytic shape is known exactly, so which links touch is too."""
from __future__ import annotations

import numpy as np
import pytest

from crosshand.sim.coupling.contact import LinkContact
from crosshand.sim.effects.colliders.shapes import ShapeSpec
from support.tolerance import rounding_atol

D_C = 0.005  # contact distance [m] (dx / 2 of a 1 cm grid)
# float64 signed distances of points ~0.1 m from the origin: a rotation (3 products + 2 sums per
# component), a norm and a subtraction, ~8 roundings of values of 0.1 m
ATOL = rounding_atol(np.float64, 0.1, 8)


def _contact() -> LinkContact:
    """Link 0: a sphere r = 1 cm; link 1: a box of half extents (2, 1, 0.5) cm and a sphere r = 5 mm;
    link 2: no shape."""
    shapes = [ShapeSpec(kind="sphere", name="a", radius=0.01),
              ShapeSpec(kind="box", name="b", half_extents=(0.02, 0.01, 0.005)),
              ShapeSpec(kind="sphere", name="c", radius=0.005)]
    return LinkContact(shapes, [], np.array([0, 1, 1]), n_links=3)


def _poses(B: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.zeros((B, 3, 3))
    pos[:, 0] = [0.0, 0.0, 0.05]       # sphere a 5 cm up
    pos[:, 1] = [0.1, 0.0, 0.0]        # box b, turned 90 deg about z: its long side along y
    pos[:, 2] = [-0.1, 0.0, 0.0]       # sphere c
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (B, 3, 1))
    quat[:, 1] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    return pos, quat


def test_gaps_are_the_closed_form_distances_and_flags_the_threshold():
    lc = _contact()
    pos, quat = _poses(2)
    x = np.zeros((2, 4, 3))
    # scene 0: a particle 4.9 mm above sphere a (in contact), one 2 mm beyond the box's x face
    # (its short side after the turn: half extent 1 cm along world x), far from c
    x[0, 0] = [0.0, 0.0, 0.05 + 0.01 + 0.0049]
    x[0, 1] = [0.1 + 0.01 + 0.002, 0.0, 0.0]
    x[0, 2] = [0.3, 0.3, 0.3]
    x[0, 3] = [0.0, 0.0, 0.05]            # inside sphere a but inactive: ignored
    # scene 1: 5.1 mm above sphere a (no contact), 1 mm inside sphere c (negative gap)
    x[1, 0] = [0.0, 0.0, 0.05 + 0.01 + 0.0051]
    x[1, 1] = [-0.1, 0.004, 0.0]
    x[1, 2:] = [0.3, 0.3, 0.3]
    active = np.ones((2, 4), bool)
    active[0, 3] = False
    gap = lc.gaps(pos, quat, x, active, reach=D_C)
    np.testing.assert_allclose(gap[0, :2], [0.0049, 0.002], atol=ATOL)
    assert gap[1, 0] > D_C  # beyond reach of the sphere's bounding sphere: skipped (+inf)
    assert gap[1, 1] == pytest.approx(-0.001, abs=ATOL)
    assert np.all(np.isinf(gap[:, 2]))  # a link without shapes never touches
    contact = gap < D_C
    assert contact.tolist() == [[True, True, False], [False, True, False]]


def test_a_particle_beyond_the_bounding_sphere_plus_reach_is_skipped_not_misjudged():
    """The bounding-sphere filter only drops particles farther than reach outside a shape: the
    gap is exact below reach and +inf (never a wrong small number) above it."""
    lc = _contact()
    pos, quat = _poses(1)
    for d, expect in ((0.0049, 0.0049), (0.0099, 0.0099), (0.0101, np.inf)):
        x = np.array([[[0.0, 0.0, 0.05 + 0.01 + d]]])
        gap = lc.gaps(pos, quat, x, np.ones((1, 1), bool), reach=0.01)
        assert gap[0, 0] == pytest.approx(expect, abs=ATOL)


def test_contact_distance_and_force_must_be_valid():
    from crosshand.core.errors import ConfigError
    from crosshand.sim.coupling.config import CouplingConfig

    for bad in (-1e-3, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="contact_distance"):
            CouplingConfig(contact_distance=bad).validate()
        with pytest.raises(ConfigError, match="contact_force"):
            CouplingConfig(contact_force=bad).validate()
    CouplingConfig(contact_distance=0.0, contact_force=0.0).validate()
