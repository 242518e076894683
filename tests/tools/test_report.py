"""The report's figures: titles that name what was run, traces summarised over every
episode, PDF beside PNG, and GIFs cropped to the team on the evaluated field."""

import math

import pytest

from undulating_marl.core.rewards import REWARD_TERMS
from undulating_marl.tools import report
from undulating_marl.tools.measures import MEASURES, EvalResult, summarise, trace_band, trace_bands


def _episode(seed, P, success=1.0):
    e = {k: 0.5 for k in MEASURES} | {f"term/{t}": 0.0 for t in REWARD_TERMS}
    e |= {"policy": "p", "seed": seed, "field": None, "steps": len(P), "success": success,
          "trace": {"P": list(P), "Q": [3.0] * len(P), "theta": [0.1] * len(P), "phase": [0] * len(P),
                    "waypoint": [0] * len(P)}}
    return e


def _result(meta=None, fields=None):
    eps = {"a": [_episode(1, [100.0, 50.0, 40.0, 30.0]), _episode(2, [0.0, 0.0]), _episode(3, [10.0, 10.0, 10.0])],
           "b": [_episode(1, [5.0] * 5), _episode(2, [7.0] * 5), _episode(3, [9.0] * 5, success=0.0)]}
    return EvalResult({"dt": 1.0}, (1, 2, 3), eps, {p: summarise(e) for p, e in eps.items()}, {"a": "a", "b": "b"},
                      fields, meta or {})


def test_trace_band_is_over_every_episode_and_says_how_ended_ones_count():
    traces = [[0.0, 0.0, 0.0], [10.0, 10.0], [20.0]]
    hold = trace_band(traces)  # an ended episode holds its last value
    assert hold["n"] == 3 and list(hold["step"]) == [1, 2, 3] and list(hold["running"]) == [3, 2, 1]
    assert list(hold["median"]) == [10.0, 10.0, 10.0]
    assert list(hold["low"]) == [5.0, 5.0, 5.0] and list(hold["high"]) == [15.0, 15.0, 15.0]
    drop = trace_band(traces, ended="drop")  # an ended episode leaves the band
    assert list(drop["median"]) == [10.0, 5.0, 0.0] and list(drop["high"]) == [15.0, 7.5, 0.0]
    nan = trace_band([[math.nan, 1.0], [math.nan, 3.0]])  # a step with no value is NaN, not a warning
    assert math.isnan(nan["median"][0]) and nan["median"][1] == 2.0
    with pytest.raises(ValueError, match="hold"):
        trace_band(traces, ended="last")


def test_traces_figure_draws_the_median_and_band_of_all_episodes_not_one_seed(tmp_path, monkeypatch):
    result = _result()
    bands = trace_bands(result, "P")
    assert list(bands["a"]["median"]) == [10.0, 10.0, 10.0, 10.0]  # episode 0 alone would be 100, 50, 40, 30
    figs = {}
    save = report._save
    monkeypatch.setattr(report, "_save", lambda fig, png, pdf: (figs.__setitem__(png, fig), save(fig, png, pdf)))
    report._plots(result, str(tmp_path))
    traces = figs[str(tmp_path / "traces.png")]
    p_axes = traces.axes[0]
    median_a = p_axes.lines[0]
    assert list(median_a.get_xdata()) == [1.0, 2.0, 3.0, 4.0] and list(median_a.get_ydata()) == [10.0] * 4
    band = p_axes.collections[0].get_paths()[0].vertices  # the interquartile band of policy a
    assert band[:, 1].min() == pytest.approx(5.0) and band[:, 1].max() == pytest.approx(55.0)  # 25th-75th of 100, 0, 10
    running = traces.axes[3].lines[0]  # the share of a's episodes still running
    assert list(running.get_ydata()) == pytest.approx([100.0, 100.0, 200 / 3, 100 / 3])
    assert "interquartile" in traces._suptitle.get_text() and "holds its last value" in traces._suptitle.get_text()


def test_every_figure_names_the_task_split_and_episodes():
    task = _result({"name": "gather_steep-v2", "kind": "task", "split": "test"}, fields=(1, 2, 3))
    assert report.figure_heading(task) == ("task gather_steep-v2, test split: 3 episodes per policy on pinned "
                                           "fields 1..3")
    scen = _result({"name": "paper_gather-v2", "kind": "task"})
    assert report.figure_heading(scen) == "task paper_gather-v2, the paper's field: 3 episodes per policy, seeds 1..3"
    assert report.figure_heading(_result(), "Evaluation: `mine`").startswith("Evaluation: mine: 3 episodes")


def test_figures_are_written_as_pdf_too_and_the_overwrite_check_knows_them(tmp_path, capsys):
    result = _result({"name": "gather", "kind": "task", "split": "test"}, fields=(1, 2, 3))
    out = tmp_path / "rep"
    paths = report.write_report(result, str(out), "t")
    for kind, name in (("measures_plot", "measures.png"), ("measures_pdf", "measures.pdf"),
                       ("traces_plot", "traces.png"), ("traces_pdf", "traces.pdf")):
        assert paths[kind] == str(out / name)
        assert (out / name).stat().st_size > 1000
    for name in ("measures.pdf", "traces.pdf"):
        data = (out / name).read_bytes()
        assert data.startswith(b"%PDF") and b"CreationDate" not in data  # the same run writes the same bytes
    assert str(out / "traces.pdf") in report.report_paths(str(out))
    (out / "results.md").unlink()
    with pytest.raises(ValueError, match="measures.pdf"):  # a PDF kept from before is not replaced
        report.write_report(result, str(out), "t")


def test_gif_is_cropped_to_the_team_on_the_evaluated_field(tmp_path, monkeypatch):
    from PIL import Image

    from undulating_marl.envs.tasks import task_fields, task_settings
    from undulating_marl.tools.evaluation import evaluate

    field = int(task_fields("gather_steep", "test", 1)[0])
    result = evaluate(task_settings("gather_steep", "test", max_cycles=5), ["random"], [field], fields=[field],
                      meta={"name": "gather_steep-v2", "kind": "task", "split": "test"})
    calls = []
    run = report.run_episode

    def spy(*args, **kw):
        calls.append(kw)
        return run(*args, **kw)

    monkeypatch.setattr(report, "run_episode", spy)
    path = report.write_gif(result, "random", field, str(tmp_path / "ep.gif"))
    assert [c.get("field") for c in calls] == [field, field]  # the GIF is the evaluated episode
    view = calls[1]["render_options"]["view"]
    pos = run(result.settings, "random", field, keep_positions=True, field=field)["positions"]  # every step
    assert (pos[..., 0] >= view[0]).all() and (pos[..., 0] <= view[1]).all()
    assert (pos[..., 1] >= view[2]).all() and (pos[..., 1] <= view[3]).all()
    assert view[1] - view[0] < 100.0  # a window about the team, not the whole 200 m map
    assert f"field {field}" in calls[1]["render_options"]["title"]
    with Image.open(path) as im:
        assert im.size[0] == 512 and im.size[1] > 512  # the legend strip
        assert im.n_frames == 4  # 6 frames (start + 5 steps): every second one and the last


def test_run_episode_draws_with_renderer_options_and_the_episode_is_the_same():
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.tools.measures import run_episode

    settings = task_settings("paper_gather", max_cycles=3)
    plain = run_episode(settings, "paper", 4)
    env_frames = run_episode(settings, "paper", 4, render=True)["frames"]
    framed = run_episode(settings, "paper", 4, render=True,
                         render_options={"view": (-30.0, 30.0, -30.0, 30.0), "legend": True, "size": 256})
    assert framed["trace"] == plain["trace"] and framed["return"] == plain["return"]
    assert len(framed["frames"]) == len(env_frames) == 4
    assert env_frames[0].shape == (512, 512, 3)  # the env's render(): unchanged
    assert framed["frames"][0].shape[1] == 256 and framed["frames"][0].shape[0] > 256
