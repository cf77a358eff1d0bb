"""Reach of the human hand's plasticine primitives from the env's placement (plan/reach.py)."""
from __future__ import annotations

import dataclasses

import pytest


@pytest.fixture(scope="module")
def human_env(ti_backend):
    from crosshand.sim.envs import load_env_config, make_env

    env = make_env(load_env_config("configs/envs/plasticine.yaml", ["hand=human", "articulation.convex=hull"]))
    yield env
    env.close()


def test_human_primitives_reach_the_dough_and_did_not_with_the_hanging_thumb(human_env, monkeypatch):
    """The goal (>= 80 % of random primitives touch the dough) on 4 doughs x 4 draws per primitive;
    the same draws with the joints' zero as the rest pose (the thumb 5.6 cm below the palm, so the
    placement held the fingers 5 cm above the dough) stay under it: the test tells the two apart."""
    from crosshand.plan.reach import primitive_reach
    from crosshand.robots.hand import Hand

    new = primitive_reach(human_env, seeds=4, per_seed=4)
    assert new["all"] >= 0.8 and min(new.values()) >= 0.5, new
    hanging = Hand(dataclasses.replace(human_env.hand.description, rest_pose={}))
    monkeypatch.setattr(human_env, "hand", hanging)
    monkeypatch.setattr(human_env, "_start_particles_cache", {})  # the start pose's particles, per hand
    old = primitive_reach(human_env, seeds=4, per_seed=4)
    assert old["all"] < 0.8, old
    assert old["all"] < new["all"] - 0.2, (old, new)


def test_the_reach_interval_counts_doughs_not_draws():
    """Per-dough shares 1, 1, 0.5, 0.5 (4 draws each): mean 0.75, s = 0.2887, t(0.975, 3) = 3.182,
    half-width 3.182 * 0.2887 / 2 = 0.459: far wider than the binomial interval of 16
    independent draws (+-0.21), which would overstate what 4 doughs show."""
    import math

    from crosshand.plan.reach import clustered_interval

    ci = clustered_interval([1.0, 1.0, 0.5, 0.5], per_seed=4)
    s = math.sqrt(((0.25 ** 2) * 4) / 3)
    assert ci["mean"] == 0.75 and ci["doughs"] == 4 and ci["draws"] == 16
    assert abs(ci["half_width"] - 3.182446305284263 * s / 2) < 1e-9
    assert abs(ci["low"] - (0.75 - ci["half_width"])) < 1e-12 and ci["half_width"] > 0.4
    assert math.isnan(clustered_interval([0.8], per_seed=4)["half_width"])


def test_the_interval_mean_is_the_pooled_reach_of_the_same_draws(human_env):
    """Equal draws per dough, drawn in the same order: the mean of the per-dough shares is the
    pooled share primitive_reach reports (exact up to float summation, 1e-12)."""
    import numpy as np

    from crosshand.plan.reach import primitive_reach, reach_interval

    pooled = primitive_reach(human_env, seeds=3, per_seed=2, rng=np.random.default_rng(5))
    ci = reach_interval(human_env, seeds=3, per_seed=2, rng=np.random.default_rng(5))
    assert set(ci) == set(pooled)
    for k, v in pooled.items():
        assert abs(ci[k]["mean"] - v) < 1e-12 and ci[k]["doughs"] == 3 and ci[k]["draws"] == 6
