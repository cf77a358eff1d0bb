"""The HTML report: self-contained, every section present; rendered in headless Chromium."""
import subprocess
from pathlib import Path

import numpy as np
import pytest

from crosshand.diagnose.compare import Comparison, EpisodeComparison, FrameResiduals
from crosshand.diagnose.localise import localise
from crosshand.diagnose.noise_floor import NoiseFloor
from crosshand.diagnose.report import render

CHROMIUM = "/usr/bin/chromium"


class _Attribution:
    answer = "missing effect(s): floor_friction"
    accepted = [{"candidate": "floor_friction", "parameters": {"floor.friction": 0.62},
                 "interval": [[0.55], [0.69]], "held_out_gain": 0.4, "base": {"plasticine.E": 5e4}}]
    log = [{"round": 1, "candidate": "floor_friction", "accepted": True, "reason": "accepted", "held_out_gain": 0.4},
           {"round": 1, "candidate": "damping", "accepted": False, "reason": "failed: held_out_gain"}]
    n_eff = {"n": 1000, "n_eff": 120.0}
    cost = {"batched_solves": 7}
    numerical = []


def _comparison(scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    eps = []
    for k in range(2):
        frames = []
        T = 8
        hand = np.zeros((T, 20, 3))
        hand[:, :, 2] = np.linspace(0.06, 0.02, T)[:, None]
        for t in range(T):
            pts = rng.uniform([-0.02, -0.02, 0.0], [0.02, 0.02, 0.025], (150, 3))
            res = scale * rng.normal(0, 1e-3 * (1 + t / 4), 150)
            frames.append(FrameResiduals(pts, res, np.linalg.norm(pts - hand[t, 0], axis=1),
                                         pts + rng.normal(0, 1e-3, pts.shape)))
        rms = np.array([np.sqrt(np.mean(f.residual ** 2)) for f in frames])
        eps.append(EpisodeComparison(f"ep{k}", frames, rms, rms, np.full(T, np.nan), rms * 0.8, np.ones(T) * 0.1,
                                     np.linspace(0.04, 0.0, T), hand))
    return Comparison(eps, NoiseFloor(1e-3, "static frames (3)", 300), 4)


def _report(tmp_path: Path) -> Path:
    before, after = _comparison(1.0), _comparison(0.5, seed=1)
    return render(tmp_path / "report.html", "test report", before, localise(before), _Attribution(), after,
                  localise(after))


def test_report_is_self_contained_with_every_section(tmp_path):
    import re

    text = _report(tmp_path).read_text()
    assert not re.search(r"<script[^>]*\bsrc=", text)     # no script fetched when the file is opened
    assert "plotly.js v" in text                           # the library itself is inline
    for needle in ("missing effect(s): floor_friction", "Error vs horizon", "region x phase", "Per-point error",
                   "Accept / reject log", "failed: held_out_gain", "floor.friction", "Before / after",
                   "Structure of the residual", "sign-flip z"):
        assert needle in text, needle
    assert text.count("class='plot'") == 7   # horizon, 2 tables, contact, lags, 2 3D views
    assert text.count('class="plotly-graph-div"') == 7     # every figure is a plotly graph


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is absent (Debian: apt-get install chromium)")
def test_report_renders_in_headless_chromium(tmp_path):
    from PIL import Image

    page = _report(tmp_path)
    shot = tmp_path / "shot.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--virtual-time-budget=15000", "--window-size=1200,2400", f"--screenshot={shot}", page.as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (2400, 1200)
    # the plots are drawn: the heatmap's reds and the lines' colours cover many pixels, which a
    # page with only text (plots failed) would not have
    colourful = np.abs(img.astype(int) - img.mean(axis=2, keepdims=True)).max(axis=2) > 40
    assert colourful.mean() > 0.02, colourful.mean()


def test_the_log_says_which_identifiability_arm_failed(tmp_path):
    """A candidate rejected as not identifiable: the report's log names the arm (here the trade-off
    with the yield stress) with its statistic, from the decision's own record."""
    from crosshand.diagnose import stats

    c = np.array([[1e-4, 0, 0], [0, 1e-4, -0.97e-4], [0, -0.97e-4, 1e-4]])
    d = stats.decide("hardening", 0.3, 0.05, 4, -10.0, np.array([0.0, 0.0, 0.5]), c, [2], [0, 1], np.array([0.0]),
                     np.array([-1, -1, 0.0]), np.array([1, 1, 3.0]), 3.0, 1.5, stats.GateConfig(),
                     names=["plasticine.E", "plasticine.yield_stress", "hardening.modulus"])

    class Rejected(_Attribution):
        log = [{"round": 1, "candidate": "hardening", "accepted": False, "reason": d.reason, "gates": d.gates,
                **d.figures}]

    before = _comparison(1.0)
    text = render(tmp_path / "r.html", "t", before, localise(before), Rejected()).read_text()
    assert "collinear with a base parameter: |corr(hardening.modulus, plasticine.yield_stress)| = 0.970" in text
    assert "max |corr| with the base 0.970 vs 0.95 (hardening.modulus, plasticine.yield_stress): COLLINEAR" in text
    assert "off excluded: yes" in text and "stuck at a bound: no" in text
