"""Named scenarios: the env settings that the evaluation, the training baseline and
the paper reproduction run on, so that their numbers refer to one thing.

==================  =============================================================
name                settings (on top of :class:`~undulating_marl.core.config.EnvConfig`)
==================  =============================================================
``gathering``       the default scenario. The paper's Section 4 gathering: 10 robots,
                    the paper's formation, the default hills, random start poses,
                    dt 1.2 s. The leader runs the paper's leader law (it has no goal
                    while gathering, so it holds still) and the policy drives the nine
                    followers. 300 steps (6 minutes) at most.
``gathering_all``   the same with every robot, the leader included, an agent.
``mission``         gathering, then path following along 8 waypoints on a 40 m
                    circle (Figure 2's two phases), followers controlled; 1500 steps.
==================  =============================================================

``scenario_settings(name, **overrides)`` returns the settings dict; unknown names and
unknown overrides raise ``ValueError``. ``parse_settings(["key=value", ...])`` reads the
command lines' ``--set`` overrides.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["SCENARIOS", "DEFAULT_SCENARIO", "scenario_settings", "parse_settings", "parse_json_settings"]

SCENARIOS: dict[str, dict[str, Any]] = {
    "gathering": {"task": "gathering", "controlled": "followers", "max_cycles": 300},
    "gathering_all": {"task": "gathering", "controlled": "all", "max_cycles": 300},
    "mission": {"task": "mission", "controlled": "followers", "max_cycles": 1500},
}

DEFAULT_SCENARIO = "gathering"


def scenario_settings(name: str = DEFAULT_SCENARIO, **overrides: Any) -> dict[str, Any]:
    """Settings of scenario ``name`` with ``overrides`` applied (validated by EnvConfig)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}")
    settings = {**SCENARIOS[name], **overrides}
    from undulating_marl.core.world import EnvConfig

    EnvConfig.from_settings(settings)  # unknown keys and bad values fail here, named
    return settings


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_settings(pairs: list[str]) -> dict[str, Any]:
    """``["n_robots=5", "task=mission"]`` -> ``{"n_robots": 5, "task": "mission"}`` (values
    are read as JSON where they parse, else as strings)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {pair!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def parse_json_settings(text: str, flag: str = "--env") -> dict[str, Any]:
    """Settings given as a JSON object on a command line (``--env '{"n_robots": 5}'``);
    ``ValueError`` naming ``flag`` when ``text`` is not a JSON object."""
    import json

    try:
        extra = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} must be a JSON object, got {text!r}") from exc
    if not isinstance(extra, dict):
        raise ValueError(f"{flag} must be a JSON object, got {text!r}")
    return extra
