"""Surface particles: exact counts, area split with a floor, on the surface, deterministic, cached."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from crosshand.core.errors import ConfigError
from crosshand.robots.hand import Hand
from crosshand.robots.particles import allocate_counts, sample_hand_particles
from crosshand.robots.registry import get_description, get_hand


def _hand(uid, **particles):
    d = get_description(uid)
    return Hand(dataclasses.replace(d, particles=dataclasses.replace(d.particles, **particles)))


def test_allocate_counts_floor_and_exact_total():
    n = allocate_counts(np.array([1.0, 3.0, 0.001]), total=40, minimum=5)
    assert n.sum() == 40 and n.min() >= 5
    assert n.tolist() == [11, 24, 5]  # 25 left after the floor, split 1:3:0 -> 6.25, 18.74, 0.006
    with pytest.raises(ConfigError, match="min_per_link"):
        allocate_counts(np.ones(10), total=30, minimum=4)


def test_deterministic_per_seed_and_different_across_seeds():
    a = sample_hand_particles(_hand("leap", count=300, seed=3), use_cache=False)
    b = sample_hand_particles(_hand("leap", count=300, seed=3), use_cache=False)
    c = sample_hand_particles(_hand("leap", count=300, seed=4), use_cache=False)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.link_ids, b.link_ids)
    assert not np.allclose(a.points, c.points)
    assert a.count == 300 and min(a.counts_per_link().values()) >= 8


def test_points_on_the_box_surface_and_not_inside_overlapping_boxes():
    h = get_hand("leap")
    p = h.particles()
    palm = h.link_names.index("palm_lower")
    pts = p.points[p.link_ids == palm].astype(np.float64)
    boxes = h.urdf.links["palm_lower"].collisions
    assert len(boxes) > 1 and all(g.kind == "box" for g in boxes)
    local = [(pts - g.origin[:3, 3]) @ g.origin[:3, :3] / (g.size / 2) for g in boxes]  # box coords in [-1, 1]
    on_some_surface = np.any([np.abs(np.abs(l).max(1) - 1) < 1e-5 for l in local], axis=0)
    strictly_inside_any = np.any([np.abs(l).max(1) < 1 - 1e-3 for l in local], axis=0)
    assert on_some_surface.all() and not strictly_inside_any.any()


def test_counts_follow_surface_area():
    h = get_hand("allegro")
    c = h.particles().counts_per_link()
    assert sum(c.values()) == h.description.particles.count
    assert c["base_link"] > 3 * c["link_0.0"]  # the palm is much larger than a knuckle


def test_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("CROSSHAND_CACHE", str(tmp_path))
    h = _hand("ability", count=120, min_per_link=4)
    first = sample_hand_particles(h)
    files = list((tmp_path / "particles").glob("*.npz"))
    assert len(files) == 1
    again = sample_hand_particles(h)
    np.testing.assert_array_equal(first.points, again.points)
    assert again.link_names == first.link_names
    with np.load(files[0], allow_pickle=False) as z:  # plain arrays, no pickled objects
        assert set(z.files) == {"points", "normals", "link_ids", "link_names"}
