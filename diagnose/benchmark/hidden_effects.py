"""Out-of-library effects for the benchmark: plug-in effects the diagnosis does not know.

They are registered like any author's effect (the simulator's extension point) and only the data
generator adds them to the world it simulates; `crosshand.diagnose.library` never lists them, so
the correct diagnosis of data made with one is "unexplained residual", not a library effect.
"""
from dataclasses import dataclass  # no "from __future__ import annotations": taichi reads the hooks' annotations

from crosshand.sim.backend import ti
from crosshand.sim.effects.base import Effect
from crosshand.sim.params import param


@Effect.register("bench_swelling")
@dataclass
class Swelling(Effect):
    """A horizontal body acceleration away from a vertical axis through `centre`:
    a = rate (x - c) in x and y, 0 in z (the material spreads as if it swelled). Off: rate = 0."""

    rate: float = param(0.0, "1/s^2", off=0.0, doc="spreading acceleration per metre from the axis")
    centre: tuple[float, float, float] = param((0.0, 0.0, 0.0), "m", doc="a point on the axis")

    @ti.func
    def apply_grid(self, b, I, x, v, m, dt, t, alpha):
        c = self.prm.centre[b]
        k = self.prm.rate[b] * dt
        return v + ti.Vector([k * (x[0] - c[0]), k * (x[1] - c[1]), 0.0])


# name -> (effect key, parameter, lowest and highest strength tried by the calibration)
OUT_OF_LIBRARY = {"swelling": ("bench_swelling", "swelling.rate", 1.0, 400.0)}
