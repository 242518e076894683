"""Deprecated: the named scenarios are tasks now (:mod:`undulating_marl.envs.tasks`).

Since 0.10.0 the paper's settings are the paper tasks, in the same namespace as the
benchmark's suite: ``gathering`` is ``paper_gather``, ``gathering_all`` is
``paper_gather_lead`` and ``mission`` is ``paper_mission``. This module keeps the old
names for the 0.10 release: :func:`scenario_settings` returns the task's settings with a
``FutureWarning``, and ``--scenario`` on the command lines does the same. It goes in
1.0. ``parse_settings`` and ``parse_json_settings`` moved to
:mod:`undulating_marl.envs.settings` (re-exported here).
"""

from __future__ import annotations

import warnings
from typing import Any

from undulating_marl.envs.settings import parse_json_settings, parse_settings

__all__ = ["SCENARIOS", "SCENARIO_ALIASES", "DEFAULT_SCENARIO", "scenario_settings", "scenario_task",
           "parse_settings", "parse_json_settings"]

#: Former scenario name -> the task it is now.
SCENARIO_ALIASES: dict[str, str] = {"gathering": "paper_gather", "gathering_all": "paper_gather_lead",
                                    "mission": "paper_mission"}
DEFAULT_SCENARIO = "gathering"


def scenario_task(name: str, flag: str = "scenario") -> str:
    """The task name of former scenario ``name``, with a ``FutureWarning`` saying so;
    ``ValueError`` for an unknown name."""
    if name not in SCENARIO_ALIASES:
        raise ValueError(f"unknown scenario {name!r}; the former scenarios are {sorted(SCENARIO_ALIASES)} (now the "
                         f"tasks {sorted(SCENARIO_ALIASES.values())})")
    task = SCENARIO_ALIASES[name]
    from undulating_marl.core._validation import user_stacklevel

    warnings.warn(f"{flag} {name!r} is deprecated since 0.10.0 and goes in 1.0: it is the task {task!r} "
                  f"(task_settings({task!r}), --task {task})", FutureWarning, stacklevel=user_stacklevel())
    return task


def scenario_settings(name: str = DEFAULT_SCENARIO, **overrides: Any) -> dict[str, Any]:
    """Deprecated: ``task_settings(SCENARIO_ALIASES[name], **overrides)``."""
    from undulating_marl.envs.tasks import task_settings

    return task_settings(scenario_task(name, "scenario"), **overrides)


def _table() -> dict[str, dict[str, Any]]:
    from undulating_marl.envs.tasks import PAPER_TASKS

    return {old: dict(PAPER_TASKS[new].settings) for old, new in SCENARIO_ALIASES.items()}


#: Deprecated: the old table of settings by scenario name (the paper tasks' settings).
SCENARIOS: dict[str, dict[str, Any]] = _table()
