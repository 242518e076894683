"""undulating_marl.tools.protocol: the evaluation protocol's records in marl-eval's layout."""

import json

import numpy as np
import pytest

from undulating_marl.tools.protocol import (
    ABSOLUTE,
    ENV,
    absolute_entry,
    best_step,
    check_layout,
    curves,
    eval_fields,
    merge,
    metric_name,
    run_layout,
    score_matrix,
    step_entry,
)


def _cells(success, score, ret=None):
    n = len(success)
    cell = {"success": np.array(success, bool), "score": list(score), "return": ret or [0.0] * n}
    return {"stochastic": cell, "deterministic": {**cell, "success": np.zeros(n, bool)}}


def _run(task, algo, seed, scores, steps=(100, 200)):
    entries = [step_entry(c, _cells([1, 0], [s, s])) for c, s in zip(steps, scores, strict=True)]
    return run_layout(task, algo, seed, entries, absolute_entry(_cells([1] * 4, [scores[-1]] * 4)))


def test_evaluation_fields_are_the_tables_fields_then_the_whole_pool_in_turn():
    from undulating_marl.envs.tasks import task_fields

    np.testing.assert_array_equal(eval_fields("gather", 40), task_fields("gather", "test", 40))
    pool = task_fields("gather", "test")
    many = eval_fields("gather", 400)  # 70 fields: each 5 or 6 times, spread in index order
    assert len(many) == 400 and set(many) == set(pool) and (np.diff(many) >= 0).all()
    counts = np.unique(many, return_counts=True)[1]
    assert counts.max() - counts.min() <= 1 and counts.sum() == 400
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="evaluation episodes must be an integer >= 1"):
            eval_fields("gather", bad)
    with pytest.raises(ValueError, match="paper task: it has no held-out test fields"):
        eval_fields("paper_gather", 10)
    with pytest.raises(ValueError, match="unknown task"):
        eval_fields("gather_fast", 10)


def test_a_step_holds_every_quantity_of_both_modes_per_episode():
    entry = step_entry(4608, _cells([1, 0, 1], [0.9, 0.1, 0.8], [1.0, 2.0, 3.0]))
    assert entry["step_count"] == 4608
    assert entry["success_stochastic"] == [1.0, 0.0, 1.0] and entry["success_deterministic"] == [0.0, 0.0, 0.0]
    assert entry["score_stochastic"] == [0.9, 0.1, 0.8] and entry["return_deterministic"] == [1.0, 2.0, 3.0]
    json.dumps(entry)  # plain numbers only
    no_refs = step_entry(1, _cells([1], [None]))
    assert "score_stochastic" not in no_refs and "success_stochastic" in no_refs
    with pytest.raises(ValueError, match="no metric 'time' in mode"):
        metric_name("time", "stochastic")


def test_the_best_step_has_the_highest_mean_stochastic_score_the_earliest_of_equals():
    steps = [step_entry(c, _cells([0, 0], s)) for c, s in ((1, [0.2, 0.4]), (2, [0.9, 0.1]), (3, [0.5, 0.5]),
                                                            (4, [0.0, 0.1]))]
    assert best_step(steps) == 1  # 0.5 at steps 2 and 3: the earlier
    steps[3]["score_stochastic"] = [0.6, 0.6]
    assert best_step(steps) == 3
    # the deterministic mode's own ranking, and success where no step has a score
    assert best_step(steps, "deterministic") == 1
    plain = [{k: v for k, v in s.items() if not k.startswith("score")} for s in steps]
    plain[2]["success_stochastic"] = [1.0, 1.0]
    assert best_step(plain) == 2
    with pytest.raises(ValueError, match="no evaluation step"):
        best_step([])


def test_runs_merge_into_marl_evals_layout_and_read_back_as_matrices():
    data = merge([_run("gather-v1", "IPPO", 0, [0.1, 0.3]), _run("gather-v1", "IPPO", 1, [0.2, 0.5]),
                  _run("gather-v1", "MAPPO", 0, [0.4, 0.6]), _run("gather-v1", "MAPPO", 1, [0.3, 0.7]),
                  _run("gather_lead-v1", "IPPO", 1, [0.0, 0.1]), _run("gather_lead-v1", "IPPO", 0, [0.0, 0.2]),
                  _run("gather_lead-v1", "MAPPO", 0, [0.1, 0.1]), _run("gather_lead-v1", "MAPPO", 1, [0.2, 0.2])])
    check_layout(data)
    run = data[ENV]["gather-v1"]["IPPO"]["seed_1"]
    assert list(run) == ["step_0", "step_1", ABSOLUTE] and run["step_1"]["step_count"] == 200
    m = score_matrix(data, "IPPO", ["gather-v1", "gather_lead-v1"], "score_stochastic")
    np.testing.assert_allclose(m, [[0.3, 0.2], [0.5, 0.1]])  # (runs in seed order, tasks)
    got = curves(data, "gather-v1", "MAPPO", "score_stochastic")
    assert len(got) == 2
    np.testing.assert_array_equal(got[0]["robot_steps"], [100, 200])
    np.testing.assert_allclose(got[1]["score_stochastic"], [0.3, 0.7])
    with pytest.raises(ValueError, match="seed_0 is given twice"):
        merge([_run("gather-v1", "IPPO", 0, [0.1, 0.3]), _run("gather-v1", "IPPO", 0, [0.1, 0.3])])
    with pytest.raises(ValueError, match="no absolute metric 'time_stochastic'"):
        score_matrix(data, "IPPO", ["gather-v1"], "time_stochastic")
    with pytest.raises(ValueError, match="no runs of 'QMIX'"):
        score_matrix(data, "QMIX", ["gather-v1"], "score_stochastic")


def test_what_marl_eval_cannot_aggregate_is_refused_by_name():
    base = [_run("gather-v1", "IPPO", 0, [0.1, 0.3]), _run("gather-v1", "MAPPO", 0, [0.1, 0.3])]
    with pytest.raises(ValueError, match="same runs everywhere"):
        check_layout(merge([*base, _run("gather-v1", "IPPO", 1, [0.1, 0.3])]))
    with pytest.raises(ValueError, match="same evaluation steps everywhere"):
        check_layout(merge([*base[:1], _run("gather-v1", "MAPPO", 0, [0.1, 0.2, 0.3], steps=(1, 2, 3))]))
    with pytest.raises(ValueError, match="same algorithms everywhere"):
        check_layout(merge([*base, _run("gather_lead-v1", "IPPO", 0, [0.1, 0.3])]))
    running = run_layout("gather-v1", "IPPO", 0, [step_entry(1, _cells([1], [0.5]))], None)
    with pytest.raises(ValueError, match="no 'absolute_metrics' last"):
        check_layout(running)
    with pytest.raises(ValueError, match="step counts must rise"):
        check_layout(_run("gather-v1", "IPPO", 0, [0.1, 0.3], steps=(200, 100)))
    with pytest.raises(ValueError, match="different numbers of runs"):
        score_matrix(merge([*base, _run("gather_lead-v1", "IPPO", 0, [0.1, 0.3]),
                            _run("gather_lead-v1", "IPPO", 1, [0.1, 0.3])]), "IPPO", ["gather-v1", "gather_lead-v1"],
                     "score_stochastic")
