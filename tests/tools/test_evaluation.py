"""The evaluation script: fixed seeds, measures, intervals, the files it writes."""

import json
import math

import pytest

from undulating_marl.envs.tasks import task_settings
from undulating_marl.tools.evaluation import (
    EVAL_SEEDS,
    QUICK_SEEDS,
    evaluate,
    main,
    make_policy,
    mean_ci,
    run_episode,
)


def test_mean_ci_uses_the_t_interval_and_skips_missing():
    s = mean_ci([1.0, 2.0, 3.0, None])
    assert s["n"] == 3 and s["mean"] == 2.0
    assert s["ci95"] == pytest.approx(4.302653 * 1.0 / math.sqrt(3), rel=1e-5)
    assert mean_ci([None])["n"] == 0 and math.isnan(mean_ci([5.0])["ci95"])


def test_episode_measures_on_flat_ground():
    settings = task_settings("paper_gather", terrain="flat", max_cycles=300)
    ep = run_episode(settings, "paper_no_tilt", seed=EVAL_SEEDS[0])
    assert ep["success"] == 1.0 and ep["time_to_formation_s"] == ep["mission_time_s"] > 0
    assert ep["mean_theta"] == 0.0 and ep["topples"] == 0.0
    assert ep["final_formation_error_m"] <= 1.0
    assert ep["cross_track_m"] is None
    assert len(ep["trace"]["P"]) == ep["steps"]
    again = run_episode(settings, "paper_no_tilt", seed=EVAL_SEEDS[0])
    assert again["trace"] == ep["trace"]  # one seed, one episode


def test_mission_reports_cross_track():
    settings = task_settings("paper_mission", terrain="flat", max_cycles=120)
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
                 "measures.pdf", "traces.pdf", "episode_random_seed10000.gif", "episode_paper_no_tilt_seed10000.gif"):
        assert (out / name).exists(), name
    data = json.loads((out / "results.json").read_text())
    assert data["seeds"] == [10000, 10001]
    assert set(data["summary"]) == {"random", "paper_no_tilt"}
    assert "term/collision" in data["summary"]["random"]
    marl = json.loads((out / "marl_eval.json").read_text())
    # marl-eval's layout: runs are training runs (a fixed policy is one), episodes sit inside a run
    run = marl["undulating_marl"]["paper_gather-v2"]["random"]
    assert list(run) == ["seed_0"] and len(run["seed_0"]["absolute_metrics"]["success"]) == 2
    csv_head = (out / "episodes.csv").read_text().splitlines()[0].split(",")
    assert csv_head[:4] == ["policy", "seed", "field", "steps"]
    assert "[95% Wilson interval]" in (out / "results.md").read_text()
    assert "| paper_no_tilt |" in (out / "results.md").read_text()
    assert main(["--policies", "random", "--seeds", "1", "--out", str(out)]) == 2
    assert "already holds" in capsys.readouterr().err
    assert main(["--policies", "greedy", "--out", str(tmp_path / "y")]) == 2


def test_evaluate_is_independent_of_the_other_policies():
    settings = task_settings("paper_gather", max_cycles=30)
    a = evaluate(settings, ["paper"], [5])
    b = evaluate(settings, ["random", "paper"], [5])
    assert a.episodes["paper"][0]["trace"] == b.episodes["paper"][0]["trace"]


STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


def test_evaluation_runs_through_topples_and_counts_toppled_robots(tmp_path):
    # v0 crashed on the first topple ("action for agent(s) [...] whose episode has ended") and wrote nothing
    settings = task_settings("paper_gather", **STEEP, max_cycles=80)
    result = evaluate(settings, ["paper", "random"], [0, 1, 2])
    topples = [e["topples"] for eps in result.episodes.values() for e in eps]
    assert all(e["steps"] == 80 or e["success"] for eps in result.episodes.values() for e in eps)
    assert any(0 < t < 9 for t in topples), topples  # counts robots, not 0-or-all
    out = tmp_path / "ev"
    rc = main(["--policies", "paper", "--seeds", "0-1", "--out", str(out), "--no-gif",
               "--set", "terrain=procedural", "--set", 'terrain_params={"seed": 3, "steepness": 40.0}',
               "--set", "max_cycles=60"])
    assert rc == 0 and (out / "results.md").exists() and (out / "measures.png").exists()
    assert json.loads((out / "results.json").read_text())["seeds"] == [0, 1]


def test_evaluate_refuses_if_any_file_it_would_write_exists(tmp_path, capsys):
    out = tmp_path / "ev"
    out.mkdir()
    (out / "results.md").write_text("the user's notes")  # no results.json: v0 overwrote this
    rc = main(["--policies", "paper", "--seeds", "1", "--out", str(out), "--set", "max_cycles=5"])
    assert rc == 2 and "results.md" in capsys.readouterr().err
    assert (out / "results.md").read_text() == "the user's notes"
    (out / "results.md").unlink()
    (out / "episode_paper_seed10000.gif").write_text("a GIF the user kept")
    assert main(["--policies", "paper", "--seeds", "1", "--out", str(out), "--set", "max_cycles=5"]) == 2
    assert (out / "episode_paper_seed10000.gif").read_text() == "a GIF the user kept"
    # --no-gif does not write it, so it does not clash
    assert main(["--policies", "paper", "--seeds", "1", "--out", str(out), "--no-gif",
                 "--set", "max_cycles=5"]) == 0
    assert (out / "episode_paper_seed10000.gif").read_text() == "a GIF the user kept"


def test_an_unusable_out_fails_before_the_first_episode(tmp_path, capsys, monkeypatch):
    import undulating_marl.tools.evaluation as ev

    calls = []
    monkeypatch.setattr(ev, "run_episode", lambda *a, **k: calls.append(1))
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["--policies", "paper", "--seeds", "1", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main(["--policies", "paper", "--seeds", "1", "--out", str(f / "below")]) == 2
    assert "lies under the file" in capsys.readouterr().err
    assert calls == []


def _crafted_sb3_zip(tmp_path, marker):
    """The shipped PPO model with one more serialized entry in its ``data``: a pickled
    call that creates ``marker`` when SB3 loads the file."""
    import base64
    import os
    import pickle
    import zipfile

    from undulating_marl.tools.evaluation import SHIPPED_MODEL

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    src, dst = SHIPPED_MODEL, tmp_path / "crafted.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            blob = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(blob)
                data["payload"] = {":type:": "<class 'object'>",
                                   ":serialized:": base64.b64encode(pickle.dumps(Payload())).decode()}
                blob = json.dumps(data).encode()
            zout.writestr(item, blob)
    return dst


def test_a_model_file_is_not_loaded_for_a_command_that_fails_anyway(tmp_path, capsys):
    """Loading an SB3 .zip unpickles it; every argument and output is checked first."""
    marker = tmp_path / "payload_ran"
    model = _crafted_sb3_zip(tmp_path, marker)
    f = tmp_path / "a_file"
    f.write_text("x")
    for argv in (["--out", str(f)], ["--out", str(tmp_path / "o"), "--seeds", "nope"],
                 ["--out", str(tmp_path / "o"), "--set", "n_robots=-1"]):
        assert main(["--policies", "paper", "--model", str(model), *argv]) == 2
        assert not marker.exists(), argv
    assert not (tmp_path / "o").exists()
    # the file is a real threat: a command that goes ahead loads it, and the payload runs
    main(["--policies", "paper", "--model", str(model), "--seeds", "1", "--out", str(tmp_path / "o2"),
          "--no-gif", "--set", "max_cycles=2"])
    assert marker.exists()


def test_policies_get_unique_labels(tmp_path):
    from undulating_marl.tools.evaluation import policy_labels

    a = str(tmp_path / "run_a" / "final_model.zip")
    b = str(tmp_path / "run_b" / "final_model.zip")
    ck = str(tmp_path / "run_a" / "checkpoints" / "ppo_500_steps.zip")
    assert list(policy_labels(["paper", a, b, ck])) == ["paper", "run_a", "run_b", "run_a_ppo_500_steps"]
    assert policy_labels([f"mine={a}"]) == {"mine": a}
    with pytest.raises(ValueError, match="both be labelled 'run_a'"):
        policy_labels([a, a])
    with pytest.raises(ValueError, match="both be labelled 'paper'"):
        policy_labels(["paper", "paper=random"])


def test_two_models_of_one_name_are_two_rows(tmp_path):
    import shutil

    from undulating_marl.tools.evaluation import SHIPPED_MODEL

    pytest.importorskip("stable_baselines3")
    for run in ("run_a", "run_b"):
        (tmp_path / run).mkdir()
        shutil.copy(SHIPPED_MODEL, tmp_path / run / "final_model.zip")
    out = tmp_path / "ev"
    rc = main(["--policies", f"{tmp_path}/run_a/final_model.zip,{tmp_path}/run_b/final_model.zip",
               "--seeds", "1", "--out", str(out), "--set", "max_cycles=5"])
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    assert set(data["summary"]) == {"run_a", "run_b"}
    assert (out / "episode_run_a_seed10000.gif").exists() and (out / "episode_run_b_seed10000.gif").exists()
    marl = json.loads((out / "marl_eval.json").read_text())["undulating_marl"]["paper_gather-v2"]
    assert set(marl) == {"run_a", "run_b"}
    assert main(["--policies", f"{tmp_path}/run_a/final_model.zip,{tmp_path}/run_a/final_model.zip",
                 "--seeds", "1", "--out", str(tmp_path / "ev2")]) == 2


def test_evaluate_a_task_on_its_pinned_held_out_fields(tmp_path, capsys):
    """One command per question: the policies on the same pinned fields of a task's split,
    with the task, split, fields, overrides, version and command named in the report."""
    import csv

    from undulating_marl.envs.tasks import task_fields

    out = tmp_path / "task"
    rc = main(["--task", "gather_steep", "--split", "test", "--fields", "3", "--policies", "random,paper",
               "--no-gif", "--set", "max_cycles=4", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    want = [int(f) for f in task_fields("gather_steep", "test", 3)]
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert [int(r["field"]) for r in rows if r["policy"] == "random"] == want
    assert [int(r["field"]) for r in rows if r["policy"] == "paper"] == want  # the same fields for each
    assert [int(r["seed"]) for r in rows if r["policy"] == "paper"] == want
    md = (out / "results.md").read_text()
    assert md.startswith("# Evaluation: task `gather_steep-v2`, test split")
    for text in ("undulating_marl ", "`max_cycles=4`", "fields: 3", "command: `undulating-marl evaluate --task"):
        assert text in md, text
    data = json.loads((out / "results.json").read_text())
    assert data["fields"] == want and data["meta"]["split"] == "test"
    marl = json.loads((out / "marl_eval.json").read_text())["undulating_marl"]
    assert list(marl) == ["gather_steep-v2"]
    # explicit fields must lie in the task's range; flags that do not fit are refused
    pool = [int(f) for f in task_fields("gather_steep", "test")]
    outside = next(f for f in range(200) if f not in pool)
    for argv, message in ((["--fields", f"{outside}-{outside}"], "range on the test split"),
                          (["--task", "gather_steep-v7"], "at version 2"),
                          (["--fields", "0"], "give at least one field"),
                          (["--fields", "999"], "give at most that many"),
                          (["--fields", "0-1000000000"], "leaves task 'gather_steep'"),
                          (["--fields", "\u00b2"], "expected N, a-b"),
                          (["--fields", "5-2"], "runs backwards"), (["--fields", "x"], "expected N, a-b"),
                          (["--seeds", "3"], "the episodes are the fields"),
                          (["--scenario", "mission"], "not both")):
        assert main(["--task", "gather_steep", "--out", str(tmp_path / "no"), *argv]) == 2
        assert message in capsys.readouterr().err
    assert main(["--fields", "3", "--out", str(tmp_path / "no")]) == 2
    assert "--fields is for a suite task; paper_gather-v2 runs on the paper's one field" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def test_evaluate_does_not_write_through_a_symbolic_link(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    (out / "results.md").symlink_to(victim)
    assert main(["--policies", "random", "--seeds", "1", "--no-gif", "--set", "max_cycles=2", "--out", str(out),
                 "--overwrite"]) == 2
    assert "symbolic link" in capsys.readouterr().err and victim.read_text() == "mine"


def test_a_paper_task_takes_its_own_split_by_name(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["--task", "paper_gather", "--split", "paper", "--seeds", "0-0", "--policies", "paper", "--no-gif",
                 "--set", "max_cycles=5", "--out", str(out)]) == 0
    assert "task `paper_gather-v2`, the paper's field" in (out / "results.md").read_text()
    assert main(["--task", "gather", "--split", "paper", "--out", str(tmp_path / "no")]) == 2
    assert "runs on split(s) ['train', 'test', 'real'], not 'paper'" in capsys.readouterr().err


def test_a_task_evaluation_reports_the_normalised_score(tmp_path):
    from undulating_marl.envs.tasks import score_refs

    out = tmp_path / "score"
    assert main(["--task", "gather", "--fields", "2", "--policies", "random,paper_no_tilt", "--no-gif",
                 "--out", str(out)]) == 0
    table = (out / "results.md").read_text()
    assert "| policy | success | score |" in table and "- score: the task's normalised score, 0 at the random" in table
    data = json.loads((out / "results.json").read_text())
    ref = score_refs()["gather-v2"]["test"]
    for e in data["episodes"]["paper_no_tilt"]:
        want = (e["final_formation_error_m"] - ref["random"]) / (ref["scripted"] - ref["random"])
        assert e["score"] == pytest.approx(want)
    assert data["summary"]["paper_no_tilt"]["score"]["mean"] > 0.9 > data["summary"]["random"]["score"]["mean"]
    assert "score" in (out / "episodes.csv").read_text().splitlines()[0].split(",")
    # a paper task has no references: no score column
    paper = tmp_path / "paper"
    assert main(["--seeds", "0-0", "--policies", "paper", "--no-gif", "--set", "max_cycles=5", "--out", str(paper)]) == 0
    assert "| score |" not in (paper / "results.md").read_text()


def test_a_model_is_evaluated_deterministic_and_stochastic_reproducibly(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from undulating_marl.tools.evaluation import SHIPPED_MODEL

    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert main(["--policies", "paper", "--model", f"ppo={SHIPPED_MODEL}", "--stochastic", "--seeds", "0-1",
                     "--set", "max_cycles=20", "--no-gif", "--out", str(out)]) == 0
        runs.append(json.loads((out / "results.json").read_text()))
    a, b = runs
    assert set(a["summary"]) == {"paper", "ppo", "ppo_stochastic"}
    assert a["policies"]["ppo_stochastic"] == f"stochastic:{SHIPPED_MODEL}"
    assert a["episodes"]["ppo_stochastic"] == b["episodes"]["ppo_stochastic"]  # seeded: the same samples
    assert a["episodes"]["ppo_stochastic"] != a["episodes"]["ppo"]  # and not the deterministic action
    assert "a `_stochastic` row samples" in (tmp_path / "a" / "results.md").read_text()
    assert main(["--policies", "paper", "--stochastic", "--seeds", "0-0", "--out", str(tmp_path / "no")]) == 2
    assert "--stochastic samples the actions of SB3 models" in capsys.readouterr().err
