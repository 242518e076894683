"""Golden trajectories of ``formation_v3``: what the env returns for fixed seeds and
actions, stored in ``tests/golden/formation_v3.json``.

A change that alters these numbers alters what the env returns for the same seed and
actions: it must bump the env's version (``formation_v4``) and say so in the
CHANGELOG, and only then regenerate the file, on purpose:

    UNDULATING_MARL_REGENERATE_GOLDEN=1 python -m pytest tests/test_golden.py

The comparison allows 1e-4 (relative and absolute), not bit-identity: numpy's float32
transcendentals may differ in the last bit between processors, and short episodes keep
such differences from growing. Episodes are 40 steps on five configurations that
between them use every terrain family, both action types, both robot models, both
toppling modes and the mission task.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import undulating_marl as um

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden", "formation_v3.json")
REGENERATE = bool(os.environ.get("UNDULATING_MARL_REGENERATE_GOLDEN"))
STEPS = 40

CONFIGS = {
    "default": {},
    "mission_all_procedural": {"kind": "mission", "controlled": "all", "terrain": "procedural",
                               "terrain_params": {"seed": 11}, "heightmap_patch": 3},
    "steep_topples": {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}},
    "ackermann_terraces": {"robot_model": "ackermann", "terrain": "terraces", "terrain_params": {"direction": 0.4}},
    "discrete_sinusoid_penalty": {"action_type": "discrete", "terrain": "sinusoid", "topple": "penalty",
                                  "n_robots": 6, "formation": "wedge"},
}


def _rollout(settings: dict) -> dict:
    env = um.parallel_env(max_cycles=STEPS, **settings)
    obs, _ = env.reset(seed=2024)
    rng = np.random.default_rng(7)
    w = env.world
    out: dict[str, list] = {"pos": [], "rewards": [], "ended": []}
    for _ in range(STEPS):
        if not env.agents:
            break
        if env.config.action_type == "discrete":
            acts = {a: int(rng.integers(9)) for a in env.agents}
        else:
            acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        out["pos"].append(np.round(w.robots.pos[0].astype(np.float64), 6).tolist())
        out["rewards"].append([round(float(rew.get(a, 0.0)), 6) for a in env.possible_agents])
        out["ended"].append([bool(term.get(a, False) or trunc.get(a, False)) for a in env.possible_agents])
    out["final_obs"] = {a: np.round(o.astype(np.float64), 6).tolist() for a, o in obs.items()}
    return out


def test_golden_file_covers_every_config():
    if REGENERATE:
        os.makedirs(os.path.dirname(PATH), exist_ok=True)
        with open(PATH, "w") as f:
            json.dump({"env": "formation_v3", "steps": STEPS, "runs": {k: _rollout(v) for k, v in CONFIGS.items()}},
                      f, separators=(",", ":"))
    with open(PATH) as f:
        data = json.load(f)
    assert data["env"] == um.parallel_env().metadata["name"] == "formation_v3"
    assert set(data["runs"]) == set(CONFIGS)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_env_returns_its_golden_trajectory(name):
    with open(PATH) as f:
        want = json.load(f)["runs"][name]
    got = _rollout(CONFIGS[name])
    assert got["ended"] == want["ended"]
    for key in ("pos", "rewards"):
        np.testing.assert_allclose(np.array(got[key]), np.array(want[key]), rtol=1e-4, atol=1e-4, err_msg=key)
    assert set(got["final_obs"]) == set(want["final_obs"])
    for a, o in want["final_obs"].items():
        np.testing.assert_allclose(got["final_obs"][a], o, rtol=1e-4, atol=1e-4, err_msg=a)
    if name == "steep_topples":
        assert any(any(step) for step in want["ended"][:-1]), "this config must topple robots mid-episode"
