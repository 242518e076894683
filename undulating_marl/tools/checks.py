"""The environment's test battery, shipped with the package.

Run it on any env you build (another config, a wrapper, a new terrain) from Python::

    from undulating_marl.tools import checks
    report = checks.run_checks(lambda **kw: MyWrapper(undulating_marl.parallel_env(**kw)))
    print(report)            # a table of what passed and what failed, and why
    report.raise_if_failed()

or from the command line::

    undulating-marl check --set terrain=procedural --set kind=mission --wrapper cost

``make_env(**kwargs)`` must build a fresh PettingZoo ParallelEnv; the battery passes
``max_cycles`` and ``render_mode`` as keywords. The checks:

==================  ===============================================================
name                what it asserts
==================  ===============================================================
parallel_api        ``pettingzoo.test.parallel_api_test``
aec_api             ``pettingzoo.test.api_test`` on ``parallel_to_aec(env)`` (checks
                    observations against their spaces and the flags' types)
seed                ``pettingzoo.test.seed_test`` through the AEC conversion
max_cycles          ``pettingzoo.test.max_cycles_test``
render              ``pettingzoo.test.render_test`` (skipped without matplotlib)
determinism         two 500-step random rollouts from one seed are bit-identical
random_steps        ``steps`` robot-steps of random actions: every observation finite
                    and inside its space, rewards finite Python floats, flags Python
                    bools, ``state()`` inside ``state_space``, the same info keys from
                    reset on with numeric values, finished agents never return
malformed_actions   NaN / inf / wrong shape / unknown agent / missing agent raise
                    ``ValueError`` naming the agent, and leave the state unchanged
memory              observations never share memory across steps or agents
pickle              a pickled copy taken mid-episode continues identically
reward_terms        every named term in the infos; where the env says its reward is
                    a weighted sum (``reward_weights``), the reward equals it
policy_topples      the shipped policies (scripted ``paper`` and random) drive the env
                    on a steep field (``TOPPLE_SETTINGS``) through episodes in which
                    robots topple while their team drives on: every policy answers for
                    ``env.agents`` only, the episodes run to their end, and at least
                    one agent ended before its team (else the check proved nothing)
==================  ===============================================================

Most checks step ``env.agents`` themselves; ``policy_topples`` is the one that drives
the env through a policy, as a user's loop does (``env.step(policy(obs))``), and it is
the check that catches a policy answering for the keys of the last observation dict,
which still holds the agents whose episode ended on that step.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
import traceback
import types
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from undulating_marl.core.rewards import REWARD_TERMS

__all__ = ["CHECKS", "CheckResult", "CheckReport", "run_checks", "SkipCheck"]


class SkipCheck(Exception):
    """Raised by a check that cannot run here (e.g. a missing optional extra)."""


@dataclasses.dataclass(frozen=True)
class CheckResult:
    name: str
    status: str  # "passed", "failed" or "skipped"
    detail: str
    seconds: float

    @property
    def passed(self) -> bool:
        return self.status != "failed"


@dataclasses.dataclass(frozen=True)
class CheckReport:
    """Results of :func:`run_checks`; ``str(report)`` is a readable table."""

    results: tuple[CheckResult, ...]

    @property
    def ok(self) -> bool:
        return all(r.passed for r in self.results)

    @property
    def failed(self) -> list[CheckResult]:
        return [r for r in self.results if not r.passed]

    def raise_if_failed(self) -> None:
        if not self.ok:
            raise AssertionError("environment checks failed:\n" + str(self))

    def __str__(self) -> str:
        width = max((len(r.name) for r in self.results), default=4)
        lines = [f"{'check':{width}s}  status   time    detail", "-" * (width + 40)]
        for r in self.results:
            detail = r.detail.strip().splitlines()
            first = detail[0] if detail else ""
            lines.append(f"{r.name:{width}s}  {r.status:7s}  {r.seconds:5.1f}s  {first}")
            lines.extend(" " * (width + 25) + d for d in detail[1:12])
        n_fail = len(self.failed)
        lines.append(f"{len(self.results) - n_fail} of {len(self.results)} checks passed or skipped"
                     + (f"; {n_fail} FAILED" if n_fail else ""))
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "results": [dataclasses.asdict(r) for r in self.results]}


# ---------------------------------------------------------------------- helpers
def _sample(space: Any, rng: np.random.Generator) -> Any:
    if hasattr(space, "n"):
        return int(rng.integers(space.n))
    low = np.where(np.isfinite(space.low), space.low, -1.0)
    high = np.where(np.isfinite(space.high), space.high, 1.0)
    return rng.uniform(low, high).astype(space.dtype)


def _random_actions(env: Any, rng: np.random.Generator) -> dict[str, Any]:
    return {a: _sample(env.action_space(a), rng) for a in env.agents}


def _rollout(env: Any, steps: int, seed: int) -> list[tuple]:
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        obs, rew, term, trunc, _info = env.step(_random_actions(env, rng))
        out.append(({k: v.tobytes() for k, v in obs.items()}, rew, term, trunc))
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def _info_schema(info: Any, prefix: str = "") -> dict[str, str]:
    """Flattened keys -> type class of an info dict; raises on non-numeric values."""
    out: dict[str, str] = {}
    for k, v in info.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_info_schema(v, key + "."))
        elif _is_number(v) or isinstance(v, bool | np.bool_):
            out[key] = "number"
        elif isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
            out[key] = f"array{v.shape}"
        else:
            raise AssertionError(f"info key {key!r} holds {type(v).__name__} {v!r}; infos must be numeric "
                                 "(TorchRL builds its specs from them)")
    return out


# ---------------------------------------------------------------------- checks
def _check_parallel_api(make_env: Callable[..., Any], steps: int) -> str:
    from pettingzoo.test import parallel_api_test

    parallel_api_test(make_env(max_cycles=60), num_cycles=80)
    return "parallel_api_test passed"


def _check_aec_api(make_env: Callable[..., Any], steps: int) -> str:
    from pettingzoo.test import api_test
    from pettingzoo.utils import parallel_to_aec

    api_test(parallel_to_aec(make_env(max_cycles=40)), num_cycles=60)
    return "api_test(parallel_to_aec(env)) passed"


def _aec(make_env: Callable[..., Any], **kwargs: Any) -> Any:
    from pettingzoo.utils import parallel_to_aec, wrappers

    return wrappers.OrderEnforcingWrapper(parallel_to_aec(make_env(**kwargs)))


def _check_seed(make_env: Callable[..., Any], steps: int) -> str:
    from pettingzoo.test import seed_test

    seed_test(lambda: _aec(make_env, max_cycles=40), num_cycles=40)
    return "seed_test through the AEC conversion passed"


def _check_max_cycles(make_env: Callable[..., Any], steps: int) -> str:
    from pettingzoo.test import max_cycles_test

    mod = types.SimpleNamespace(parallel_env=lambda max_cycles: make_env(max_cycles=max_cycles),
                                env=lambda max_cycles: _aec(make_env, max_cycles=max_cycles))
    max_cycles_test(mod)
    return "max_cycles_test passed"


def _check_render(make_env: Callable[..., Any], steps: int) -> str:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise SkipCheck("matplotlib is missing (pip install 'undulating_marl[render]')") from exc
    from pettingzoo.test import render_test

    render_test(lambda render_mode=None: _aec(make_env, render_mode=render_mode, max_cycles=5))
    env = make_env(render_mode="rgb_array", max_cycles=5)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8):
        raise AssertionError(f"rgb_array render must be an (H, W, 3) uint8 array, got {type(frame)}")
    return f"render_test passed; rgb_array frame {frame.shape}"


def _check_determinism(make_env: Callable[..., Any], steps: int) -> str:
    n = min(500, max(steps // 10, 50))
    a = _rollout(make_env(max_cycles=200), n, seed=3)
    b = _rollout(make_env(max_cycles=200), n, seed=3)
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        if x != y:
            raise AssertionError(f"two rollouts from seed 3 differ at step {k}")
    return f"two {n}-step rollouts from one seed are bit-identical"


def _check_random_steps(make_env: Callable[..., Any], steps: int) -> str:
    env = make_env(max_cycles=400)
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    schema = {a: _info_schema(i) for a, i in infos.items()}
    ref = next(iter(schema.values()), {})
    finished: set[str] = set()
    robot_steps = 0
    episodes = 1
    state_space = getattr(env, "state_space", None)
    while robot_steps < steps:
        if not env.agents:
            obs, infos = env.reset()
            finished.clear()
            episodes += 1
            for a, i in infos.items():
                if _info_schema(i) != ref:
                    raise AssertionError(f"info keys of {a} at reset differ from the first reset's")
        acted = list(env.agents)
        obs, rew, term, trunc, infos = env.step(_random_actions(env, rng))
        robot_steps += len(acted)
        for a, o in obs.items():
            space = env.observation_space(a)
            if not np.all(np.isfinite(o)):
                raise AssertionError(f"observation of {a} is not finite: {o}")
            if not space.contains(o):
                bad = np.flatnonzero((o < space.low) | (o > space.high))
                raise AssertionError(f"observation of {a} leaves its space at indices {bad.tolist()}: "
                                     f"{o[bad].tolist()}")
        for a in acted:
            if not isinstance(rew[a], float) or not math.isfinite(rew[a]):
                raise AssertionError(f"reward of {a} must be a finite Python float, got {rew[a]!r}")
            if type(term[a]) is not bool or type(trunc[a]) is not bool:
                raise AssertionError(f"flags of {a} must be Python bools, got {term[a]!r}, {trunc[a]!r}")
            if _info_schema(infos[a]) != ref:
                raise AssertionError(f"info keys of {a} at step differ from those at reset: "
                                     f"{sorted(set(_info_schema(infos[a])) ^ set(ref))}")
            if term[a] or trunc[a]:
                finished.add(a)
        back = finished & set(env.agents)
        if back:
            raise AssertionError(f"finished agent(s) {sorted(back)} came back")
        if state_space is not None:
            s = env.state()
            if not (np.all(np.isfinite(s)) and state_space.contains(s)):
                raise AssertionError("state() is outside state_space")
    return f"{robot_steps} robot-steps over {episodes} episode(s): all observations finite and in their spaces"


def _state_bytes(env: Any) -> bytes:
    return np.asarray(env.state()).tobytes()


def _check_malformed_actions(make_env: Callable[..., Any], steps: int) -> str:
    env = make_env(max_cycles=50)
    env.reset(seed=0)
    agents = list(env.agents)
    if len(agents) < 2:
        raise SkipCheck("needs at least two agents")
    rng = np.random.default_rng(0)
    good = _random_actions(env, rng)
    a1, a2 = agents[0], agents[-1]
    space = env.action_space(a1)
    if hasattr(space, "n"):
        bad_value = {**good, a1: space.n + 3}
        bad_type = {**good, a1: 0.5}
    else:
        bad_value = {**good, a1: np.full(space.shape, np.nan, np.float32)}
        bad_type = {**good, a1: np.full(space.shape, np.inf, np.float32)}
    cases = {
        "out-of-range or NaN value": (bad_value, a1),
        "wrong type or inf": (bad_type, a1),
        "wrong shape": ({**good, a1: np.zeros((3, 3), np.float32)}, a1),
        "unknown agent": ({**good, "no_such_agent": good[a1]}, "no_such_agent"),
        "missing live agent": ({k: v for k, v in good.items() if k != a2}, a2),
    }
    before = _state_bytes(env)
    for what, (acts, name) in cases.items():
        try:
            env.step(acts)
        except ValueError as exc:
            if name not in str(exc):
                raise AssertionError(f"{what}: ValueError does not name {name!r}: {exc}") from exc
        else:
            raise AssertionError(f"{what}: step() accepted it")
        if _state_bytes(env) != before:
            raise AssertionError(f"{what}: the state changed before the error")
    if not hasattr(space, "n"):
        env.step({a: np.full(space.shape, 1e6, np.float32) for a in env.agents})  # clipped, accepted
    return f"{len(cases)} malformed action sets refused with the agent named; state unchanged"


def _check_memory(make_env: Callable[..., Any], steps: int) -> str:
    env = make_env(max_cycles=50)
    rng = np.random.default_rng(0)
    prev, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(_random_actions(env, rng))
        for a, o in obs.items():
            for b, p in prev.items():
                if np.shares_memory(o, p):
                    raise AssertionError(f"observation of {a} shares memory with the previous step's of {b}")
            for b, q in obs.items():
                if a != b and np.shares_memory(o, q):
                    raise AssertionError(f"observations of {a} and {b} share memory")
        prev = obs
        if not env.agents:
            break
    return "no observation shares memory with another or with an earlier step's"


def _check_pickle(make_env: Callable[..., Any], steps: int) -> str:
    env = make_env(max_cycles=100)
    rng = np.random.default_rng(4)
    env.reset(seed=2)
    for _ in range(10):
        env.step(_random_actions(env, rng))
        if not env.agents:
            env.reset()
    clone = pickle.loads(pickle.dumps(env))
    for k in range(20):
        if not env.agents:
            break
        acts = _random_actions(env, rng)
        o1, r1, t1, u1, _ = env.step(acts)
        o2, r2, t2, u2, _ = clone.step(acts)
        if (r1, t1, u1) != (r2, t2, u2) or any(o1[a].tobytes() != o2[a].tobytes() for a in o1):
            raise AssertionError(f"the unpickled copy diverged at step {k}")
    return "an unpickled copy taken mid-episode continues identically"


def _check_reward_terms(make_env: Callable[..., Any], steps: int) -> str:
    env = make_env(max_cycles=50)
    rng = np.random.default_rng(0)
    _, infos = env.reset(seed=0)
    weights = getattr(env, "reward_weights", None)
    for _ in range(30):
        if not env.agents:
            break
        _, rew, _, _, infos = env.step(_random_actions(env, rng))
        for a, r in rew.items():
            terms = infos[a].get("reward_terms")
            names = tuple(getattr(env, "reward_terms", REWARD_TERMS))
            if not isinstance(terms, dict) or set(terms) != set(names):
                raise AssertionError(f"info[{a!r}]['reward_terms'] must hold {list(names)}, got {terms!r}")
            if weights is not None:
                want = sum(w * terms[k] for k, w in weights.items())
                if not math.isclose(r, want, rel_tol=1e-4, abs_tol=1e-5):
                    raise AssertionError(f"reward of {a} is {r}, but the weighted sum of its terms is {want}")
    return ("named terms present; reward = weighted sum of the terms" if weights is not None
            else "named terms present (reward is not a per-agent weighted sum here)")


#: Settings under which robots topple within a few dozen steps (stable starts exist).
TOPPLE_SETTINGS: dict[str, Any] = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0},
                                   "topple": "terminate", "max_cycles": 150}


def _check_policy_topples(make_env: Callable[..., Any], steps: int) -> str:
    from undulating_marl.policies.policies import RandomPolicy, ScriptedPolicy

    try:
        env = make_env(**TOPPLE_SETTINGS)
    except (TypeError, ValueError) as exc:
        raise SkipCheck(f"make_env does not take the steep-field settings {TOPPLE_SETTINGS}: {exc}") from exc
    policies = [("random", lambda e: RandomPolicy(e, seed=0))]
    if hasattr(getattr(env, "unwrapped", env), "world"):
        policies.insert(0, ("paper", lambda e: ScriptedPolicy(e, "paper")))
    early, episodes, total_steps, toppled = 0, 0, 0, 0
    world = getattr(getattr(env, "unwrapped", env), "world", None)
    for name, build in policies:
        policy = build(env)
        for ep in range(3):
            obs, _ = env.reset(seed=100 + ep)
            episodes += 1
            for _ in range(TOPPLE_SETTINGS["max_cycles"] + 1):
                if not env.agents:
                    break
                live = list(env.agents)
                actions = policy(obs)
                if set(actions) != set(live):
                    raise AssertionError(f"policy {name!r} answered for {sorted(actions)}, the live agents are "
                                         f"{sorted(live)}")
                obs, _rew, term, trunc, _info = env.step(actions)
                total_steps += 1
                ended = [a for a in live if term[a] or trunc[a]]
                if ended and env.agents:
                    early += 1
                    gone = set(ended) & set(env.agents)
                    if gone:
                        raise AssertionError(f"agent(s) {sorted(gone)} ended but are still in env.agents")
            else:
                raise AssertionError(f"policy {name!r}: the episode from seed {100 + ep} did not end within "
                                     f"max_cycles={TOPPLE_SETTINGS['max_cycles']} steps")
            if world is not None:
                toppled += int(world.robots.toppled.sum())
    if not early:
        if toppled:  # e.g. BlackDeath: finished agents stay in env.agents until their team ends
            return (f"{episodes} episodes ({total_steps} steps): {toppled} robots toppled, and the env kept them "
                    "in env.agents until their team ended; every policy answered for env.agents")
        raise AssertionError(f"no agent ended before its team in {episodes} episodes on the steep field; the "
                             "check did not exercise finished agents")
    return (f"{episodes} episodes ({total_steps} steps) driven by {', '.join(n for n, _ in policies)}: "
            f"{early} steps on which agents ended while their team drove on, no action for a finished agent")


#: Check name -> check, in the order :func:`run_checks` runs them.
CHECKS: dict[str, Callable[[Callable[..., Any], int], str]] = {
    "parallel_api": _check_parallel_api,
    "aec_api": _check_aec_api,
    "seed": _check_seed,
    "max_cycles": _check_max_cycles,
    "render": _check_render,
    "determinism": _check_determinism,
    "random_steps": _check_random_steps,
    "malformed_actions": _check_malformed_actions,
    "memory": _check_memory,
    "pickle": _check_pickle,
    "reward_terms": _check_reward_terms,
    "policy_topples": _check_policy_topples,
}


def run_checks(make_env: Callable[..., Any] | None = None, *, checks: Iterable[str] | None = None,
               steps: int = 20_000, progress: Callable[[str], None] | None = None) -> CheckReport:
    """Run the battery (all of :data:`CHECKS`, or the names in ``checks``) on envs from
    ``make_env(**kwargs)`` (default: ``undulating_marl.parallel_env``). ``steps`` is
    the number of robot-steps of the ``random_steps`` check. Never raises for a
    failing check: each failure is recorded with its message."""
    if make_env is None:
        from undulating_marl import parallel_env as make_env  # type: ignore[assignment]
    names = list(CHECKS) if checks is None else list(checks)
    unknown = [n for n in names if n not in CHECKS]
    if unknown:
        raise ValueError(f"unknown check(s) {unknown}; known: {list(CHECKS)}")
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be a positive int, got {steps!r}")
    results = []
    for name in names:
        t0 = time.perf_counter()
        try:
            detail, status = CHECKS[name](make_env, steps), "passed"  # type: ignore[arg-type]
        except SkipCheck as exc:
            detail, status = str(exc), "skipped"
        except Exception as exc:  # a failing check is a result, not a crash
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            detail = f"{type(exc).__name__}: {exc}\n(at {tb.filename}:{tb.lineno})"
            status = "failed"
        results.append(CheckResult(name, status, detail, time.perf_counter() - t0))
        if progress is not None:
            progress(f"{name}: {status}")
    return CheckReport(tuple(results))
