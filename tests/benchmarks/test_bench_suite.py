"""The benchmark suite's bookkeeping (``benchmarks/bench_suite.py``): a partial run writes
its own report and never replaces the whole suite's. The timings themselves are the
suite's business, never asserted here."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_suite  # noqa: E402


def _fake_controller(repeats):
    return {f"{v}@{b}": {"median": 1000.0 * (i + 1), "min": 1.0, "max": 2.0}
            for i, v in enumerate(bench_suite.CONTROLLER_ROWS) for b in (1, 64, 1024)}


def test_a_partial_run_writes_its_own_report_and_leaves_the_suites_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_suite, "HERE", str(tmp_path))
    monkeypatch.setattr(bench_suite, "section_controller", _fake_controller)
    whole = tmp_path / "RESULTS.md"
    whole.write_text("# the whole suite\n")
    (tmp_path / "results").mkdir()
    suite_json = tmp_path / "results" / "suite.json"
    suite_json.write_text("{}")
    assert bench_suite.main(["--only", "controller", "--quick"]) == 0
    assert whole.read_text() == "# the whole suite\n" and suite_json.read_text() == "{}"
    part = (tmp_path / "results" / "controller.md").read_text()
    assert "| safe | 4,000 | 4,000 | 4,000 |" in part and "bench_suite.py --quick --only controller`" in part
    assert (tmp_path / "results" / "controller.json").exists()
    # --out names the file; sections are named in the suite's order
    out = tmp_path / "mine.md"
    assert bench_suite.main(["--only", "controller", "--out", str(out)]) == 0
    assert out.exists() and (tmp_path / "mine.json").exists() and whole.read_text() == "# the whole suite\n"
    assert bench_suite.main(["--only", "nonsense"]) == 2
