"""The first use of a hand decomposes its link meshes (CoACD, slow): each decomposition says so."""
from __future__ import annotations

import numpy as np


def test_a_convex_decomposition_announces_itself(capsys):
    import trimesh

    from crosshand.robots.convex import convex_decomposition

    # an L of two boxes: not convex, so CoACD has to cut it
    m = trimesh.util.concatenate([trimesh.creation.box((0.04, 0.01, 0.01)),
                                  trimesh.creation.box((0.01, 0.04, 0.01), transform=trimesh.transformations.translation_matrix(
                                      (0.015, 0.015, 0.0)))])
    parts = convex_decomposition(np.asarray(m.vertices), np.asarray(m.faces), {"max_convex_hull": 4},
                                 use_cache=False, name="l_shape.obj")
    assert len(parts) >= 1
    err = capsys.readouterr().err
    assert "CoACD convex decomposition" in err and "l_shape.obj" in err and "first use" in err
