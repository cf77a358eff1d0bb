"""Depth sensor errors: axial noise growing with depth, bias, outliers, dropout.

Axial noise of an active stereo camera grows with the square of the depth: a disparity error of
eps_d pixels gives sigma_z = z^2 eps_d / (f B) (baseline B, focal f in px). For a RealSense D435
(B = 50 mm, f = 337 px at 640 x 480, subpixel eps_d ~ 0.08 px) that is 4.7e-3 z^2 [1/m], about
1.2 mm at 0.5 m; plus a floor `sigma_a` for the quantisation and texture. So

    z_measured = z + bias + N(0, sigma(z)^2),   sigma(z) = sigma_a + sigma_b z^2

An outlier (a mismatched stereo correspondence, a flying pixel at a depth edge) replaces the depth
with a value uniform in [z - outlier_range, z + outlier_range]; a dropout returns no depth at all.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crosshand.core.errors import ConfigError


@dataclass
class DepthNoise:
    sigma_a: float = 2.0e-4  # m: depth-independent part of the axial noise
    sigma_b: float = 4.7e-3  # 1/m: sigma grows as sigma_b z^2 (D435 at 640 x 480)
    bias: float = 0.0  # m: added to every depth (a calibration error; a measurement effect)
    outlier_fraction: float = 0.0  # share of measured pixels with a wrong depth
    outlier_range: float = 0.03  # m: an outlier's depth is uniform within +- this of the true one
    dropout: float = 0.0  # share of pixels that return no depth

    def validate(self, where: str = "noise") -> None:
        if self.sigma_a < 0 or self.sigma_b < 0:
            raise ConfigError(f"{where}: sigma_a and sigma_b must be >= 0, got {self.sigma_a}, {self.sigma_b}")
        for name in ("outlier_fraction", "dropout"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ConfigError(f"{where}.{name} must lie in [0, 1), got {v}")
        if self.outlier_range < 0:
            raise ConfigError(f"{where}.outlier_range must be >= 0 m, got {self.outlier_range}")

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Axial standard deviation [m] at depth z [m]."""
        z = np.asarray(z, dtype=np.float64)
        return self.sigma_a + self.sigma_b * z * z

    def apply(self, z: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """True depths [M] -> (measured depths [M], kept [M] bool: False where a pixel dropped out)."""
        z = np.asarray(z, dtype=np.float64)
        out = z + self.bias + rng.normal(size=z.shape) * self.sigma(z)
        if self.outlier_fraction > 0:
            wild = rng.random(z.shape) < self.outlier_fraction
            out[wild] = z[wild] + rng.uniform(-self.outlier_range, self.outlier_range, size=int(wild.sum()))
        kept = rng.random(z.shape) >= self.dropout if self.dropout > 0 else np.ones(z.shape, dtype=bool)
        return out, kept
