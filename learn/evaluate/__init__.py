"""Evaluation of a world model against simple-physics baselines, with 95% intervals over episodes.

    evaluate_episodes(model, episodes, horizons=(5, 10)) -> result dict (runner.py)
    format_markdown(result) -> eval.md text (report.py)

Predictors (baselines.py): the model, "nothing moves", "constant velocity", "the object follows
the hand in contact" and, for rigid objects, "the object is pushed out of the hand"; metrics (episode.py): one-step MSE / Chamfer / EMD and the same after
rollouts of each horizon from several start frames; aggregation (stats.py) per (embodiment,
domain) group and overall, non-finite episode errors counted and failing the row.
"""
from crosshand.learn.evaluate.baselines import BASELINES, CONTACT_DISTANCE, PREDICTORS
from crosshand.learn.evaluate.report import format_markdown
from crosshand.learn.evaluate.runner import DEFAULT_HORIZONS, evaluate_episodes
from crosshand.learn.evaluate.stats import mean_ci95, summarise

__all__ = ["BASELINES", "CONTACT_DISTANCE", "PREDICTORS", "DEFAULT_HORIZONS", "evaluate_episodes", "format_markdown",
           "mean_ci95", "summarise"]
