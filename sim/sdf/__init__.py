"""Signed distance functions for colliders.

- `primitives`: analytic SDFs (plane, box, sphere, capsule, cylinder) as Taichi `@ti.func`s.
- `mesh_bake`: bake a triangle mesh into a signed-distance grid with warp (numpy in, numpy out),
  cached on disk by content hash.
- `volumes`: many baked grids in one Taichi field, sampled by trilinear interpolation.
- `rigid`: quaternion / pose helpers as `@ti.func`s (wxyz, as in `crosshand.core.frames`).

Convention everywhere: phi < 0 inside, phi > 0 outside, |grad phi| = 1 (the outward normal).
Importing this package imports nothing heavy; taichi/warp come in with the submodules.
"""
