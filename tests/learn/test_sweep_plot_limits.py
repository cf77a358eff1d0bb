"""The co-training chart's y limit: a run-away row is clipped so the other bars stay readable."""
from __future__ import annotations

import math

from crosshand.learn.sweep.aggregate import outlier_top, plot_cotrain


def test_outlier_top_clips_a_runaway_and_leaves_ordinary_rows_alone():
    fig4 = [6.36, 6.58, 6.35, 6.60, 6.74, 6.68, 82.97, 6.47, 6.43]  # Fig. 4's cpu means and baselines
    top = outlier_top(fig4)
    assert top is not None and math.isclose(top, 1.25 * 6.74)
    assert top < 82.97 and all(v <= top for v in fig4 if v != 82.97)
    assert outlier_top([6.36, 6.58, 7.9, 6.47]) is None        # within 3x of the median: no clipping
    assert outlier_top([6.4]) is None and outlier_top([]) is None
    assert outlier_top([6.4, float("nan"), 6.5]) is None        # non-finite values are ignored


def test_plot_cotrain_writes_a_clipped_chart(tmp_path):
    rows = [{"task": "plasticine", "ratio": r, "mean": m, "ci95": 0.1, "metric": "rollout25_chamfer"}
            for r, m in ((0.0, 6.36), (1.0, 6.60), ("sim_only", 82.97))]
    paths = plot_cotrain(rows, tmp_path)
    assert [p.name for p in paths] == ["cotrain_plasticine.png"] and paths[0].stat().st_size > 0
