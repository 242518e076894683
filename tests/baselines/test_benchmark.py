"""baselines/benchmark.py checks every output path before any work and writes only
under ``--out``'s folder (and ``--runs`` for training runs)."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "baselines"))
import benchmark  # noqa: E402


def test_learned_outputs_go_beside_out_not_into_the_checkout(tmp_path):
    out = tmp_path / "tables" / "B.md"
    paths = benchmark.check_outputs(str(out), True, False, str(tmp_path / "runs"))
    assert set(paths) == {"table", "runs_json", "marl_eval_json", "curves_png", "curves_pdf"}
    for key in ("runs_json", "marl_eval_json", "curves_png", "curves_pdf"):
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
