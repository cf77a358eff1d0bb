"""Loss curves from a run's metrics.jsonl (matplotlib, Agg backend: no display needed).

Left: training and validation loss (normalised units) with the validation loss of predicting
"nothing moves" (zero displacement) as a dashed line: a model above it has learned nothing.
Right: the validation error per domain in SI units (one-step MSE [m^2] for simulated data, Chamfer
[m] for measured clouds), each with its nothing-moves reference.
"""
from __future__ import annotations

import json
from pathlib import Path

from crosshand.core.atomic import atomic_path


def read_metrics(path: str | Path) -> list[dict]:
    p = Path(path)
    if not p.is_file():
        return []
    rows = []
    for line in p.read_text().splitlines():
        line = line.strip()
        if line:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
    return rows


_SI_PANELS = (("sim_mse_m2", "sim one-step MSE [m²]"), ("real_chamfer_m", "measured one-step Chamfer [m]"))


def plot_loss_curves(metrics_path: str | Path, out_path: str | Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in read_metrics(metrics_path) if "epoch" in r]
    if not rows:
        return None
    ep = [r["epoch"] for r in rows]
    panels = [(k, label) for k, label in _SI_PANELS if any(r.get(f"val_{k}") is not None for r in rows)]
    fig, axes = plt.subplots(1, 1 + len(panels), figsize=(6 + 4.5 * len(panels), 4), squeeze=False)
    ax = axes[0][0]
    for key, label, style in (("train_loss", "train", "-"), ("val_loss", "validation", "-"),
                              ("ref_loss", "validation, nothing moves", "--")):
        ys = [r.get(key) for r in rows]
        if any(y is not None for y in ys):
            ax.plot(ep, ys, style, marker="o" if style == "-" else None, ms=3, label=label)
    ax.set_ylabel("loss (normalised: displacement / object RMS displacement, squared)")
    for ax, (key, label) in zip(axes[0][1:], panels):
        ax.plot(ep, [r.get(f"val_{key}") for r in rows], marker="o", ms=3, label="model")
        ax.plot(ep, [r.get(f"ref_{key}") for r in rows], "--", label="nothing moves")
        ax.set_ylabel(label)
    for ax in axes[0]:
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(out_path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return out
