"""One self-contained HTML report: plots, a 3D view of per-point error, tables, the decision log.

plotly's library is embedded inline once (no network needed to open the file); every figure is a
div drawn by it. Sections: the answer; error vs horizon (free rollout, windows, after the effect);
the region x phase table of excess error; error vs distance to contact; temporal signatures; the
3D view (measured points coloured by signed residual, predicted particles); before/after per
region; fitted parameters with intervals; the accept/reject log with every gate's statistics.
"""
from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from crosshand.diagnose.localise import PHASES, REGIONS


def _div(fig: Any) -> str:
    import plotly.io as pio

    return pio.to_html(fig, include_plotlyjs=False, full_html=False, config={"displaylogo": False})


def _table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    def fmt(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, dict):
            return ", ".join(f"{k}: {fmt(x)}" for k, x in v.items())
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{fmt(r.get(c))}</td>" for c in cols) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def horizon_figure(before: Any, after: Any | None) -> Any:
    import plotly.graph_objects as go

    fig = go.Figure()
    s = before.floor.sigma
    for e in before.episodes:
        fig.add_trace(go.Scatter(y=e.rms / s, mode="lines", name=f"{e.name} free rollout"))
        if np.isfinite(e.window_rms).any():
            fig.add_trace(go.Scatter(y=e.window_rms / s, mode="markers", name=f"{e.name} windows"))
    if after is not None:
        for e in after.episodes:
            fig.add_trace(go.Scatter(y=e.rms / after.floor.sigma, mode="lines", line={"dash": "dash"},
                                     name=f"{e.name} with the effect"))
    fig.add_hline(y=1.0, line={"color": "grey"}, annotation_text="noise floor")
    fig.update_layout(title="Error vs horizon (excess = RMS / noise floor)", xaxis_title="frame",
                      yaxis_title="excess", height=380)
    return fig


def table_figure(loc: dict[str, Any], title: str) -> Any:
    import plotly.graph_objects as go

    z = [[loc["table"][f"{r}|{p}"]["excess"] for p in PHASES] for r in REGIONS[:3]]
    z = [[np.nan if v is None else v for v in row] for row in z]
    fig = go.Figure(go.Heatmap(z=z, x=list(PHASES), y=list(REGIONS[:3]), colorscale="Reds",
                               colorbar={"title": "excess"}, text=[[f"{v:.2f}" for v in row] for row in z],
                               texttemplate="%{text}"))
    fig.update_layout(title=title, height=320)
    return fig


def contact_figure(loc: dict[str, Any]) -> Any:
    import plotly.graph_objects as go

    rows = loc["vs_contact_distance"]
    fig = go.Figure(go.Bar(x=[f"{r['from_m'] * 100:.1f}-{r['to_m'] * 100:.1f} cm" for r in rows],
                           y=[r["excess"] or 0.0 for r in rows]))
    fig.update_layout(title="Error vs distance to the hand", yaxis_title="excess", height=300)
    return fig


def lag_figure(loc: dict[str, Any]) -> Any:
    import plotly.graph_objects as go

    lags = loc["lag_correlation"]
    fig = go.Figure(go.Bar(x=list(lags.keys()), y=list(lags.values())))
    fig.update_layout(title=f"Correlation of the error with the hand speed by lag (peak at "
                            f"{loc['peak_lag_frames']} frames; growth exponent {loc['growth_exponent']})",
                      xaxis_title="lag [frames]", height=300)
    return fig


def particles_figure(comparison: Any, episode: int = 0, frame: int = -1) -> Any:
    """3D view: measured points coloured by signed residual, the prediction's particles in grey."""
    import plotly.graph_objects as go

    e = comparison.episodes[episode]
    f = e.frames[frame]
    lim = float(np.percentile(np.abs(f.residual), 95)) or 1e-3
    fig = go.Figure()
    if f.particles is not None:
        fig.add_trace(go.Scatter3d(x=f.particles[:, 0], y=f.particles[:, 1], z=f.particles[:, 2], mode="markers",
                                   marker={"size": 2, "color": "lightgrey"}, name="predicted particles"))
    fig.add_trace(go.Scatter3d(x=f.points[:, 0], y=f.points[:, 1], z=f.points[:, 2], mode="markers",
                               marker={"size": 3, "color": f.residual * 1000, "colorscale": "RdBu_r",
                                       "cmin": -lim * 1000, "cmax": lim * 1000, "colorbar": {"title": "mm"}},
                               name="measured (signed residual)"))
    hp = e.hand_particles[frame]
    fig.add_trace(go.Scatter3d(x=hp[:, 0], y=hp[:, 1], z=hp[:, 2], mode="markers",
                               marker={"size": 1.5, "color": "orange"}, name="hand"))
    fig.update_layout(title=f"Per-point error, {e.name}, frame {frame % len(e.frames)}", height=520,
                      scene={"aspectmode": "data"})
    return fig


def region_rows(before: dict[str, Any], after: dict[str, Any] | None) -> list[dict[str, Any]]:
    rows = []
    for k, v in before["table"].items():
        if v["excess"] is None:
            continue
        r, p = k.split("|")
        a = after["table"][k]["excess"] if after else None
        rows.append({"region": r, "phase": p, "points": v["n"], "excess before": v["excess"], "excess after": a})
    return rows


def structure_paragraph(before: dict[str, Any], after: dict[str, Any] | None) -> str:
    """The residual's coherent part (diagnose.structure) before and after the hand acts, in noise
    floors squared, with its sign-flip z: what "structured" is judged on."""
    rows = []
    for name, loc in (("model", before), ("with the effect", after)):
        st = (loc or {}).get("structure")
        if not st:
            continue
        rows += [{"model": name, "frames": k, "coherent part [floor^2]": v["coherent_ms"], "white part [floor^2]":
                  v["white_ms"], "sign-flip z": v["z"], "points": v["points"]} for k, v in st.items()]
    if not rows:
        return ""
    return ("<h2>Structure of the residual (the part neighbouring points share)</h2>"
            + _table(rows, ["model", "frames", "coherent part [floor^2]", "white part [floor^2]", "sign-flip z", "points"]))


def identifiability_cell(entry: dict[str, Any]) -> str | None:
    """The identifiability gate's three arms in a few words (None where the candidate was not
    fitted): each arm's statistic, and which arm failed."""
    arms = entry.get("identifiability")
    if not arms:
        return None
    o, b, c = arms["off_value"], arms["bound"], arms["collinearity"]
    lr = o.get("likelihood_ratio")
    words = [f"off excluded: {'yes' if o['excluded'] else 'NO'} (LR at off "
             f"{'-' if lr is None else f'{lr:.3g}'} vs {o['likelihood_ratio_threshold']:.3g})",
             f"stuck at a bound: {'YES' if b['stuck'] else 'no'}"
             + "".join(f" ({r['parameter']}: {r['verdict']})" for r in b["at_bound"]),
             f"max |corr| with the base {c['max_abs_correlation']:.3f} vs {c['threshold']:g}"
             + (f" ({', '.join(c['pair'])})" if c.get("pair") else "") + (": COLLINEAR" if c["collinear"] else "")]
    return "; ".join(words)


def render(path: str | Path, title: str, before: Any, loc_before: dict[str, Any], attribution: Any | None = None,
           after: Any | None = None, loc_after: dict[str, Any] | None = None, meta: dict[str, Any] | None = None) -> Path:
    """Write the report to `path` (atomically); returns the path."""
    from plotly.offline import get_plotlyjs

    from crosshand.core.atomic import write_bytes_atomic

    parts = [f"<h1>{html.escape(title)}</h1>"]
    if attribution is not None:
        parts.append(f"<p class='answer'><b>Answer:</b> {html.escape(attribution.answer)}</p>")
    s = before.summary()
    parts.append(f"<p>Noise floor {s['noise_floor_m'] * 1000:.3f} mm ({html.escape(s['noise_floor_source'])}); "
                 f"free-rollout excess {s['excess']:.3f}"
                 + (f", after adding the effect {after.summary()['excess']:.3f}" if after is not None else "") + "</p>")
    if meta:
        parts.append("<pre>" + html.escape(json.dumps(meta, indent=1, default=str)) + "</pre>")
    figs = [horizon_figure(before, after), table_figure(loc_before, "Excess error, region x phase (before)")]
    if loc_after is not None:
        figs.append(table_figure(loc_after, "Excess error, region x phase (after)"))
    figs += [contact_figure(loc_before), lag_figure(loc_before), particles_figure(before)]
    if after is not None:
        figs.append(particles_figure(after))
    parts += [f"<div class='plot'>{_div(f)}</div>" for f in figs]
    parts.append("<h2>Before / after per region and phase</h2>")
    parts.append(_table(region_rows(loc_before, loc_after), ["region", "phase", "points", "excess before", "excess after"]))
    parts.append(structure_paragraph(loc_before, loc_after))
    if attribution is not None:
        parts.append("<h2>Fitted parameters (accepted effects), with 2-sigma intervals</h2>")
        # "estimate" says how the values were obtained (all episodes, and bias-corrected or not)
        rows = [{"effect": a["candidate"], "parameters": a["parameters"], "interval": a.get("interval"),
                 "estimate": a.get("estimate"), "held-out gain": a.get("held_out_gain"), "base refit": a.get("base")}
                for a in attribution.accepted]
        parts.append(_table(rows, ["effect", "parameters", "interval", "estimate", "held-out gain", "base refit"]) if rows
                     else "<p>None accepted.</p>")
        parts.append("<h2>Accept / reject log</h2>")
        parts.append(_table([{**e, "identifiability": identifiability_cell(e)} for e in attribution.log],
                            ["round", "candidate", "accepted", "reason", "held_out_gain", "gain_se",
                             "delta_bic", "theta", "interval", "identifiability", "max_base_correlation",
                             "region_before", "region_after", "linear_prediction"]))
        parts.append(f"<p>Effective sample size: {html.escape(json.dumps(attribution.n_eff))}; cost: "
                     f"{html.escape(json.dumps(attribution.cost))}; numerical checks: "
                     f"{html.escape(json.dumps(attribution.numerical))}</p>")
    style = ("body{font-family:sans-serif;margin:2em;max-width:1200px} table{border-collapse:collapse;font-size:12px}"
             "td,th{border:1px solid #ccc;padding:3px 6px} .answer{font-size:18px;background:#f4f4f4;padding:8px}")
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{style}</style><script type='text/javascript'>{get_plotlyjs()}</script></head>"
           f"<body>{''.join(parts)}</body></html>")
    return write_bytes_atomic(Path(path), doc.encode("utf-8"))
