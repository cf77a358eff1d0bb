"""Per-particle colours: by material id (a fixed palette) or by a scalar through a colour map.

Colours inside the renderer are float RGB in [0, 1], shape [N, 3]. A colour spec accepted by
`resolve_colors` is one of: an RGB triple (floats in [0, 1] or ints 0-255), a colour name or
'#rrggbb' string, or an array [N, 3] (uint8, or floats in [0, 1]).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crosshand.core.errors import CrosshandError


class RenderInputError(CrosshandError, ValueError):
    """Points or colours given to the renderer are malformed (NaN, wrong shape, length mismatch)."""


# Colour-blind friendly qualitative palette (Okabe-Ito, then greys), indexed by material id.
MATERIAL_PALETTE = np.array([
    [0.902, 0.624, 0.000],  # orange
    [0.337, 0.706, 0.914],  # sky blue
    [0.000, 0.620, 0.451],  # bluish green
    [0.941, 0.894, 0.259],  # yellow
    [0.000, 0.447, 0.698],  # blue
    [0.835, 0.369, 0.000],  # vermillion
    [0.800, 0.475, 0.655],  # reddish purple
    [0.350, 0.350, 0.350],  # dark grey
], dtype=np.float32)


@dataclass(frozen=True)
class ColorBar:
    """What a colour-by-scalar render draws as its legend: the map, its range and a label."""
    cmap: str
    vmin: float
    vmax: float
    label: str = ""

    def lookup(self, t: np.ndarray) -> np.ndarray:
        """Normalised values t in [0, 1] -> RGB [..., 3] float32."""
        return _cmap(self.cmap)(np.clip(t, 0.0, 1.0))[..., :3].astype(np.float32)


def _cmap(name: str):
    import matplotlib  # colour maps only: no figure, no display

    try:
        return matplotlib.colormaps[name]
    except KeyError:
        raise RenderInputError(f"unknown colour map {name!r}; e.g. viridis, plasma, magma, coolwarm") from None


def id_colors(ids: np.ndarray, palette: np.ndarray | None = None) -> np.ndarray:
    """Material (or link, or object) ids [N] -> RGB [N, 3]; ids wrap around the palette."""
    ids = np.asarray(ids)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise RenderInputError(f"ids must be a 1-D integer array, got shape {ids.shape} dtype {ids.dtype}")
    if ids.size and ids.min() < 0:
        raise RenderInputError(f"ids must be >= 0, got min {ids.min()}")
    pal = MATERIAL_PALETTE if palette is None else np.asarray(palette, dtype=np.float32)
    return pal[ids % len(pal)]


def scalar_colors(values: np.ndarray, cmap: str = "viridis", vmin: float | None = None,
                  vmax: float | None = None, label: str = "") -> tuple[np.ndarray, ColorBar]:
    """Scalars [N] -> (RGB [N, 3], the ColorBar to draw). vmin/vmax default to the data range;
    values outside are clipped to the map's ends."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1:
        raise RenderInputError(f"scalar values must be 1-D [N], got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise RenderInputError(f"scalar values contain NaN/inf (first at index {bad})")
    lo = float(values.min()) if vmin is None else float(vmin)
    hi = float(values.max()) if vmax is None else float(vmax)
    if hi < lo:
        raise RenderInputError(f"colour range vmin={lo} > vmax={hi}")
    bar = ColorBar(cmap, lo, hi, label)
    t = (values - lo) / (hi - lo) if hi > lo else np.zeros_like(values)
    return bar.lookup(t), bar


def _named_color(name: str) -> np.ndarray:
    from matplotlib.colors import to_rgb

    try:
        return np.asarray(to_rgb(name), dtype=np.float32)
    except ValueError:
        raise RenderInputError(f"unknown colour {name!r}") from None


def resolve_colors(spec: Any, n: int, what: str = "colors") -> np.ndarray:
    """A colour spec (see module doc) for n points -> RGB float32 [n, 3] in [0, 1]."""
    if isinstance(spec, str):
        return np.broadcast_to(_named_color(spec), (n, 3))
    arr = np.asarray(spec)
    if arr.dtype == object:
        raise RenderInputError(f"{what}: cannot interpret {type(spec).__name__} as colours")
    if arr.shape == (3,):
        rgb = arr.astype(np.float32) / (255.0 if np.issubdtype(arr.dtype, np.integer) or arr.max() > 1 else 1.0)
        return np.broadcast_to(rgb, (n, 3))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise RenderInputError(f"{what}: expected an RGB triple or an array [N, 3], got shape {arr.shape}")
    if arr.shape[0] != n:
        raise RenderInputError(f"{what}: {arr.shape[0]} colours for {n} points")
    if np.issubdtype(arr.dtype, np.integer):
        return arr.astype(np.float32) / 255.0
    arr = arr.astype(np.float32)
    if not np.all(np.isfinite(arr)):
        raise RenderInputError(f"{what}: colours contain NaN/inf")
    return np.clip(arr, 0.0, 1.0)
