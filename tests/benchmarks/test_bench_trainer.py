"""benchmarks/bench_trainer.py's bookkeeping: the ceiling runs the learner's work and the
report is written from the runs (the timings themselves are never asserted here)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_trainer  # noqa: E402


def test_the_report_is_the_median_of_the_runs_and_names_its_ratios(tmp_path, monkeypatch):
    rates = iter([100.0, 300.0, 1000.0, 120.0, 280.0, 900.0, 110.0, 260.0, 950.0])
    monkeypatch.setattr(bench_trainer, "_run", lambda cmd: next(rates))
    monkeypatch.setattr(bench_trainer, "ceiling", lambda task, steps: next(rates))
    assert bench_trainer.main(["--repeats", "3", "--out", str(tmp_path / "t")]) == 0
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["median"] == {"train_mappo_torchrl.py": 110.0, "train_fast.py --algo mappo": 280.0, "ceiling": 950.0}
    assert data["fast_over_torchrl"] == pytest.approx(280 / 110)
    md = (tmp_path / "t.md").read_text()
    assert "| train_fast.py --algo mappo | 280 | 0.29 |" in md and "cores" in md


def test_the_ceiling_does_the_learners_work():
    assert bench_trainer.ceiling("gather", 1000) > 0.0
