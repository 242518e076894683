"""A reward term written in user code (``@reward_term`` outside the package) reaches every
entry point once ``reward_weights`` names it, and nothing else changes."""

import json
import os
import subprocess
import sys
import textwrap

import numba
import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import rewards
from undulating_marl.core.rewards import REWARD_TERMS, RewardWeights, reward_term

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture
def speed(monkeypatch):
    """The tutorial's term, registered on a copy of the registry (undone after the test)."""
    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(rewards.TERM_FUNCTIONS))

    @reward_term("speed")
    def _speed(x):
        return np.linalg.norm(x.pos_after - x.pos_before, axis=-1)  # metres driven this step

    return "speed"


def _step(env, seed=0, steps=3):
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(1)
    for _ in range(steps):
        obs, rew, term, trunc, infos = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    return rew, infos


def test_a_user_term_is_computed_weighted_and_reported_after_the_builtin_ones(speed):
    plain = um.parallel_env(max_cycles=20)
    env = um.parallel_env(max_cycles=20, reward_weights={"speed": -0.5})
    assert plain.reward_terms == REWARD_TERMS
    assert env.reward_terms == (*REWARD_TERMS, "speed")
    r0, i0 = _step(plain)
    r1, i1 = _step(env)
    for a in r1:
        moved = i1[a]["reward_terms"]["speed"]
        assert moved > 0.0 and "speed" not in i0[a]["reward_terms"]
        assert {k: v for k, v in i1[a]["reward_terms"].items() if k != "speed"} == i0[a]["reward_terms"]
        assert r1[a] == pytest.approx(r0[a] - 0.5 * moved, abs=1e-5)
    from undulating_marl.tools.checks import run_checks

    report = run_checks(lambda **kw: um.parallel_env(**{"reward_weights": {"speed": -0.5}, **kw}),
                        checks=["reward_terms"], steps=100)
    assert report.ok, report


def test_the_batched_entry_points_carry_the_user_term(speed):
    from undulating_marl.envs.vector import FormationVecEnv

    vec = FormationVecEnv(4, reward_weights={"speed": 0.0}, max_cycles=10)
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.full((4, 10, 2), 0.5, np.float32))
    assert info["terms"]["speed"].shape == (4, 10) and (info["terms"]["speed"][:, 1:] > 0).all()
    import gymnasium

    g = gymnasium.make(um.ENV_ID, reward_weights={"speed": 0.0}, max_cycles=10)
    g.reset(seed=0)
    assert list(g.step(g.action_space.sample())[4]["reward_terms"])[-1] == "speed"
    pytest.importorskip("stable_baselines3")
    from undulating_marl.envs.sb3 import SB3VecEnv

    sb = SB3VecEnv(2, reward_weights={"speed": -0.1}, max_cycles=10)
    sb.reset()
    sb.step_async(np.full((sb.num_envs, 2), 0.5, np.float32))
    *_, infos = sb.step_wait()
    assert list(infos[0]["terms"])[-1] == "speed" and infos[0]["terms"]["speed"] > 0


def test_the_torchrl_env_has_an_info_key_for_the_user_term(speed):
    pytest.importorskip("torchrl")
    from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv

    env = FormationTorchRLEnv(num_envs=2, seed=0, reward_weights={"speed": -0.1}, max_cycles=10)
    td = env.rollout(2)
    assert ("next", "robots", "info", "speed") in td.keys(True)
    assert td["next", "robots", "info", "speed"].shape == (2, 2, 9)  # steps, envs, the nine followers


def test_weights_roundtrip_through_a_saved_config(speed):
    w = RewardWeights.from_any({"speed": -0.1, "tilt": -1.0})
    assert w.as_dict()["speed"] == -0.1 and w.names[-1] == "speed" and w.tilt == -1.0
    import dataclasses

    saved = json.loads(json.dumps(dataclasses.asdict(w)))
    assert RewardWeights.from_any(saved) == w
    assert RewardWeights.from_any(w.as_dict()) == w


@pytest.mark.parametrize("weights, message", [
    ({"sped": -0.1}, r"unknown reward term 'sped'.*reward_term\('sped'\)"),
    ({"speed": float("nan")}, "speed"),
    ({"speed": "fast"}, "speed"),
])
def test_a_bad_user_weight_is_refused_by_name(speed, weights, message):
    with pytest.raises(ValueError, match=message):
        um.parallel_env(reward_weights=weights)


def test_bad_registrations_are_refused(speed):
    with pytest.raises(ValueError, match="built-in"):
        reward_term("tilt")
    with pytest.raises(ValueError, match="identifier"):
        reward_term("my term")
    with pytest.raises(ValueError, match="function"):
        reward_term("thing")(3.0)
    for name in ("extra", "names", "as_dict", "_private"):
        with pytest.raises(ValueError, match="cannot name a reward term"):
            reward_term(name)


@pytest.mark.parametrize("body, message", [
    ("return np.zeros((x.theta.shape[0], 3, 3))", r"'bad' returned shape \(1, 3, 3\)"),
    ("return np.zeros(x.theta.shape[1])", r"'bad' returned shape \(10,\)"),  # never spread over the robots
    ("return x.theta * np.nan", "'bad' returned a NaN"),
    ("return np.full(x.theta.shape, 1e39)", "'bad' returned 1e\\+39, beyond float32's range"),
    ("return 'fast'", "'bad' must return numbers"),
    ("return '2'", "'bad' must return numbers"),
    ("return x.theta * 1j", "'bad' must return numbers"),
    ("return None", "'bad' must return numbers"),
    ("return [[1.0, 2.0], [3.0]]", "'bad' must return numbers"),
    ("x.pos_after[...] += 50.0\n    return x.theta", "'bad' wrote into its inputs, which are read-only"),
])
def test_a_user_term_that_returns_a_bad_value_fails_naming_it(monkeypatch, body, message):
    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(rewards.TERM_FUNCTIONS))
    ns = {"np": np}
    exec(f"def bad(x):\n    {body}\n", ns)
    reward_term("bad")(ns["bad"])
    env = um.parallel_env(reward_weights={"bad": 1.0}, max_cycles=5)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step({a: np.zeros(2, np.float32) for a in env.agents})


def test_a_term_may_return_one_value_per_environment_or_everywhere(monkeypatch):
    from undulating_marl.envs.vector import FormationVecEnv

    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(rewards.TERM_FUNCTIONS))
    reward_term("env_index")(lambda x: np.arange(x.theta.shape[0], dtype=float)[:, None])
    reward_term("one")(lambda x: 1)
    reward_term("flag")(lambda x: x.theta > 10.0)  # bools count as numbers
    vec = FormationVecEnv(10, reward_weights={"env_index": 0.0, "one": 0.0, "flag": 0.0}, max_cycles=5)
    vec.reset(seed=0)
    info = vec.step(np.zeros((10, 10, 2), np.float32))[4]
    np.testing.assert_array_equal(info["terms"]["env_index"], np.repeat(np.arange(10.0)[:, None], 10, axis=1))
    assert (info["terms"]["one"] == 1.0).all() and (info["terms"]["flag"] == 0.0).all()


def test_a_wrapped_env_given_to_a_batched_entry_point_says_how_to_register_a_term():
    from undulating_marl.envs.vector import FormationVecEnv
    from undulating_marl.envs.wrappers import ReweightTerms

    wrapped = ReweightTerms(um.parallel_env(), {"tilt": -1.0})
    with pytest.raises(ValueError, match=r"FormationVecEnv .*ReweightTerms.*@undulating_marl.core.rewards.reward_term"):
        FormationVecEnv(wrapped)
    pytest.importorskip("stable_baselines3")
    from undulating_marl.envs.sb3 import SB3VecEnv

    with pytest.raises(ValueError, match="SB3VecEnv .*reward_weights="):
        SB3VecEnv(wrapped)


def test_import_plugins_takes_a_file_or_a_module_and_names_what_is_missing(tmp_path):
    from undulating_marl.tools.plugins import import_plugins

    f = tmp_path / "my_plugin.py"
    f.write_text("LOADED = True\n")
    assert import_plugins([str(f), "json"]) == ["undulating_marl_user_my_plugin", "json"]
    assert sys.modules["undulating_marl_user_my_plugin"].LOADED
    with pytest.raises(ValueError, match="no such file"):
        import_plugins([str(tmp_path / "absent.py")])
    with pytest.raises(ValueError, match="no module of that name"):
        import_plugins(["no_such_module_xyz"])
    with pytest.raises(ValueError, match="module name or the path"):
        import_plugins([""])


TERMS_FILE = textwrap.dedent('''
    import numpy as np
    from undulating_marl.core.rewards import reward_term

    @reward_term("speed")
    def speed(x):
        return np.linalg.norm(x.pos_after - x.pos_before, axis=-1)
''')


def test_the_evaluation_reports_a_user_term_given_by_import(tmp_path):
    f = tmp_path / "my_terms.py"
    f.write_text(TERMS_FILE)
    out = tmp_path / "ev"
    r = subprocess.run([sys.executable, "-m", "undulating_marl.tools.cli", "evaluate", "--import", str(f),
                        "--set", 'reward_weights={"speed": -0.1}', "--set", "max_cycles=10", "--seeds", "0-0",
                        "--policies", "paper", "--no-gif", "--out", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    table = (out / "results.md").read_text()
    assert "| climb | speed |" in table
    assert "term/speed" in (out / "episodes.csv").read_text().splitlines()[0]
    r = subprocess.run([sys.executable, "-m", "undulating_marl.tools.cli", "evaluate", "--set",
                        'reward_weights={"speed": -0.1}', "--seeds", "0-0", "--policies", "paper", "--no-gif",
                        "--out", str(tmp_path / "ev2")], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 2 and "unknown reward term 'speed'" in r.stderr and "--import" in r.stderr


def test_the_check_battery_runs_on_a_user_term_given_by_import(tmp_path):
    f = tmp_path / "my_terms.py"
    f.write_text(TERMS_FILE)
    r = subprocess.run([sys.executable, "-m", "undulating_marl.tools.cli", "check", "--import", str(f),
                        "--set", 'reward_weights={"speed": -0.1}', "--only", "reward_terms,parallel_api"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "reward_terms" in r.stdout


@numba.njit
def _double_q(slot_distance, team_error, is_leader, *rest):  # pragma: no cover
    return 2.0 * slot_distance


@pytest.mark.parametrize("where", ["module", "local"])
def test_a_user_term_with_a_compiled_form_runs_in_the_term_kernel(monkeypatch, tmp_path, where):
    """A user term registered with ``compiled=`` is computed by the step's term kernel,
    from a module (the kernel written to a file, its machine code cached on disk) or from
    a local function (compiled in the process), and equals its numpy definition."""
    from undulating_marl.core import _step_kernels
    from undulating_marl.core import step as core_step
    from undulating_marl.envs.vector import FormationVecEnv

    monkeypatch.setattr(rewards, "TERM_FUNCTIONS", dict(rewards.TERM_FUNCTIONS))
    monkeypatch.setattr(rewards, "COMPILED_FORMS", dict(rewards.COMPILED_FORMS))
    monkeypatch.setattr(_step_kernels, "_TERM_KERNELS", {})
    monkeypatch.setenv("UNDULATING_MARL_CACHE", str(tmp_path))
    form = _double_q if where == "module" else numba.njit(lambda slot_distance, team_error, is_leader, *rest:
                                                          2.0 * slot_distance)

    @reward_term("double_slot", compiled=form)
    def _double(x):
        return 2.0 * x.slot_distance

    seen = []
    real = core_step._compiled_terms
    monkeypatch.setattr(core_step, "_compiled_terms", lambda *a: seen.append(real(*a)) or seen[-1])
    venv = FormationVecEnv(2, reward_weights={"double_slot": 0.5})
    venv.reset(seed=0)
    venv.step(np.zeros((2, venv.n, 2), np.float32))
    assert seen[-1] == []  # no term was left to numpy: the user term ran in the kernel
    np.testing.assert_allclose(venv.world.last_terms["double_slot"], 2.0 * venv.world.task.distances, rtol=1e-6)
    written = list((tmp_path / "term_kernels").glob("terms_*.py"))
    assert len(written) == (1 if where == "module" else 0)
    with pytest.raises(ValueError, match="numba-compiled function"):
        reward_term("double_slot", compiled=lambda *a: 0.0)
    reward_term("double_slot", compiled=numba.njit(lambda *a: np.inf))(_double)
    with pytest.raises(ValueError, match="'double_slot' .*compiled form.* NaN or an infinite"):
        venv.step(np.zeros((2, venv.n, 2), np.float32))
