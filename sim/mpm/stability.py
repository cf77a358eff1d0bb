"""Time-step limits and blow-up detection.

Limits (explicit MLS-MPM):
    elastic wave speed   dt < C_e dx / c,   c = sqrt((lambda + 2 mu) / rho) per material and scene
    CFL                  v_max dt < C_v dx  (checked at run time: v_max is a property of the state)
    material extras      e.g. explicit viscosity dt < rho dx^2 / (6 mu_v)
A dt beyond a limit raises StabilityError naming the limit and the numbers. Every `check_every`
substeps the solver looks for non-finite x / v / F and for particles that left the stencil-safe box
and raises SimulationError naming scene, substep and quantity.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from crosshand.core.errors import SimulationError, StabilityError

QUANTITIES = ("non-finite position x", "non-finite velocity v", "non-finite deformation gradient F",
              "particle outside the domain")


def dt_limits(materials: Mapping, dx: float, elastic_cfl: float) -> list[tuple[float, str]]:
    """[(dt_max [s], description)] of every limit the materials impose, tightest scene of each."""
    out = []
    for name, mat in materials.items():
        c = np.atleast_1d(mat.wave_speed())
        b = int(np.argmax(c))
        if c[b] > 0:
            out.append((elastic_cfl * dx / float(c[b]),
                        f"elastic wave-speed limit of material {name!r}: dt < {elastic_cfl} dx / c with "
                        f"dx = {dx:.4g} m, c = sqrt((lambda + 2 mu) / rho) = {c[b]:.4g} m/s (scene {b})"))
        extra = mat.dt_limit(dx)
        if extra is not None:
            lim, what = extra
            lim = np.atleast_1d(lim)
            b = int(np.argmin(lim))
            if np.isfinite(lim[b]):
                out.append((float(lim[b]), f"{what} of material {name!r} (scene {b})"))
    return out


def check_dt(dt: float, materials: Mapping, dx: float, elastic_cfl: float) -> None:
    for dt_max, what in sorted(dt_limits(materials, dx, elastic_cfl), key=lambda lim: lim[0]):  # tightest first
        if dt > dt_max:
            raise StabilityError(f"dt = {dt:.4g} s exceeds the {what}: dt_max = {dt_max:.4g} s; "
                                 f"use dt <= {dt_max:.3g} s or a coarser grid / softer material")


def check_cfl(vmax: np.ndarray, dt: float, dx: float, velocity_cfl: float, substep: int,
              what: str = "particle") -> None:
    """vmax [B] fastest speeds [m/s]; raise if any scene breaks v_max dt < C_v dx."""
    vmax = np.atleast_1d(np.asarray(vmax, float))
    ratio = vmax * dt / dx
    if np.any(ratio > velocity_cfl):
        b = int(np.argmax(ratio))
        raise StabilityError(f"CFL limit exceeded in scene {b} at substep {substep}: {what} speed "
                             f"v_max = {vmax[b]:.4g} m/s, v_max dt / dx = {ratio[b]:.3g} > {velocity_cfl} "
                             f"(dt = {dt:.4g} s, dx = {dx:.4g} m); use dt <= {velocity_cfl * dx / vmax[b]:.3g} s")


def raise_on_bad(bad: np.ndarray, first: np.ndarray, substep: int, check_every: int) -> None:
    """bad, first: [B, 4] counts and first particle index per quantity (QUANTITIES order)."""
    hits = np.argwhere(bad > 0)
    if len(hits) == 0:
        return
    b, q = (int(i) for i in hits[0])
    others = len(hits) - 1
    raise SimulationError(
        f"scene {b}: {QUANTITIES[q]} ({int(bad[b, q])} particle(s), first particle {int(first[b, q])}) "
        f"detected at substep {substep} (checks every {check_every} substeps)"
        + (f"; {others} more scene/quantity pair(s) affected" if others else ""))
