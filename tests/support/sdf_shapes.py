"""The analytic shapes the SDF tests bake and sample (one definition for test_sdf_mesh and
test_sdf_volumes)."""
import numpy as np

HALF = np.array([0.05, 0.03, 0.02])  # box half extents [m]
R = 0.03                             # sphere radius [m]


def box_sdf(p):
    q = np.abs(p) - HALF
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def sphere_sdf(p):
    return np.linalg.norm(p, axis=1) - R
