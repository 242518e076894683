"""The evaluation script: fixed seeds, measures, intervals, the files it writes."""

import json
import math

import pytest

from undulating_marl.evaluation import (
    EVAL_SEEDS,
    QUICK_SEEDS,
    evaluate,
    main,
    make_policy,
    mean_ci,
    run_episode,
)
from undulating_marl.scenarios import scenario_settings


def test_mean_ci_uses_the_t_interval_and_skips_missing():
    s = mean_ci([1.0, 2.0, 3.0, None])
    assert s["n"] == 3 and s["mean"] == 2.0
    assert s["ci95"] == pytest.approx(4.302653 * 1.0 / math.sqrt(3), rel=1e-5)
    assert mean_ci([None])["n"] == 0 and math.isnan(mean_ci([5.0])["ci95"])


def test_episode_measures_on_flat_ground():
    settings = scenario_settings("gathering", terrain="flat", max_cycles=300)
    ep = run_episode(settings, "paper_no_tilt", seed=EVAL_SEEDS[0])
    assert ep["success"] == 1.0 and ep["time_to_formation_s"] == ep["mission_time_s"] > 0
    assert ep["mean_theta"] == 0.0 and ep["topples"] == 0.0
    assert ep["final_formation_error_m"] <= 1.0
    assert ep["cross_track_m"] is None
    assert len(ep["trace"]["P"]) == ep["steps"]
    again = run_episode(settings, "paper_no_tilt", seed=EVAL_SEEDS[0])
    assert again["trace"] == ep["trace"]  # one seed, one episode


def test_mission_reports_cross_track():
    settings = scenario_settings("mission", terrain="flat", max_cycles=120)
    ep = run_episode(settings, "paper_no_tilt", seed=1)
    assert ep["cross_track_m"] is not None and ep["cross_track_m"] >= 0


def test_policies_by_name_and_errors():
    import undulating_marl as um

    env = um.parallel_env()
    for name in ("random", "paper", "paper_no_tilt", "lookahead"):
        assert callable(make_policy(name, env))
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("greedy", env)
    with pytest.raises(ValueError, match="no model file"):
        make_policy("missing.zip", env)
    assert len(QUICK_SEEDS) == 10 and len(EVAL_SEEDS) == 100 and set(QUICK_SEEDS) <= set(EVAL_SEEDS)


def test_evaluate_writes_every_output_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["--policies", "random,paper_no_tilt", "--seeds", "2", "--out", str(out),
               "--set", "max_cycles=40"])
    assert rc == 0
    for name in ("results.md", "results.json", "episodes.csv", "marl_eval.json", "measures.png", "traces.png",
                 "episode_random_seed10000.gif", "episode_paper_no_tilt_seed10000.gif"):
        assert (out / name).exists(), name
    data = json.loads((out / "results.json").read_text())
    assert data["seeds"] == [10000, 10001]
    assert set(data["summary"]) == {"random", "paper_no_tilt"}
    assert "term/collision" in data["summary"]["random"]
    marl = json.loads((out / "marl_eval.json").read_text())
    assert "absolute_metrics" in marl["undulating_marl"]["gathering"]["random"]["seed_10000"]
    assert "| paper_no_tilt |" in (out / "results.md").read_text()
    assert main(["--policies", "random", "--seeds", "1", "--out", str(out)]) == 2
    assert "already holds" in capsys.readouterr().err
    assert main(["--policies", "greedy", "--out", str(tmp_path / "y")]) == 2


def test_evaluate_is_independent_of_the_other_policies():
    settings = scenario_settings("gathering", max_cycles=30)
    a = evaluate(settings, ["paper"], [5])
    b = evaluate(settings, ["random", "paper"], [5])
    assert a.episodes["paper"][0]["trace"] == b.episodes["paper"][0]["trace"]
