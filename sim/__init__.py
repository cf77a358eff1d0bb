"""Simulation: Taichi MLS-MPM (mpm/), materials/, effects/, SAPIEN coupling (coupling/), envs/,
data generation (generate/), virtual depth cameras (observe/) and renders (render/).

Importing `crosshand.sim` imports no heavy library: taichi is initialised only through
`crosshand.sim.backend.init`. Sub-layers, lowest first (a layer imports only layers below it;
tests/test_layering.py checks it): backend | params, sdf, render, observe | materials, effects |
mpm | scene, coupling | envs | generate.
"""
