"""Convex decomposition: parts are convex and cover the mesh; cached by content (npz)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from crosshand.robots import convex


@pytest.fixture()
def l_shape():
    """A small non-convex L prism (outline extruded by 1 cm; 32 triangles, watertight)."""
    xy = np.array([[-0.02, -0.005], [0.02, -0.005], [0.02, 0.005], [-0.01, 0.005], [-0.01, 0.035], [-0.02, 0.035]])
    n = len(xy)
    v = np.concatenate([np.c_[xy, np.zeros(n)], np.c_[xy, np.full(n, 0.01)]])
    cap = [[0, i + 1, i] for i in range(1, n - 1)]  # fan from the convex corner 0, facing -z
    f = cap + [[n + a, n + c, n + b] for a, b, c in cap]
    for i in range(n):
        j = (i + 1) % n
        f += [[i, j, n + j], [i, n + j, n + i]]
    m = trimesh.Trimesh(v, np.array(f))
    assert m.is_watertight and not m.is_convex and m.volume > 0
    return m


def test_decomposition_is_convex_covers_and_is_cached(tmp_path, monkeypatch, l_shape):
    monkeypatch.setenv("CROSSHAND_CACHE", str(tmp_path))
    parts = convex.convex_decomposition(l_shape.vertices, l_shape.faces, {"preprocess_mode": "off"})
    assert len(parts) >= 2
    vol = 0.0
    for p in parts:
        m = trimesh.Trimesh(p.vertices, p.faces)
        hull = trimesh.convex.convex_hull(p.vertices)
        assert m.volume == pytest.approx(hull.volume, rel=1e-3)  # each part is convex
        vol += m.volume
    assert vol == pytest.approx(l_shape.volume, rel=0.15)  # together they fill the L
    assert list((tmp_path / "convex").glob("*.npz"))

    def boom(*a, **k):
        raise AssertionError("coacd ran again instead of using the cache")

    import coacd

    monkeypatch.setattr(coacd, "run_coacd", boom)
    again = convex.convex_decomposition(l_shape.vertices, l_shape.faces, {"preprocess_mode": "off"})
    for p, q in zip(parts, again):
        np.testing.assert_array_equal(p.vertices, q.vertices)
        np.testing.assert_array_equal(p.faces, q.faces)


def test_link_shapes_keep_primitives_and_convex_meshes_skip_coacd(monkeypatch):
    from crosshand.robots.registry import get_hand

    import coacd

    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: (_ for _ in ()).throw(AssertionError("no coacd")))
    h = get_hand("allegro")
    shapes = convex.link_collision_shapes(h.urdf.links["link_1.0"])
    assert [s.kind for s in shapes] == ["box"]
    hull_only = convex.link_collision_shapes(h.urdf.links["link_3.0_tip"], method="hull")
    assert [s.kind for s in hull_only] == ["convex"] and len(hull_only[0].part.vertices) > 4
