"""Evaluate a world model and the baselines on many episodes, grouped by (embodiment, domain)."""
from __future__ import annotations

from collections import defaultdict
from typing import Sequence

import torch

from crosshand.learn.data.episodes import Episode
from crosshand.learn.evaluate.baselines import CONTACT_DISTANCE, PREDICTORS
from crosshand.learn.evaluate.episode import episode_errors, metric_names
from crosshand.learn.evaluate.stats import summarise
from crosshand.learn.model.particle_model import ParticleWorldModel

DEFAULT_HORIZONS = (5, 10)


def _summarise_rows(rows: list[dict], metrics: list[str]) -> dict:
    return {p: {m: summarise([r["values"][p].get(m) for r in rows]) for m in metrics} for p in PREDICTORS}


def verdict(summary: dict, metrics: Sequence[str]) -> dict:
    """Where the model loses: metrics whose model mean exceeds a baseline's, and non-finite episodes.

    {"loses_to": {metric: [baselines with a lower mean]}, "nonfinite": {metric: count}, "ok": bool}
    """
    loses, nonfinite = {}, {}
    for m in metrics:
        mine = summary["model"][m]
        if mine["nonfinite"]:
            nonfinite[m] = mine["nonfinite"]
        if mine["n"] == 0:
            continue
        worse = [p for p in PREDICTORS[1:] if summary[p][m]["n"] and summary[p][m]["mean"] < mine["mean"]]
        if worse:
            loses[m] = worse
    return {"loses_to": loses, "nonfinite": nonfinite, "ok": not loses and not nonfinite}


def evaluate_episodes(model: ParticleWorldModel, episodes: Sequence[Episode],
                      horizons: Sequence[int] = DEFAULT_HORIZONS, device: torch.device | str = "cpu",
                      emd: bool = True, contact_distance: float = CONTACT_DISTANCE, progress: bool = False,
                      first_frame: int = 0) -> dict:
    """{"groups": {"<embodiment>/<domain>": {predictor: {metric: stats}}}, "all": ..., "verdict": {group: ...},
    "episodes": [per-episode rows], "horizons": [...], "metrics": [...], "contact_distance": m}."""
    horizons = sorted(set(int(h) for h in horizons))
    if not horizons or horizons[0] < 1:
        raise ValueError(f"rollout horizons must be >= 1, got {horizons}")
    model = model.to(device).eval()
    metrics = metric_names(horizons)
    rows = []
    bar = None
    if progress:
        from crosshand.core.progress import progress_bar

        bar = progress_bar()
        bar.start()
        task = bar.add_task("evaluate", total=len(episodes))
    try:
        for ep in episodes:
            r = episode_errors(model, ep, horizons, device, emd, contact_distance, first_frame=first_frame)
            r.update({"episode": ep.name, "embodiment": ep.embodiment, "domain": ep.domain, "task": ep.task})
            rows.append(r)
            if bar is not None:
                bar.update(task, advance=1, description=f"evaluate {ep.embodiment}/{ep.task}")
    finally:
        if bar is not None:
            bar.stop()
    groups = defaultdict(list)
    for r in rows:
        groups[f"{r['embodiment']}/{r['domain']}"].append(r)
    summaries = {g: _summarise_rows(rs, metrics) for g, rs in sorted(groups.items())}
    overall = _summarise_rows(rows, metrics)
    return {"groups": summaries, "all": overall, "episodes_per_group": {g: len(rs) for g, rs in groups.items()},
            "verdict": {**{g: verdict(s, metrics) for g, s in summaries.items()}, "all": verdict(overall, metrics)},
            "episodes": rows, "horizons": horizons, "metrics": metrics, "contact_distance": contact_distance}
