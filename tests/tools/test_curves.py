"""tools.curves: both trainers' learning curves read onto one set of axes, and drawn."""

import numpy as np
import pytest

from undulating_marl.tools.curves import curve_band, plot_curves, read_curve

IPPO = ("timesteps,episodes,mean_return,mean_final_formation_error_m,success_rate,seconds\n"
        "576,9,-3.0,5.0,0.0,1.0\n1152,18,-1.0,3.0,0.5,2.0\n1728,18,2.0,1.0,1.0,3.0\n")
MAPPO = ("frames,mean_reward,episodes,success_rate,seconds,robot_steps,episode_return\n"
         "256,0.01,0,nan,1.0,2304,nan\n512,0.02,8,0.25,2.0,4608,4.5\n768,0.03,8,0.75,3.0,6912,6.5\n")
MAPPO_OLD = "frames,mean_reward,episodes,success_rate,seconds\n256,0.01,2,0.0,1.0\n512,0.02,8,0.5,2.0\n"


def test_both_trainers_files_read_onto_the_same_quantities(tmp_path):
    (tmp_path / "ippo.csv").write_text(IPPO)
    (tmp_path / "mappo.csv").write_text(MAPPO)
    (tmp_path / "old.csv").write_text(MAPPO_OLD)
    ippo = read_curve(tmp_path / "ippo.csv")
    np.testing.assert_array_equal(ippo["robot_steps"], [576, 1152, 1728])
    np.testing.assert_array_equal(ippo["episode_return"], [-3.0, -1.0, 2.0])
    np.testing.assert_array_equal(ippo["success_rate"], [0.0, 0.5, 1.0])
    mappo = read_curve(tmp_path / "mappo.csv")
    np.testing.assert_array_equal(mappo["robot_steps"], [2304, 4608, 6912])
    assert np.isnan(mappo["episode_return"][0]) and mappo["episode_return"][2] == 6.5
    old = read_curve(tmp_path / "old.csv", agents=9)
    np.testing.assert_array_equal(old["robot_steps"], [2304, 4608])
    assert np.isnan(old["episode_return"]).all()
    with pytest.raises(ValueError, match="no robot-step column"):
        read_curve(tmp_path / "old.csv")
    (tmp_path / "one.csv").write_text(IPPO.splitlines()[0] + "\n" + IPPO.splitlines()[1] + "\n")
    assert read_curve(tmp_path / "one.csv") is None


def test_the_band_is_the_median_and_range_over_runs_on_a_common_grid():
    x = np.array([0.0, 10.0, 20.0])
    runs = [{"robot_steps": x, "r": np.array([0.0, 1.0, 2.0])},
            {"robot_steps": x, "r": np.array([0.0, 3.0, 6.0])},
            {"robot_steps": np.array([0.0, 10.0, 15.0]), "r": np.array([0.0, 2.0, np.nan])}]
    b = curve_band(runs, "r", points=3)
    assert b["runs"] == 3
    np.testing.assert_allclose(b["x"], [0.0, 5.0, 10.0])  # up to where the shortest usable run ends
    np.testing.assert_allclose(b["median"], [0.0, 1.0, 2.0])
    np.testing.assert_allclose(b["low"], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(b["high"], [0.0, 1.5, 3.0])
    assert curve_band([{"robot_steps": x, "r": np.full(3, np.nan)}], "r")["runs"] == 0


def test_plot_writes_png_and_pdf_with_every_algorithm_on_one_axes(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    (tmp_path / "ippo.csv").write_text(IPPO)
    (tmp_path / "mappo.csv").write_text(MAPPO)
    import matplotlib.figure

    drawn = []
    real = matplotlib.figure.Figure.savefig

    def spy(self, *a, **k):
        drawn.append([[line.get_label() for line in ax.lines] for ax in self.axes])
        return real(self, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    groups = {"gather": {"IPPO": [read_curve(tmp_path / "ippo.csv")] * 2,
                         "MAPPO": [read_curve(tmp_path / "mappo.csv")]}}
    paths = plot_curves(groups, str(tmp_path / "curves.png"), "test")
    assert paths == [str(tmp_path / "curves.png"), str(tmp_path / "curves.pdf")]
    assert all((tmp_path / p).exists() for p in ("curves.png", "curves.pdf"))
    success_axes, return_axes = drawn[0]
    assert success_axes == return_axes == ["IPPO (2 runs)", "MAPPO (1 run)"]
    assert plot_curves({"gather": {}}, str(tmp_path / "none.png"), "empty") == []


def test_the_iqr_band_on_the_runs_own_evaluation_steps():
    x = np.array([0.0, 10.0, 20.0])
    runs = [{"robot_steps": x, "r": np.array([0.0, v, 2 * v])} for v in (1.0, 2.0, 3.0, 4.0, 5.0)]
    b = curve_band(runs, "r", band="iqr")
    np.testing.assert_array_equal(b["x"], x)  # the same steps in every run: no interpolation grid
    np.testing.assert_allclose(b["median"], [0.0, 3.0, 6.0])
    np.testing.assert_allclose(b["low"], [0.0, 2.0, 4.0])  # numpy's 25th percentile of 1..5
    np.testing.assert_allclose(b["high"], [0.0, 4.0, 8.0])
    wide = curve_band(runs, "r")
    np.testing.assert_allclose(wide["low"], [0.0, 1.0, 2.0])
    np.testing.assert_allclose(wide["high"], [0.0, 5.0, 10.0])
    with pytest.raises(ValueError, match="band must be one of"):
        curve_band(runs, "r", band="sd")


def test_plot_takes_the_quantities_to_draw(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib.figure

    drawn = []
    real = matplotlib.figure.Figure.savefig

    def spy(self, *a, **k):
        drawn.append([(ax.get_ylabel(), ax.get_ylim()) for ax in self.axes])
        return real(self, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    x = np.array([0.0, 1e6, 2e6])
    run = {"robot_steps": x, "success_stochastic": np.array([0.0, 0.5, 1.0]), "score_stochastic": np.array([0, .4, .9])}
    paths = plot_curves({"gather": {"IPPO": [run, run]}, "gather_lead": {"IPPO": [run]}}, str(tmp_path / "c.png"),
                        "eval", {"success_stochastic": "success", "score_stochastic": "score"}, band="iqr")
    assert paths and (tmp_path / "c.pdf").exists()
    labels = [label for label, _ in drawn[0]]
    assert labels == ["success", "success", "score", "score"]  # one row per quantity, a column per task
    assert drawn[0][0][1] == (-0.03, 1.03)  # a success row spans [0, 1]


def test_profiles_draw_one_line_per_label_dashed_for_the_deterministic_mode(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    import matplotlib.figure

    from undulating_marl.tools.aggregates import performance_profile
    from undulating_marl.tools.curves import plot_profiles

    drawn = []
    real = matplotlib.figure.Figure.savefig

    def spy(self, *a, **k):
        drawn.append([(line.get_label(), line.get_linestyle()) for line in self.axes[0].lines])
        return real(self, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", spy)
    taus = np.linspace(0, 1, 11)
    scores = np.array([[0.2, 0.9], [0.4, 0.7], [0.5, 0.1]])
    profiles = {"IPPO stochastic": performance_profile(scores, taus, reps=50),
                "IPPO deterministic": performance_profile(scores * 0.5, taus, reps=50)}
    paths = plot_profiles(profiles, str(tmp_path / "p.png"), "profiles")
    assert paths == [str(tmp_path / "p.png"), str(tmp_path / "p.pdf")] and (tmp_path / "p.pdf").exists()
    assert drawn[0] == [("IPPO stochastic", "-"), ("IPPO deterministic", "--")]
    assert plot_profiles({}, str(tmp_path / "none.png"), "empty") == []
