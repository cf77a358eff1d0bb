"""Pictures of a planning run: the object (blue) against the target (red), seen from above and the side."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def _figure(obj: np.ndarray, target: np.ndarray, title: str, lim: tuple[np.ndarray, np.ndarray]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 4), dpi=80)
    lo, hi = lim
    for ax, (i, j, names) in zip(axes, [(0, 1, ("x", "y")), (0, 2, ("x", "z"))]):
        ax.scatter(target[:, i] * 1e3, target[:, j] * 1e3, s=6, c="tab:red", alpha=0.5, label="target")
        ax.scatter(obj[:, i] * 1e3, obj[:, j] * 1e3, s=6, c="tab:blue", alpha=0.7, label="object")
        ax.set_xlim(lo[i] * 1e3, hi[i] * 1e3)
        ax.set_ylim(lo[j] * 1e3, hi[j] * 1e3)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{names[0]} [mm]")
        ax.set_ylabel(f"{names[1]} [mm]")
    axes[0].set_title("top")
    axes[1].set_title("side")
    axes[1].legend(loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def render_frames(objects: Sequence[np.ndarray], target: np.ndarray, out: str | Path, titles: Sequence[str],
                  gif: bool = True) -> list[Path]:
    """step_<k>.png per object state (and run.gif of them), written atomically into `out`."""
    import io

    import matplotlib.pyplot as plt
    from PIL import Image

    from crosshand.core.atomic import write_bytes_atomic

    out = Path(out)
    allp = np.concatenate([np.asarray(target)] + [np.asarray(o) for o in objects])
    pad = 0.005
    lim = (allp.min(0) - pad, allp.max(0) + pad)
    paths, frames = [], []
    for k, (obj, title) in enumerate(zip(objects, titles)):
        fig = _figure(np.asarray(obj), np.asarray(target), title, lim)
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        paths.append(write_bytes_atomic(out / f"step_{k}.png", buf.getvalue()))
        frames.append(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))
    if gif and frames:
        buf = io.BytesIO()
        frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=800, loop=0)
        paths.append(write_bytes_atomic(out / "run.gif", buf.getvalue()))
    return paths
