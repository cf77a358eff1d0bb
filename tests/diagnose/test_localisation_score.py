"""The benchmark's localisation figure (benchmark.run: region_displacements, acting_regions,
localised, constant_answer_baseline) can fail: a diagnosis that always answers "near floor" fails
it where the hidden effect acts near the hand, although the bottom layers hold more than 20% of
the particles that effect moved (the rule until session 10, which "near floor" passed 9/9 on
tiny_levels). Synthetic doughs on a lattice, displacements set by hand; no Taichi."""
import numpy as np
import pytest

from crosshand.diagnose.benchmark.run import (acting_regions, constant_answer_baseline, localised,
                                              region_displacements)

SP = 0.005       # particle spacing [m]
SIGMA = 5e-4     # noise floor [m]


def _dough():
    """A 10 x 10 x 5 block of particles on the table (z = 0), centres from 2.5 mm up."""
    g = np.arange(10) * SP
    x, y, z = np.meshgrid(g, g, np.arange(5) * SP + 0.5 * SP, indexing="ij")
    return np.c_[x.ravel(), y.ravel(), z.ravel()]


def _hand():
    """A fingertip's particles 4 mm above one corner of the top."""
    return np.array([[0.0, 0.0, 0.027], [0.004, 0.0, 0.027], [0.0, 0.004, 0.027]])


def _frames(shift, n=3):
    a = _dough()
    return [(a + shift(a), a, _hand()) for _ in range(n)]


def _near_hand_effect(p):
    # a sticky fingertip: particles within 12 mm of it moved 3 mm, the rest of the dough dragged
    # along by 0.6 mm (a little over the noise: they count as moved)
    d = np.min(np.linalg.norm(p[:, None, :] - _hand()[None], axis=2), axis=1)
    return np.where(d < 0.012, 3e-3, 6e-4)[:, None] * np.array([[1.0, 0.0, 0.0]])


def test_an_effect_near_the_hand_is_not_localised_by_answering_near_floor():
    stats = region_displacements(_frames(_near_hand_effect), 0.0, SP, SIGMA)
    assert stats["near hand"]["rms_displacement"] == pytest.approx(3e-3, rel=1e-9)
    assert stats["near floor"]["rms_displacement"] == pytest.approx(6e-4, rel=1e-9)
    # the old rule: near floor holds >= 20% of the moved surface particles, and passed
    moved = {r: v["moved"] for r, v in stats.items()}
    assert moved["near floor"] >= 0.2 * sum(moved.values())
    assert acting_regions(stats) == ["near hand"]
    assert localised({"region": "near floor"}, stats) is False
    assert localised({"region": "near hand"}, stats) is True
    assert localised(None, stats) is None


def test_an_effect_that_moves_the_whole_dough_alike_acts_everywhere():
    stats = region_displacements(_frames(lambda p: np.tile([[2e-3, 1e-3, 0.0]], (len(p), 1))), 0.0, SP, SIGMA)
    assert acting_regions(stats) == ["near hand", "near floor", "free surface"]
    assert all(localised({"region": r}, stats) for r in stats)


def test_a_floor_effect_is_localised_near_the_floor_only():
    # the bottom layer (z < 6 mm) slides 2 mm, the rest 0.2 mm (under the noise)
    stats = region_displacements(_frames(lambda p: np.where(p[:, 2] < 0.006, 2e-3, 2e-4)[:, None] * [[1, 0, 0]]),
                                 0.0, SP, SIGMA)
    assert acting_regions(stats) == ["near floor"]
    assert not localised({"region": "near hand"}, stats) and not localised({"region": "free surface"}, stats)


def test_an_effect_that_moves_nothing_past_the_noise_is_not_scored():
    stats = region_displacements(_frames(lambda p: np.full((len(p), 3), 1e-5)), 0.0, SP, SIGMA)
    assert acting_regions(stats) == [] and localised({"region": "near floor"}, stats) is None


def test_the_constant_answer_baseline_beside_the_figure():
    rows = [{"flagged": {"region": "near floor"}, "acting_regions": ["near hand"]},
            {"flagged": {"region": "near floor"}, "acting_regions": ["near hand", "near floor", "free surface"]},
            {"flagged": {"region": "near hand"}, "acting_regions": ["near floor"]}]
    line = constant_answer_baseline(rows)
    # "near floor" is flagged most often; it is where the effect acts in 2 of the 3
    assert line.startswith('0.67 (2/3) always "near floor"') and "2/3 datasets where" in line
    assert constant_answer_baseline([]).startswith("n/a")


def _floor_effect(p):
    return np.where(p[:, 2] < 0.006, 2e-3, 2e-4)[:, None] * np.array([[1.0, 0.0, 0.0]])


def _whole_dough(p):
    return np.tile([[2e-3, 1e-3, 0.0]], (len(p), 1))


def _rows(rule):
    """One row per synthetic effect (near the hand, at the floor, the whole dough), flagged by `rule`
    (a function of the row's region stats), as the benchmark stores them."""
    rows = []
    for effect in (_near_hand_effect, _floor_effect, _whole_dough):
        stats = region_displacements(_frames(effect), 0.0, SP, SIGMA)
        rows.append({"effect_regions": stats, "acting_regions": acting_regions(stats),
                     "flagged": {"region": rule(stats)}})
    return rows


def test_a_constant_answer_scores_below_a_localising_rule_on_both_new_figures():
    from crosshand.diagnose.benchmark.localisation_score import rank_figure, where_not_everywhere

    real = _rows(lambda s: max(s, key=lambda r: s[r]["rms_displacement"]))   # where the effect moved most
    const = _rows(lambda s: "near floor")
    # the old figure cannot tell them apart on the whole dough (any answer is right there); on the
    # two localised effects the real rule is right twice, "near floor" once; a random region is right
    # 1/3 of the time on each; the best constant (hindsight) is right once ("near hand" first on the tie)
    assert where_not_everywhere(real) == '1.00 (2/2); best constant answer 0.50 (always "near hand"); chance 0.33'
    assert where_not_everywhere(const).startswith("0.50 (1/2); best constant answer 0.50")
    # rank scores: the real rule 1 (hand), 1 (floor), 0.5 (whole dough: three equal regions, a tie
    # though their RMS differ in the last digit); "near floor" 0 (hand: both other regions moved more),
    # 1, 0.5; the best constant is "near hand": 1, 0.25 (a tie with the free surface, both below the
    # floor), 0.5 -> 7/12
    assert rank_figure(real) == '0.83 (n=3); best constant answer 0.58 (always "near hand"); chance 0.50'
    assert rank_figure(const).startswith("0.50 (n=3)")


def test_the_rank_score_edge_cases():
    from crosshand.diagnose.benchmark.localisation_score import rank_score

    stats = region_displacements(_frames(_near_hand_effect), 0.0, SP, SIGMA)
    assert rank_score("near hand", stats) == 1.0 and rank_score("near floor", stats) == 0.0
    assert rank_score("free surface", stats) == 0.5      # between 3 mm and 0.6 mm
    assert rank_score(None, stats) is None and rank_score("near hand", None) is None
    still = region_displacements(_frames(lambda p: np.full((len(p), 3), 1e-5)), 0.0, SP, SIGMA)
    assert rank_score("near hand", still) is None       # nothing moved past the noise
    # a flagged region that holds no surface particle is ranked below every other
    empty = {**stats, "near hand": {"n": 0.0, "moved": 0.0, "rms_displacement": 0.0}}
    assert rank_score("near hand", empty) == 0.0
    assert rank_score("free surface", empty) == 1.0     # one other region, 0.6 mm < 0.70 mm
