"""undulating_marl.tools.aggregates: rliable's IQM, mean, profiles and probability of
improvement with stratified-bootstrap intervals, against hand-computed cases."""

import math

import numpy as np
import pytest

from undulating_marl.tools.aggregates import (
    aggregate,
    interval,
    iqm_of,
    mean_of,
    performance_profile,
    probability_of_improvement,
    stratified_resample,
)


def test_iqm_cuts_a_quarter_from_each_end_as_scipy_and_rliable_do():
    from scipy.stats import trim_mean

    assert iqm_of(np.array([[1.0], [2.0], [3.0], [4.0]])) == pytest.approx(2.5)  # 4 values: cut 1 each end
    assert iqm_of(np.array([[0.0, 1.0, 2.0, 3.0], [100.0, -100.0, 1.5, 2.5]])) == pytest.approx(1.75)
    assert iqm_of(np.array([[3.0, 7.0, 100.0]])) == pytest.approx(110 / 3)  # 3 values: int(0.75) = 0 cut
    rng = np.random.default_rng(5)
    for shape in ((5, 7), (10, 3), (2, 1), (7, 7)):
        x = rng.normal(size=shape)
        assert iqm_of(x) == pytest.approx(trim_mean(x, 0.25, axis=None))
    stack = rng.normal(size=(4, 5, 3))  # a stack of matrices: one IQM each
    np.testing.assert_allclose(iqm_of(stack), [trim_mean(m, 0.25, axis=None) for m in stack])
    assert mean_of(np.array([[1.0, 2.0], [3.0, 6.0]])) == pytest.approx(3.0)


@pytest.mark.parametrize("value", [0.0, 0.37, -2.5])
def test_the_aggregates_of_a_constant_are_the_constant(value):
    scores = np.full((5, 4), value)
    for est in aggregate(scores, reps=200).values():
        assert est.point == pytest.approx(value) and est.low == pytest.approx(value)
        assert est.high == pytest.approx(value)


def test_the_bootstrap_resamples_runs_within_each_task():
    scores = np.array([[0.0, 10.0], [1.0, 11.0], [0.5, 10.5]])
    rep = stratified_resample(scores, 500, np.random.default_rng(0))
    assert rep.shape == (500, 3, 2)
    assert set(np.unique(rep[:, :, 0])) <= {0.0, 1.0, 0.5} and set(np.unique(rep[:, :, 1])) <= {10.0, 11.0, 10.5}
    # pooling the tasks would let a replicate's mean fall to 0.5 or rise to 10.5; stratified it stays in [5, 6]
    means = mean_of(rep)
    assert means.min() >= 5.0 and means.max() <= 6.0
    est = interval(scores, mean_of, reps=2000)
    assert est.point == pytest.approx(5.5) and 5.0 <= est.low <= est.point <= est.high <= 6.0
    # no spread within any task: no spread at all, though the tasks differ
    flat = interval(np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]), mean_of, reps=300)
    assert flat.low == flat.high == flat.point == 0.5


def test_two_runs_of_one_task_give_the_hand_computed_interval():
    # replicate means of runs (0, 1): 0 with p 1/4, 0.5 with p 1/2, 1 with p 1/4: the 95% interval is [0, 1]
    est = interval([[0.0], [1.0]], mean_of, reps=4000, seed=3)
    assert (est.point, est.low, est.high) == (0.5, 0.0, 1.0)
    narrow = interval([[0.0], [1.0]], mean_of, reps=4000, seed=3, confidence=0.4)  # the middle 40%: 0.5
    assert narrow.low == narrow.high == 0.5


def test_intervals_contain_the_point_and_repeat_for_a_seed():
    rng = np.random.default_rng(11)
    x, y = rng.uniform(size=(5, 7)), rng.uniform(size=(6, 7)) * 0.8
    for stat in (iqm_of, mean_of):
        a, b = interval(x, stat, reps=1000, seed=4), interval(x, stat, reps=1000, seed=4)
        assert a == b and a.low <= a.point <= a.high and a.low < a.high
        assert interval(x, stat, reps=1000, seed=5) != a
    poi = probability_of_improvement(x, y, reps=1000, seed=4)
    assert poi == probability_of_improvement(x, y, reps=1000, seed=4)
    for est in [*poi["per_task"], poi["suite"]]:
        assert 0.0 <= est.low <= est.point <= est.high <= 1.0
    prof = performance_profile(x, [0.0, 0.25, 0.5, 0.75], reps=1000, seed=4)
    assert (prof["low"] <= prof["fraction"]).all() and (prof["fraction"] <= prof["high"]).all()


def test_performance_profile_counts_scores_strictly_above_tau():
    scores = np.array([[0.1, 0.5], [0.9, 0.3]])
    prof = performance_profile(scores, [0.0, 0.3, 0.5, 0.95], reps=500)
    np.testing.assert_allclose(prof["fraction"], [1.0, 0.5, 0.25, 0.0])  # 0.3 itself is not above 0.3
    np.testing.assert_array_equal(prof["tau"], [0.0, 0.3, 0.5, 0.95])
    assert (np.diff(prof["fraction"]) <= 0).all()
    one = performance_profile([[0.2, 0.8]], [0.5], reps=10)  # one run: no band
    assert one["fraction"][0] == 0.5 and math.isnan(one["low"][0]) and math.isnan(one["high"][0])


def test_probability_of_improvement_counts_pairs_with_ties_as_halves():
    x = np.array([[1.0, 5.0], [3.0, 5.0]])
    y = np.array([[2.0, 5.0], [2.0, 4.0]])
    poi = probability_of_improvement(x, y, reps=500)
    # task 0: of (1,2) (1,2) (3,2) (3,2), two wins: 0.5; task 1: (5,5) (5,4) (5,5) (5,4): 0.5 + 1 + 0.5 + 1 over 4
    assert [e.point for e in poi["per_task"]] == [0.5, 0.75]
    assert poi["suite"].point == pytest.approx(0.625)
    back = probability_of_improvement(y, x, reps=500)
    for a, b in zip([*poi["per_task"], poi["suite"]], [*back["per_task"], back["suite"]], strict=True):
        assert a.point + b.point == pytest.approx(1.0)
    assert probability_of_improvement([[2.0]], [[2.0]], reps=10)["suite"].point == 0.5
    assert probability_of_improvement([[3.0], [4.0]], [[1.0], [2.0]], reps=200)["suite"] == \
        probability_of_improvement([[3.0], [4.0]], [[1.0], [2.0]], reps=200)["suite"]


def test_probability_of_improvement_is_mann_whitneys_u_over_the_pairs():
    from scipy.stats import mannwhitneyu

    rng = np.random.default_rng(2)
    x, y = rng.integers(0, 4, size=(6, 3)).astype(float), rng.integers(0, 4, size=(4, 3)).astype(float)  # ties
    poi = probability_of_improvement(x, y, reps=100)
    for t in range(3):
        u = mannwhitneyu(x[:, t], y[:, t], alternative="greater").statistic
        assert poi["per_task"][t].point == pytest.approx(u / (6 * 4))
    assert poi["suite"].point == pytest.approx(np.mean([e.point for e in poi["per_task"]]))
    p_xy = probability_of_improvement(x, y, reps=100)["suite"].point
    p_yx = probability_of_improvement(y, x, reps=100)["suite"].point
    assert p_xy + p_yx == pytest.approx(1.0)


def test_one_run_has_no_interval_but_keeps_its_point():
    est = interval([[0.2, 0.4, 0.6, 0.9]], iqm_of)
    assert est.point == pytest.approx(0.5) and math.isnan(est.low) and math.isnan(est.high)
    assert est.as_dict() == {"point": pytest.approx(0.5), "low": None, "high": None}
    poi = probability_of_improvement([[1.0]], [[0.0], [2.0]])
    assert poi["suite"].point == 0.5 and math.isnan(poi["suite"].low)


@pytest.mark.parametrize("scores, message", [
    ([], "shape"),
    (np.zeros((0, 3)), "is empty"),
    (np.zeros((3, 0)), "is empty"),
    ([1.0, 2.0], r"\(runs, tasks\) array, got shape \(2,\)"),
    (np.zeros((2, 2, 2)), "got shape"),
    ([[0.5, float("nan")], [0.1, 0.2]], "NaN or infinite value.*run 0, task 1"),
    ([[0.5, 1.0], [float("inf"), 0.2]], "run 1, task 0"),
    ([["a", "b"]], "array of numbers"),
])
def test_bad_scores_are_refused_by_name(scores, message):
    with pytest.raises(ValueError, match=message):
        interval(scores)
    with pytest.raises(ValueError, match=message):
        performance_profile(scores, [0.5])
    with pytest.raises(ValueError, match=message.replace("scores", "x")):
        probability_of_improvement(scores, [[0.0]])


def test_bad_comparisons_and_settings_are_refused():
    with pytest.raises(ValueError, match="same tasks: x has 2 task.*y has 3"):
        probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="y holds 1 NaN"):
        probability_of_improvement(np.zeros((3, 2)), [[0.0, np.nan]])
    with pytest.raises(ValueError, match="reps must be an integer >= 1"):
        interval(np.zeros((3, 2)), reps=0)
    with pytest.raises(ValueError, match="confidence must be in"):
        aggregate(np.zeros((3, 2)), confidence=1.5)
    with pytest.raises(ValueError, match="taus must be"):
        performance_profile(np.zeros((3, 2)), [])
    with pytest.raises(ValueError, match="taus must be"):
        performance_profile(np.zeros((3, 2)), [0.1, float("nan")])
