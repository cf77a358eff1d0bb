"""bench/fig4_density.py: the in-degree it reports is the model's object-object relation count."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from support.bench_script import load_bench_script


def test_lattice_in_degree_is_the_closed_form_count_and_the_cap_bounds_it():
    fd = load_bench_script("fig4_density")
    g = np.arange(5) * 0.01  # 5x5x5 points, 10 mm apart
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    centre = int(np.where((pts == 0.02).all(1))[0][0])
    # within 12 mm: the 6 face neighbours; within 15 mm also the 12 edge ones (14.1 mm), not the corners (17.3)
    assert fd.in_degree(pts, 0.012, 16)[centre] == 6
    assert fd.in_degree(pts, 0.015, 32)[centre] == 18
    assert fd.in_degree(pts, 0.015, 16)[centre] == 16
    assert fd.in_degree(pts, 0.012, 16)[0] == 3  # a corner: 3 face neighbours


def test_in_degree_equals_the_models_relation_count_per_receiver():
    from crosshand.learn.model.neighbors import radius_edges

    fd = load_bench_script("fig4_density")
    pts = np.random.default_rng(0).uniform(0, 0.05, (300, 3))
    x = torch.from_numpy(pts)
    batch = torch.zeros(300, dtype=torch.long)
    for cap in (4, 16):
        _, recv = radius_edges(x, batch, x, batch, 0.015, cap, same_set=True, backend="kdtree")
        assert np.array_equal(np.bincount(recv.numpy(), minlength=300), fd.in_degree(pts, 0.015, cap))


def test_bad_input_is_refused():
    fd = load_bench_script("fig4_density")
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        fd.in_degree(np.zeros((4, 2)), 0.01, 4)
    with pytest.raises(ValueError, match="cap >= 1"):
        fd.in_degree(np.zeros((4, 3)), 0.01, 0)
