"""Measures of one episode and their statistics over seeds.

:func:`run_episode` runs one episode of a policy through the PettingZoo env (the
interface a user's policy sees) and returns its measures, the reward-term sums and the
per-step traces; :func:`summarise` gives the 95% intervals over episodes
(:mod:`undulating_marl.tools.stats`); :class:`EvalResult` holds a whole evaluation.

Measures of one episode (:data:`MEASURES`), then every reward term's episode sum:

===========================  =========================================================
``success``                  1 if the task was completed (gathering: formation reached;
                             mission: last waypoint passed)
``time_to_formation_s``      first time the mean follower distance to its slot was within
                             the tolerance (s); missing if never
``mission_time_s``           time at which the task was completed (s); missing if never
``mean_theta``               the paper's tilt, mean over steps and robots
``max_theta``                its maximum
``min_Q_m``                  shortest distance between two robots over the episode (m)
``collision_steps``          steps with two robots closer than two body radii
``topples``                  robots toppled by the end
``final_formation_error_m``  mean follower distance to its slot at the end, P / (n - 1)
``waypoints_passed``         mission only: waypoints passed with the team in formation (the
                             env counts one only then); missing when gathering
``cross_track_m``            mission only: the leader's mean distance from the closed
                             polyline of waypoints while path following; missing otherwise
``return``                   sum over steps of the mean reward of the agents
``term/<name>``              sum over steps of the mean of each named reward term
===========================  =========================================================

Intervals are the t-distribution's 95% interval of the mean over episodes (episodes
where a measure is missing are left out of that measure, and the count is given);
success, a proportion, has its 95% Wilson interval (a t-interval of 0.90 +- 0.23 reached
1.13).
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from typing import Any

import numpy as np

from undulating_marl.core.rewards import REWARD_TERMS
from undulating_marl.policies.policies import Policy, RandomPolicy, SB3Policy, ScriptedPolicy
from undulating_marl.policies.registry import CONTROLLER_VARIANTS
from undulating_marl.tools.stats import mean_ci, wilson

__all__ = ["MEASURES", "STOCHASTIC", "TRACES", "make_policy", "model_spec", "run_episode", "mean_ci", "summarise", "trace_band",
           "trace_bands", "EvalResult"]

#: The measures of one episode, in the tables' order.
MEASURES = ("success", "time_to_formation_s", "mission_time_s", "mean_theta", "max_theta", "min_Q_m",
            "collision_steps", "topples", "final_formation_error_m", "waypoints_passed", "cross_track_m", "return")


#: The spec prefix of a model evaluated with sampled actions (``stochastic:runs/a/final_model.zip``).
STOCHASTIC = "stochastic:"


def make_policy(spec: str, env: Any, seed: int = 0) -> Policy:
    """A policy for ``env`` by name: ``random``, a scripted variant
    (:data:`~undulating_marl.policies.registry.CONTROLLER_VARIANTS`), the path of a saved SB3
    model (``.zip``; PPO unless written ``a2c:path.zip`` and so on; its deterministic
    action, or with ``stochastic:path.zip`` actions sampled from its distribution, torch
    seeded with the episode's ``seed``) or ``rllib:<checkpoint folder>``. Model files are
    unpickled: load only models you trust."""
    if spec == "random":
        return RandomPolicy(env, seed=seed)
    if spec in CONTROLLER_VARIANTS:
        return ScriptedPolicy(env, spec)
    if spec.startswith("rllib:"):
        from undulating_marl.integrations.rllib import RLlibPolicy

        return RLlibPolicy(spec[len("rllib:"):], env=env)
    if spec.startswith(STOCHASTIC) and spec.endswith(".zip"):
        algo, path = model_spec(spec[len(STOCHASTIC):])
        return SB3Policy(path, algo, env=env, deterministic=False, seed=seed)
    if spec.endswith(".zip"):
        algo, path = model_spec(spec)
        return SB3Policy(path, algo, env=env)
    raise ValueError(f"unknown policy {spec!r}: use random, {', '.join(sorted(CONTROLLER_VARIANTS))}, "
                     "the path of a saved SB3 model (.zip) or rllib:<checkpoint folder>")


def model_spec(spec: str) -> tuple[str, str]:
    """``(algorithm, path)`` of an SB3 model spec: ``path.zip`` (PPO) or ``a2c:path.zip``
    (a path that exists with its colon is taken whole)."""
    algo, sep, path = spec.partition(":")
    if sep and not os.path.exists(spec):
        return algo, path
    return "PPO", spec


def _cross_track(p: np.ndarray, waypoints: np.ndarray) -> float:
    """Distance from point p (2,) to the closed polyline through the waypoints."""
    a = waypoints
    b = np.roll(waypoints, -1, axis=0)
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    d = a + t[:, None] * ab - p
    return float(np.sqrt((d * d).sum(-1)).min())


def run_episode(settings: dict[str, Any], policy_spec: str, seed: int, render: bool = False,
                keep_positions: bool = False, field: int | None = None,
                render_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode of ``policy_spec`` on ``parallel_env(**settings)`` from ``seed``, on
    field ``field`` of a terrain bank or split when given (``reset(options={"field": ...})``;
    else the reset draws one). ``out["field"]`` is the episode's field (None without a bank).

    Returns the measures, the reward-term sums, traces of P, Q, mean theta, phase and
    waypoint per step, with ``keep_positions`` the robots' positions and headings
    (steps + 1, n, ...) from the start on, and with ``render`` the RGB frames: the env's
    ``render()`` (the whole map), or with ``render_options`` those of a
    :class:`~undulating_marl.envs.rendering.Renderer` made with them (``view``, ``legend``,
    ``title``, ``size``). Rendering changes nothing of the episode."""
    import undulating_marl as um
    from undulating_marl.core.task import DONE, PATH_FOLLOWING

    env = um.parallel_env(render_mode="rgb_array" if render else None, **settings)
    policy = make_policy(policy_spec, env, seed=seed)
    obs, info = env.reset(seed=seed, options=None if field is None else {"field": field})
    w = env.world
    on_field = w.measures_of(0).get("field")  # the one pinned, or the one the reset drew
    draw = None
    if render:
        if render_options is None:
            draw = env.render
        else:
            from undulating_marl.envs.rendering import Renderer

            renderer = Renderer(w, **render_options)
            draw = renderer.draw
    frames = [draw()] if draw is not None else []
    P, Q, theta_trace, phases, wps = [], [], [], [], []
    positions = [w.robots.pos[0].astype(float).copy()] if keep_positions else []
    headings = [w.robots.psi[0].astype(float).copy()] if keep_positions else []
    thetas: list[float] = []
    ret = 0.0
    terms = dict.fromkeys(env.reward_terms, 0.0)
    collisions, done_step = 0, None
    cross: list[float] = []
    r2 = 2.0 * env.config.robot.body_radius
    for k in range(env.config.max_cycles):
        obs, rew, term, trunc, info = env.step(policy(obs))
        m = w.measures()
        P.append(float(m["P"][0]))
        Q.append(float(m["Q"][0]))
        acted = list(info)
        th = [info[a]["reward_terms"]["tilt"] for a in acted]
        thetas.extend(th)
        theta_trace.append(float(np.mean(th)) if th else math.nan)
        if acted:
            ret += float(np.mean([rew[a] for a in acted]))
            for t in terms:
                terms[t] += float(np.mean([info[a]["reward_terms"][t] for a in acted]))
        collisions += int(Q[-1] < r2)
        phases.append(int(w.task.phase[0]))
        wps.append(int(w.task.waypoint[0]))
        if keep_positions:
            positions.append(w.robots.pos[0].astype(float).copy())
            headings.append(w.robots.psi[0].astype(float).copy())
        if w.task_cfg.kind == "mission" and int(w.task.phase[0]) == PATH_FOLLOWING:
            cross.append(_cross_track(w.robots.pos[0, 0].astype(float), w.task_cfg.waypoints))
        if done_step is None and int(w.task.phase[0]) == DONE:
            done_step = k + 1
        if draw is not None:
            frames.append(draw())
        if not env.agents:
            break
    env.close()
    if render and render_options is not None:
        renderer.close()
    dt = env.config.sim.dt
    stf = int(w.task.steps_to_formation[0])
    n_f = max(env.config.n_robots - 1, 1)
    out = {
        "policy": policy_spec, "seed": seed, "field": on_field, "steps": len(P),
        "success": float(int(w.task.phase[0]) == DONE),
        "time_to_formation_s": stf * dt if stf >= 0 else None,
        "mission_time_s": done_step * dt if done_step is not None else None,
        "mean_theta": float(np.mean(thetas)) if thetas else None,
        "max_theta": float(np.max(thetas)) if thetas else None,
        "min_Q_m": float(np.min(Q)) if Q else None,
        "collision_steps": float(collisions),
        "topples": float(w.robots.toppled[0].sum()),
        "final_formation_error_m": P[-1] / n_f if P else None,
        "waypoints_passed": float(w.task.waypoints_passed[0]) if w.task_cfg.kind == "mission" else None,
        "cross_track_m": float(np.mean(cross)) if cross else None,
        "return": ret,
        **{f"term/{t}": v for t, v in terms.items()},
        "trace": {"P": P, "Q": Q, "theta": theta_trace, "phase": phases, "waypoint": wps},
    }
    if keep_positions:
        out["positions"] = np.array(positions)
        out["headings"] = np.array(headings)
    if render:
        out["frames"] = frames
    return out


def term_keys(episodes: list[dict[str, Any]]) -> list[str]:
    """The ``term/<name>`` keys of ``episodes`` (every one holds the same: the env's
    built-in terms, then its user terms), in the env's order."""
    return [k for k in episodes[0] if k.startswith("term/")] if episodes else [f"term/{t}" for t in REWARD_TERMS]


#: The per-step traces of an episode (``run_episode(...)["trace"]``) that are numbers to
#: summarise over episodes: P(k), Q(k) and the mean tilt theta.
TRACES = ("P", "Q", "theta")


def trace_band(traces: list[Any], ended: str = "hold", q: tuple[float, float] = (25.0, 75.0)) -> dict[str, Any]:
    """Median and the ``q`` percentiles, step by step, of per-step traces (one sequence
    per episode, of any lengths), for the traces plot.

    Episodes end at different steps. ``ended="hold"``: an episode that has ended holds its
    last value to the last step of the longest (its robots stay where they stopped), so
    every step summarises every episode; ``ended="drop"``: an ended episode leaves the
    band, which then summarises the episodes still running. NaN values (a step at which no
    agent acted) are left out. Returns ``step`` (1..longest), ``median``, ``low``,
    ``high`` (arrays, NaN where no value), ``running`` (episodes still running at each
    step) and ``n`` (episodes)."""
    if ended not in ("hold", "drop"):
        raise ValueError(f"trace_band: ended must be 'hold' or 'drop', got {ended!r}")
    lengths = np.array([len(t) for t in traces], dtype=int)
    steps = int(lengths.max()) if len(traces) else 0
    grid = np.full((len(traces), steps), np.nan)
    for i, t in enumerate(traces):
        if len(t):
            grid[i, :len(t)] = np.asarray(t, dtype=float)
            if ended == "hold":
                grid[i, len(t):] = float(t[-1])
    running = (lengths[:, None] > np.arange(steps)[None, :]).sum(axis=0)
    with np.errstate(all="ignore"), warnings.catch_warnings():  # a step with no value at all gives NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(grid, axis=0) if steps else np.zeros(0)
        low, high = (np.nanpercentile(grid, q, axis=0) if steps else np.zeros((2, 0)))
    return {"step": np.arange(1, steps + 1), "median": median, "low": low, "high": high,
            "running": running, "n": len(traces)}


def trace_bands(result: EvalResult, key: str, ended: str = "hold",
                q: tuple[float, float] = (25.0, 75.0)) -> dict[str, dict[str, Any]]:
    """:func:`trace_band` of trace ``key`` (:data:`TRACES`) over every episode of each
    policy of ``result``, by label."""
    return {label: trace_band([e["trace"][key] for e in eps], ended, q) for label, eps in result.episodes.items()}


def summarise(episodes: list[dict[str, Any]]) -> dict[str, dict[str, float | int]]:
    """:func:`~undulating_marl.tools.stats.mean_ci` of every measure and every reward
    term's episode sum over ``episodes``; success, a proportion, also gets its 95% Wilson
    interval (``low``, ``high``), which the reports show instead of the t-interval."""
    keys = [*MEASURES, "score", *term_keys(episodes)]
    out = {k: mean_ci([e.get(k) for e in episodes]) for k in keys}
    wins = [e["success"] for e in episodes if e["success"] is not None]
    out["success"]["low"], out["success"]["high"] = wilson(int(round(sum(wins))), len(wins))
    return out


@dataclasses.dataclass
class EvalResult:
    settings: dict[str, Any]
    seeds: tuple[int, ...]
    episodes: dict[str, list[dict[str, Any]]]
    summary: dict[str, dict[str, dict[str, float | int]]]
    specs: dict[str, str] = dataclasses.field(default_factory=dict)
    """label -> policy spec (the keys of ``episodes`` and ``summary`` are labels)."""
    fields: tuple[int, ...] | None = None
    """The field of each episode, pinned (one per seed), or None where resets drew them."""
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    """What the report names: ``name`` (the task's id), ``split``, ``overrides``,
    ``command``, ``version`` (the package's), ``env_id``."""

    @property
    def term_names(self) -> list[str]:
        """The reward terms of the evaluated env, in its order (user terms after the built-in ones)."""
        first = next(iter(self.summary.values()), {})
        return [k[5:] for k in first if k.startswith("term/")] or list(REWARD_TERMS)
