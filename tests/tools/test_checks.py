"""The shipped battery catches what it claims to catch: each check fails on an env
broken in the way it looks for, and the CLI reports it."""

import json

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.envs.wrappers import RewardTermsWrapper
from undulating_marl.tools.checks import CHECKS, run_checks
from undulating_marl.tools.cli import main, parse_settings


class _NumpyRewards(RewardTermsWrapper):
    def rewards(self, rewards, infos):
        return {a: np.float32(r) for a, r in rewards.items()}


class _ObsOutOfSpace(RewardTermsWrapper):
    def step(self, actions):
        obs, *rest = self.env.step(actions)
        return ({a: o * 0 + 7.0 for a, o in obs.items()}, *rest)


class _InfoKeyOnlyAtStep(RewardTermsWrapper):
    def step(self, actions):
        out = self.env.step(actions)
        for i in out[4].values():
            i["late_key"] = 1.0
        return out


class _Noisy(RewardTermsWrapper):
    """Draws from an unseeded generator: not reproducible from reset(seed)."""

    def reward(self, agent, reward, info):
        if not hasattr(self, "_rng"):
            self._rng = np.random.default_rng()
        return reward + float(self._rng.random())


class _SharedObs(RewardTermsWrapper):
    def step(self, actions):
        obs, *rest = self.env.step(actions)
        self._buf = getattr(self, "_buf", None) or {a: o.copy() for a, o in obs.items()}
        for a, o in obs.items():
            if a in self._buf:
                self._buf[a][:] = o
        return ({a: self._buf[a] for a in obs}, *rest)


class _SwallowsNaN(RewardTermsWrapper):
    def step(self, actions):
        return self.env.step({a: np.nan_to_num(np.asarray(x, dtype=np.float32)) if a in self.env.agents else x
                              for a, x in actions.items()})


class _WrongWeights(RewardTermsWrapper):
    def reward(self, agent, reward, info):
        return 2.0 * reward + 1.0


def _run(wrapper, checks):
    report = run_checks(lambda **kw: wrapper(um.parallel_env(**kw)), checks=checks, steps=500)
    return {r.name: r for r in report.results}, report


@pytest.mark.parametrize("wrapper, check", [
    (_NumpyRewards, "random_steps"),
    (_ObsOutOfSpace, "random_steps"),
    (_InfoKeyOnlyAtStep, "random_steps"),
    (_Noisy, "determinism"),
    (_SharedObs, "memory"),
    (_SwallowsNaN, "malformed_actions"),
    (_WrongWeights, "reward_terms"),
])
def test_each_check_fails_on_an_env_broken_its_way(wrapper, check):
    res, report = _run(wrapper, [check])
    assert res[check].status == "failed", str(report)
    assert not report.ok
    assert check in str(report) and "FAILED" in str(report)
    with pytest.raises(AssertionError, match="checks failed"):
        report.raise_if_failed()


def test_report_on_a_good_env_and_unknown_check():
    res, report = _run(lambda e: e, ["memory", "pickle"])
    assert report.ok and all(r.status == "passed" for r in res.values())
    with pytest.raises(ValueError, match="no_such_check"):
        run_checks(checks=["no_such_check"])
    assert set(CHECKS) >= {"parallel_api", "aec_api", "seed", "max_cycles", "render"}


def test_cli_check_passes_and_writes_json(tmp_path, capsys):
    out = tmp_path / "report.json"
    rc = main(["check", "--set", "n_robots=4", "--set", "formation=wedge", "--wrapper", "reweight:tilt=-2",
               "--wrapper", "cost", "--only", "parallel_api,random_steps,reward_terms", "--steps", "400",
               "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["ok"] and [r["name"] for r in data["results"]] == ["parallel_api", "random_steps", "reward_terms"]
    assert "3 of 3 checks passed" in capsys.readouterr().out
    # never overwrites what the user saved, and says so before the battery runs
    saved = out.read_text()
    assert main(["check", "--only", "memory", "--json", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == saved


@pytest.mark.parametrize("where", ["under_a_file", "is_a_folder_entry", "slash_after_file", "slash_new", "empty"])
def test_cli_check_refuses_an_unwritable_json_before_the_battery(tmp_path, capsys, monkeypatch, where):
    import undulating_marl.tools.checks as checks

    monkeypatch.setattr(checks, "run_checks", lambda *a, **k: pytest.fail("the battery ran"))
    f = tmp_path / "file"
    f.write_text("x")
    target = {"under_a_file": str(f / "r.json"), "is_a_folder_entry": str(tmp_path),
              "slash_after_file": str(f) + "/", "slash_new": str(tmp_path / "newd") + "/", "empty": ""}[where]
    assert main(["check", "--json", str(target)]) == 2
    assert "--json" in capsys.readouterr().err


def test_cli_check_writes_json_into_a_new_folder(tmp_path):
    out = tmp_path / "new" / "report.json"
    assert main(["check", "--only", "parallel_api", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["ok"]


@pytest.mark.parametrize("spec", ["reweight:tilty=1", "team:median", "cost:nonsense", "scale", "reweight:=1",
                                  "reweight:tilt=1,tilt=2", "cost:tilt,tilt", "reweight:"])
def test_cli_check_bad_wrapper_arguments_are_usage_errors(capsys, monkeypatch, spec):
    import undulating_marl.tools.checks as checks

    monkeypatch.setattr(checks, "run_checks", lambda *a, **k: pytest.fail("the battery ran"))
    assert main(["check", "--wrapper", spec]) == 2
    err = capsys.readouterr().err
    assert spec.partition(":")[2].split("=")[0] in err and "--set" not in err


def test_cli_check_refuses_bad_settings_and_wrappers(capsys):
    assert main(["check", "--set", "n_robtos=4"]) == 2
    assert "n_robtos" in capsys.readouterr().err
    assert main(["check", "--wrapper", "scale"]) == 2
    assert "scale" in capsys.readouterr().err
    assert parse_settings(["a=1", "b=x", "c=[1, 2]"]) == {"a": 1, "b": "x", "c": [1, 2]}


class _KeepsFinishedAgents(RewardTermsWrapper):
    """Says its finished agents are still live: a policy then acts for them."""

    @property
    def agents(self):
        return list(self.env.possible_agents) if self.env.agents else []


def test_policy_topples_passes_on_the_env_and_catches_a_policy_answering_for_finished_agents(monkeypatch):
    res, report = _run(lambda env: env, ["policy_topples"])
    assert res["policy_topples"].status == "passed", str(report)
    assert "ended while their team drove on" in res["policy_topples"].detail
    res, _ = _run(_KeepsFinishedAgents, ["policy_topples"])
    assert res["policy_topples"].status == "failed"
    # the v0 bug: a policy that answers for the keys of the last observation dict
    from undulating_marl.policies.policies import Policy

    monkeypatch.setattr(Policy, "live_agents", lambda self, obs: list(obs))
    res, _ = _run(lambda env: env, ["policy_topples"])
    assert res["policy_topples"].status == "failed" and "answered for" in res["policy_topples"].detail


def test_policy_topples_skips_a_factory_that_cannot_take_the_steep_field():
    def fixed(**kw):
        if "terrain" in kw:
            raise TypeError("this factory takes no terrain")
        return um.parallel_env(**kw)

    report = run_checks(fixed, checks=["policy_topples"])
    assert report.results[0].status == "skipped"
