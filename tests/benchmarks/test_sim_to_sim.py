"""benchmarks/sim_to_sim.py: a finished cell's best policy meets its test fields on both
robots, the results resume by key, and the table pairs the two robots by seed."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "baselines"))

import sim_to_sim  # noqa: E402


def test_a_finished_cell_is_played_on_both_robots_and_resumes(tmp_path, monkeypatch):
    import train_fast

    runs = tmp_path / "runs" / "gather" / "ippo_seed0"
    argv = ["--task", "gather", "--algo", "ippo", "--num-envs", "8", "--steps", "16", "--minibatch", "32",
            "--epochs", "1", "--threads", "1", "--robot-steps", "1152", "--eval-every", "1152", "--eval-episodes", "2",
            "--out", str(runs)]
    assert train_fast.main(argv) == 0
    (tmp_path / "runs" / "gather" / "mappo_seed0").mkdir()  # an unfinished cell: skipped
    monkeypatch.setattr(sim_to_sim, "SCRIPTED", ())
    out = tmp_path / "s2s"
    assert sim_to_sim.main(["--runs", str(tmp_path / "runs"), "--out", str(out), "--modes", "deterministic"]) == 0
    data = json.loads((tmp_path / "s2s.json").read_text())
    assert sorted(data) == ["cell/gather-v2/ippo/kinematic/0/dynamic/deterministic",
                            "cell/gather-v2/ippo/kinematic/0/kinematic/deterministic"]
    assert all(r["episodes"] == 40 and 0.0 <= r["success"] <= 1.0 for r in data.values())
    md = (tmp_path / "s2s.md").read_text()
    assert "| `gather-v2` | IPPO | kinematic | deterministic | 1 |" in md
    # keys written before the trained robot was part of them are read as kinematic cells
    old = {k.replace("/kinematic/0/", "/0/", 1): v for k, v in data.items()}
    (tmp_path / "s2s.json").write_text(json.dumps(old))
    # resumed: nothing is evaluated again
    monkeypatch.setattr(sim_to_sim, "evaluate", lambda *a: pytest.fail("evaluated again"))
    assert sim_to_sim.main(["--runs", str(tmp_path / "runs"), "--out", str(out), "--modes", "deterministic"]) == 0


def test_the_table_pairs_the_robots_by_seed():
    r = {f"cell/t-v1/mappo/dynamic/{s}/{robot}/stochastic": {"success": succ, "score": succ}
         for s, (a, b) in enumerate([(1.0, 0.5), (1.0, 0.7)]) for robot, succ in (("kinematic", a), ("dynamic", b))}
    md = sim_to_sim.table(r)
    row = next(line for line in md.splitlines() if line.startswith("| `t-v1`"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "dynamic" and cells[4] == "2" and cells[5].startswith("1.00") and cells[6].startswith("0.60")
    assert cells[7].startswith("-0.40")
    with pytest.raises(SystemExit, match="--modes"):
        sim_to_sim.main(["--modes", "greedy"])
