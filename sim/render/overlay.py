"""Legends drawn onto a rendered frame: a vertical colour bar with its range and label, a title.

Text uses Pillow's built-in bitmap font, so nothing needs a display or a system font.
"""
from __future__ import annotations

import numpy as np

from crosshand.sim.render.colors import ColorBar


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def draw_overlays(image: np.ndarray, colorbar: ColorBar | None = None, title: str | None = None) -> np.ndarray:
    """image [H, W, 3] uint8 -> a copy with a colour bar at the right edge and a title top-left.

    The bar's top row is the map at vmax and its bottom row the map at vmin. Images smaller than
    64x32 pixels have no room for a legend and get none.
    """
    from PIL import Image, ImageDraw, ImageFont

    H, W = image.shape[:2]
    out = image.copy()
    font = ImageFont.load_default()
    if colorbar is not None and H >= 32 and W >= 64:
        bar_h = max(int(0.6 * H), 8)
        bar_w = max(W // 40, 6)
        top = (H - bar_h) // 2
        left = W - bar_w - max(W // 12, 40)
        t = np.linspace(1.0, 0.0, bar_h)  # top = vmax
        rgb = (colorbar.lookup(t) * 255 + 0.5).astype(np.uint8)  # [bar_h, 3]
        out[top:top + bar_h, left:left + bar_w] = rgb[:, None, :]
        out[top - 1, left - 1:left + bar_w + 1] = 0  # thin black frame
        out[top + bar_h, left - 1:left + bar_w + 1] = 0
        out[top - 1:top + bar_h + 1, left - 1] = 0
        out[top - 1:top + bar_h + 1, left + bar_w] = 0
        img = Image.fromarray(out)
        draw = ImageDraw.Draw(img)
        draw.text((left + bar_w + 4, top - 5), _fmt(colorbar.vmax), fill=(0, 0, 0), font=font)
        draw.text((left + bar_w + 4, top + bar_h - 6), _fmt(colorbar.vmin), fill=(0, 0, 0), font=font)
        if colorbar.label:
            draw.text((left - 2, top - 18), colorbar.label, fill=(0, 0, 0), font=font)
        out = np.asarray(img).copy()
    if title:
        img = Image.fromarray(out)
        ImageDraw.Draw(img).text((6, 6), title, fill=(0, 0, 0), font=font)
        out = np.asarray(img).copy()
    return out
