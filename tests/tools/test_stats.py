"""One statistics module for every report (undulating_marl.tools.stats)."""

import math

import numpy as np
import pytest

from undulating_marl.tools.measures import summarise
from undulating_marl.tools.report import format_stat
from undulating_marl.tools.stats import bootstrap, iqm, mean_ci, wilson


def test_wilson_stays_in_the_unit_interval_and_is_not_empty_at_the_ends():
    for n in (1, 5, 20, 40):
        for k in range(n + 1):
            lo, hi = wilson(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
            assert hi - lo > 0.0
    lo, hi = wilson(18, 20)  # 0.90: a t-interval gave 0.90 +- 0.23, past 1
    assert hi < 1.0 and lo == pytest.approx(0.699, abs=1e-3)
    assert all(math.isnan(x) for x in wilson(0, 0))
    for bad in ((3, 2), (-1, 2), (True, 2)):
        with pytest.raises(ValueError, match="wilson"):
            wilson(*bad)


def test_bootstrap_needs_two_runs_and_stratifies():
    assert all(math.isnan(x) for x in bootstrap([0.97]))  # one run gave the degenerate [0.97, 0.97]
    lo, hi = bootstrap([0.0, 1.0, 0.5, 0.25])
    assert 0.0 <= lo < 0.4375 < hi <= 1.0
    lo2, hi2 = bootstrap([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])  # no spread within a task: none over tasks
    assert lo2 == hi2 == 0.5
    assert iqm([0, 1, 2, 3, 100, -100, 1.5, 2.5]) == pytest.approx(1.75)
    assert mean_ci([1.0, None, float("nan")])["n"] == 1


def test_evaluation_summaries_give_success_its_wilson_interval():
    eps = [{"success": s, **{k: 0.0 for k in ("time_to_formation_s", "mission_time_s", "mean_theta",
                                                "max_theta", "min_Q_m", "collision_steps", "topples",
                                                "final_formation_error_m", "cross_track_m", "return")}}
           for s in [1.0] * 9 + [0.0]]
    from undulating_marl.core.rewards import REWARD_TERMS

    for e in eps:
        e.update({f"term/{t}": 0.0 for t in REWARD_TERMS})
    s = summarise(eps)["success"]
    assert s["mean"] == pytest.approx(0.9) and (s["low"], s["high"]) == pytest.approx(wilson(9, 10))
    assert s["mean"] + s["ci95"] > 1.0  # what the t-interval said
    text = format_stat(s, "{:.2f}", 10)
    assert text == f"0.90 [{s['low']:.2f}, {s['high']:.2f}]" and "±" not in text
    assert np.isfinite(s["high"]) and s["high"] <= 1.0
