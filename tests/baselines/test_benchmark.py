"""baselines/benchmark.py checks every output path and argument before any work, writes
only under ``--out``'s folder (and ``--runs`` for training runs), and runs the evaluation
protocol end to end (a smoke run at a tiny budget), resumable by cell."""

import json
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
import benchmark  # noqa: E402


def test_learned_outputs_go_beside_out_not_into_the_checkout(tmp_path):
    out = tmp_path / "tables" / "B.md"
    paths = benchmark.check_outputs(str(out), True, False, str(tmp_path / "runs"))
    assert set(paths) == {"table", "runs_json", "marl_eval_json", "aggregates_json", "curves_png", "curves_pdf",
                          "curves_det_png", "curves_det_pdf", "profile_png", "profile_pdf"}
    for key in set(paths) - {"table"}:
        assert os.path.dirname(paths[key]) == str(tmp_path / "tables" / "results")
    assert not (tmp_path / "tables").exists()  # nothing is made by the check
    default = benchmark.check_outputs(os.path.join(ROOT, "benchmarks", "BASELINES.md"), True, True,
                                      str(tmp_path / "runs"))
    assert os.path.dirname(default["runs_json"]) == os.path.join(ROOT, "benchmarks", "results")


def test_existing_outputs_need_overwrite(tmp_path):
    out = tmp_path / "B.md"
    out.write_text("mine")
    with pytest.raises(ValueError, match="pass --overwrite"):
        benchmark.check_outputs(str(out), False, False, str(tmp_path / "runs"))
    benchmark.check_outputs(str(out), False, True, str(tmp_path / "runs"))
    out.unlink()
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "baselines_runs.json").write_text("{}")
    benchmark.check_outputs(str(out), False, False, str(tmp_path / "runs"))  # without --learned: not written
    with pytest.raises(ValueError, match="baselines_runs.json exists"):
        benchmark.check_outputs(str(out), True, False, str(tmp_path / "runs"))


@pytest.mark.parametrize("case", ["out_under_file", "out_is_folder", "runs_under_file"])
def test_bad_output_paths_fail_at_once(tmp_path, capsys, case):
    f = tmp_path / "file"
    f.write_text("x")
    argv = {"out_under_file": ["--out", str(f / "B.md")],
            "out_is_folder": ["--out", str(tmp_path)],
            "runs_under_file": ["--out", str(tmp_path / "B.md"), "--learned", "gather", "--runs", str(f / "r")]}[case]
    with pytest.raises(SystemExit) as exc:
        benchmark.main([*argv, "--tasks", "gather", "--fields", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert ("lies under the file" in err) or ("is a folder" in err), err
    assert not (tmp_path / "B.md").exists()


def test_the_budget_reported_is_what_each_run_trained(tmp_path):
    """A run of 999,360 steps in 170 s was reported as the defaults' 3,000,000 (capped at 600 s)."""
    import json

    models = []
    for k, (steps, secs, stopped) in enumerate(((999_360, 170.0, "time_budget"), (3_000_000, 420.0, "completed"))):
        run = tmp_path / f"ippo_seed{k}"
        run.mkdir()
        (run / "timing.json").write_text(json.dumps({"timesteps": steps, "seconds": secs, "stopped": stopped}))
        models.append(str(run / "final_model.zip"))
    models.append(str(tmp_path / "no_timing" / "final_model.zip"))
    budgets = benchmark.run_budgets(models)
    assert [b["timesteps"] for b in budgets] == [999_360, 3_000_000, None]
    text = benchmark.budget_text(budgets[:2], 3_000_000)
    assert "999,360-3,000,000 robot-steps" in text and "1 of 2 run(s) stopped early" in text
    assert "unknown" in benchmark.budget_text(budgets[2:], 3_000_000)


def test_the_protocol_budget_is_whole_intervals_of_whole_batches():
    # 30 M robot-steps, 20 evaluations: 9 agents x 256 envs x 32 steps = 73,728 per batch, 21 batches apart
    assert benchmark.protocol_budget(30_000_000, 20, 73_728) == (21 * 73_728, 20 * 21 * 73_728)
    assert benchmark.protocol_budget(30_000_000, 20, 81_920) == (19 * 81_920, 20 * 19 * 81_920)  # 10 agents
    every, total = benchmark.protocol_budget(20_000, 2, 1152)
    assert (every, total) == (9 * 1152, 18 * 1152) and total >= 20_000 and total % every == 0
    assert benchmark.protocol_budget(100, 5, 1152) == (1152, 5 * 1152)  # at least a batch between evaluations


TRAIN = "--num-envs 8 --steps 16 --minibatch 32 --epochs 1 --threads 1 --env '{\"max_cycles\": 20}'"


def _smoke(tmp_path, *extra):
    return ["--tasks", "gather,gather_lead", "--learned", "all", "--policies", "paper", "--fields", "2",
            "--robot-steps", "10000", "--seeds", "2", "--evals", "2", "--eval-episodes", "2", "--reps", "200",
            "--train-args", TRAIN, "--out", str(tmp_path / "B.md"), "--runs", str(tmp_path / "runs"), *extra]


@pytest.fixture
def few_crops(monkeypatch):
    """Two real crops instead of 56: the same code path, seconds instead of a minute."""
    real = benchmark._fields

    def fields(split, task, count):
        return real(split, task, count)[:2] if split == "real" else real(split, task, count)

    monkeypatch.setattr(benchmark, "_fields", fields)


def test_the_protocol_end_to_end_and_a_killed_cell_resumed(tmp_path, monkeypatch, few_crops, capsys):
    pytest.importorskip("torch")
    import train_fast

    real_record = train_fast.Evaluator.record

    def killed(self, actor, step_count):  # the third cell dies at its last evaluation
        if (self.args.task, self.args.algo, self.args.seed) == ("gather", "mappo", 0) and step_count > 5760:
            raise KeyboardInterrupt
        return real_record(self, actor, step_count)

    monkeypatch.setattr(train_fast.Evaluator, "record", killed)
    with pytest.raises(KeyboardInterrupt):
        benchmark.main(_smoke(tmp_path))
    assert not (tmp_path / "B.md").exists() and not (tmp_path / "results").exists()  # nothing half-written
    runs = tmp_path / "runs"
    done = {p: (p / "timing.json").stat().st_mtime_ns for p in (runs / "gather" / "ippo_seed0", runs / "gather" /
                                                                    "ippo_seed1")}
    assert json.loads((runs / "gather" / "mappo_seed0" / "timing.json").read_text())["stopped"] == "running"
    monkeypatch.setattr(train_fast.Evaluator, "record", real_record)
    capsys.readouterr()
    assert benchmark.main(_smoke(tmp_path, "--reuse")) == 0
    log = capsys.readouterr().out
    assert "gather ippo seed 0: kept" in log and "gather mappo seed 0: resuming" in log
    assert "gather_lead mappo seed 1: training" in log
    assert {p: (p / "timing.json").stat().st_mtime_ns for p in done} == done  # finished cells untouched
    resumed = json.loads((runs / "gather" / "mappo_seed0" / "timing.json").read_text())
    assert resumed["stopped"] == "completed" and resumed["eval"]["step_counts"] == [5760, 11520]
    curve = (runs / "gather" / "mappo_seed0" / "learning_curve.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in curve[1:]] == [1152 * k for k in range(1, 11)]  # each batch once

    from undulating_marl.tools.protocol import ABSOLUTE, check_layout

    results = tmp_path / "results"
    data = json.loads((results / "marl_eval_baselines.json").read_text())
    check_layout(data)
    assert set(data["undulating_marl"]) == {"gather-v2", "gather_lead-v2"}
    for algos in data["undulating_marl"].values():
        assert set(algos) == {"IPPO", "MAPPO"}
        for runs_of_algo in algos.values():
            assert set(runs_of_algo) == {"seed_0", "seed_1"}
            for record in runs_of_algo.values():
                assert list(record) == ["step_0", "step_1", ABSOLUTE]
                assert all(len(v) == 20 for v in record[ABSOLUTE].values())  # 10 x the 2 episodes
    lead = data["undulating_marl"]["gather_lead-v2"]["IPPO"]["seed_0"]
    assert [lead[k]["step_count"] for k in ("step_0", "step_1")] == [5120, 10240]  # 10 agents: batches of 1,280

    agg = json.loads((results / "aggregates.json").read_text())
    for mode in ("stochastic", "deterministic"):
        by = agg["modes"][mode]
        for q in ("score", "success"):
            for algo in ("IPPO", "MAPPO"):
                for est in by[q][algo].values():
                    assert est["low"] <= est["point"] <= est["high"]
        poi = by["mappo_over_ippo"]
        assert set(poi["per_task"]) == {"gather-v2", "gather_lead-v2"}
        assert poi["suite"]["point"] == pytest.approx(np.mean([e["point"] for e in poi["per_task"].values()]))
        assert len(by["profile"]["IPPO"]["fraction"]) == len(benchmark.TAUS)
    per_run = json.loads((results / "baselines_runs.json").read_text())
    assert per_run["protocol"]["evals"] == 2 and per_run["protocol"]["name"] == "full"
    ippo = per_run["runs"]["gather"]["ippo"]
    assert ippo["test"] == ippo["test_stochastic"] and len(ippo["test"]) == 2  # the headline: stochastic
    assert {"success_rate", "score"} <= set(ippo["test"][0]) and len(ippo["real_deterministic"]) == 2
    for name in ("learning_curves", "learning_curves_deterministic", "performance_profiles"):
        assert (results / f"{name}.png").exists() and (results / f"{name}.pdf").exists()
    table = (tmp_path / "B.md").read_text()
    assert "## Learned baselines at a glance" in table and "P(MAPPO > IPPO)" in table
    assert "| MAPPO | deterministic | test, absolute | 20 |" in table and "real, best policy | 2 |" in table
    assert "10,000 robot-steps x 2 seeds per cell, 2 evaluations of 2 episodes (the full preset, with" in table

    # the same protocol again: every cell kept, the same records
    assert benchmark.main(_smoke(tmp_path, "--reuse", "--overwrite")) == 0
    assert json.loads((results / "marl_eval_baselines.json").read_text()) == data
    # another protocol on the same runs is refused before any work
    with pytest.raises(SystemExit) as exc:
        benchmark.main(_smoke(tmp_path, "--reuse", "--overwrite", "--eval-episodes", "3"))
    assert exc.value.code == 2
    assert "was trained with eval_episodes=2, the protocol asks 3" in capsys.readouterr().err


def test_cells_only_trains_the_cells_and_a_later_run_keeps_them(tmp_path, monkeypatch, few_crops, capsys):
    """The protocol over several sittings: --cells-only trains (and on a second call keeps)
    the learned cells and writes no table; the run that writes the table keeps them."""
    pytest.importorskip("torch")
    one = ["--tasks", "gather", "--algos", "ippo", "--seeds", "1"]
    argv = _smoke(tmp_path, *one, "--cells-only", "--reuse")
    assert benchmark.main(argv) == 0
    assert "gather ippo seed 0: training" in capsys.readouterr().out
    assert not (tmp_path / "B.md").exists() and not (tmp_path / "results").exists()
    cell = tmp_path / "runs" / "gather" / "ippo_seed0"
    stamp = (cell / "timing.json").stat().st_mtime_ns
    assert benchmark.main(argv) == 0
    assert "1 of 1 cells done" in capsys.readouterr().out
    assert benchmark.main(_smoke(tmp_path, *one, "--reuse")) == 0
    assert "gather ippo seed 0: kept" in capsys.readouterr().out
    assert (cell / "timing.json").stat().st_mtime_ns == stamp and (tmp_path / "B.md").exists()
    with pytest.raises(SystemExit):
        benchmark.main(["--cells-only", "--out", str(tmp_path / "C.md")])
    assert "--cells-only trains the --learned cells" in capsys.readouterr().err
    # a cell of another version of its task is refused, not kept
    timing = json.loads((cell / "timing.json").read_text())
    assert timing["task_id"] == "gather-v2"
    (cell / "timing.json").write_text(json.dumps({**timing, "task_id": "gather-v1"}))
    with pytest.raises(SystemExit):
        benchmark.main(argv)
    assert "was trained on gather-v1, the suite's task is gather-v2" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--evals", "0"], "--evals must be >= 1, got 0"),
    (["--eval-episodes", "-1"], "--eval-episodes must be >= 1"),
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--robot-steps", "0"], "--robot-steps must be >= 1"),
    (["--reps", "0"], "--reps must be >= 1"),
    (["--algos", "qmix"], "--algos must name ippo and/or mappo"),
    (["--learned", "gather_fast"], "unknown --learned task"),
    (["--learned", "gather_lead", "--tasks", "gather"], "are not in --tasks"),
    (["--train-args", "--seed 3"], "--train-args must not set ['--seed']"),
    (["--train-args", "--num-envs 0"], "--num-envs must be >= 1"),
])
def test_bad_protocol_arguments_fail_before_any_work(tmp_path, capsys, argv, message):
    base = ["--tasks", "gather", "--learned", "gather", "--out", str(tmp_path / "B.md"), "--runs", str(tmp_path / "r")]
    with pytest.raises(SystemExit) as exc:
        benchmark.main([*base, *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "B.md").exists() and not (tmp_path / "r").exists()
