"""Named tasks: the benchmark's suite of graded difficulty, and the paper's own settings.

One namespace: every named set of env settings is a task here, with a versioned id
(``gather_steep-v2``), a card and a success test. ``TASKS`` is the benchmark's suite,
on the terrain splits; ``PAPER_TASKS`` are the paper's Section 4 settings on its
default hills, which the main job, the paper reproduction and the shipped PPO model use.
The kind of a task (``"gathering"`` or ``"mission"``) is a field of its settings
(``kind=``, i.e. ``TaskConfig.kind``). The former named scenarios are these paper tasks
(``envs.scenarios`` keeps their old names as aliases for the 0.10 release).

A suite task is a set of settings on the terrain splits (:mod:`undulating_marl.core.splits`): train on
``split="train"``, evaluate on ``"test"`` (frozen fields never used in training) and
``"real"`` (crops of a real DEM). :func:`task_settings` gives the env settings of a task
on a split; :func:`make_task` builds its PettingZoo env, and every other entry point
takes the same settings (``FormationVecEnv(B, **task_settings(...))``, ``SB3VecEnv``,
``gymnasium.make``). :func:`card` prints a task's card; ``README.md`` and
``benchmarks/BASELINES.md`` carry them with the baselines' results
(``baselines/benchmark.py``, ``make benchmark``).

========================  =======  ==========================================================
task                      level    what makes it hard
========================  =======  ==========================================================
``gather``                easy     nothing in particular: followers reach their slots
                                   around a waiting scripted leader on gentle fields
``gather_sparse``         easy     neighbours seen only within 15 m, each lost 20% of steps
``gather_alloc``          hard     no slot allocated to anyone: every follower sees all nine
                                   slots and the team's formation reward, so the agents must
                                   share the slots out (a coordination task)
``gather_lead``           hard     the leader is an agent too: it must keep still while
                                   the team forms (its objective is the team's error)
``gather_steep``          easy     fields of 16-24 degrees at the 99th percentile (difficulty
                                   0.6-1): tilt and toppling matter, a 5 x 5 height patch
``mission_lead``          hard     gather, then follow 8 waypoints, the leader learned:
                                   1,500 steps of coordination
``mission_steep``         hard     the mission on steep fields, with the height patch
========================  =======  ==========================================================

**Levels follow measured difficulty** (``LEVELS``, :func:`level_for`): the best
learned baseline's mean success on the task's test fields at the benchmark's budget
(``benchmarks/BASELINES.md``; today 5 runs of 3 M robot-steps each): at least 0.9 is
``easy``, at least 0.1 ``medium``, below that ``hard``. A test checks the labels against
``benchmarks/results/baselines_runs.json``, so a new table relabels the tasks. A level
is not part of a task's settings: it changes no task version. The scripted baselines
solve every task (best scripted success 0.97-1.00 on test), so ``hard`` means not yet
solved by the learned baselines at that budget, not unsolvable.

Every task starts robots on stable ground (``start_margin`` 0.3 for every heading), so
no episode is lost at reset; success is the ``success`` term (the task's last phase
reached), the same for every policy. Not built yet: a task of variable team size (n
drawn per episode, padded agents masked).

========================  ==========================================================
paper task                settings (on the paper's default hills, one field; seeds
                          draw the start poses; split ``"paper"``)
========================  ==========================================================
``paper_gather``          the paper's Section 4 gathering: 10 robots, the paper's
                          formation, random start poses, dt 1.2 s; the leader runs the
                          paper's leader law (no goal while gathering: it holds still)
                          and the policy drives the nine followers; 300 steps. The
                          default env and the main job.
``paper_gather_lead``     the same with every robot, the leader included, an agent.
``paper_mission``         gathering, then path following along 8 waypoints on a 40 m
                          circle (Figure 2's two phases), followers controlled; 1,500
                          steps.
========================  ==========================================================
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import Any

__all__ = ["Task", "TASKS", "PAPER_TASKS", "ALL_TASKS", "DEFAULT_TASK", "LEVELS", "level_for", "task_name", "task_settings", "task_fields",
           "make_task", "card", "splits_of", "SCORE_MEASURES", "score_refs", "task_score"]

#: The train split's curriculum level of the gentle tasks: fields up to about 10 degrees.
GENTLE = 0.35


@dataclasses.dataclass(frozen=True)
class Task:
    """One task of the suite: its settings on the train split and its card."""

    name: str
    """The task's name."""
    level: str
    """``"easy"``, ``"medium"`` or ``"hard"`` from measured results (:func:`level_for`);
    ``"paper"`` for the paper's own settings, which are not graded."""
    summary: str
    """One line: what the agents must do."""
    settings: Mapping[str, Any]
    """EnvConfig settings, the terrain being the train split at ``difficulty``."""
    difficulty: float
    """The hardest terrain of the task, in [0, 1] (``splits.difficulty_params``): train
    and test fields are drawn among those at most this hard ..."""
    min_difficulty: float
    """... and at least this hard."""
    success: str
    """When an episode counts as solved."""
    scripted: str
    """The scripted baseline (a controller variant) that the card reports."""
    history: tuple[str, ...] = ("`formation_v2` (0.4.0): introduced.",)
    """The task's version history, newest last (the docs' task pages show it)."""
    version: int = 1
    """The task's own version, bumped when its settings, terrain range or success test
    change (docs/versioning.md); reports name the task as :attr:`id`."""
    terrain: str = "splits"
    """``"splits"``: a suite task on the terrain splits (train, test, real); ``"paper"``:
    the paper's default hills (one field; its only split is ``"paper"``)."""

    @property
    def id(self) -> str:
        """The task's versioned name, e.g. ``gather_steep-v2``: what a paper reports."""
        return f"{self.name}-v{self.version}"

    @property
    def score_measure(self) -> tuple[str, bool]:
        """The episode measure behind the task's normalised score, and whether more is
        better (:data:`SCORE_MEASURES`, by the task's kind)."""
        return SCORE_MEASURES[self.settings.get("kind", "gathering")]

    @property
    def n_agents(self) -> int:
        """The robots the policy drives (``EnvConfig.n_agents`` of the task's settings)."""
        from undulating_marl.core.config import EnvConfig

        return EnvConfig.from_settings(task_settings(self.name)).n_agents


TASKS: dict[str, Task] = {t.name: t for t in (
    Task("gather", "easy", "the nine followers reach their slots around the scripted leader, who waits",
         {"kind": "gathering", "controlled": "followers", "max_cycles": 300}, GENTLE, 0.0,
         "mean follower distance to its slot below 1 m within 300 steps", "paper_no_tilt"),
    Task("gather_sparse", "easy", "gather with limited sensing: neighbours only within 15 m, each lost "
         "20% of steps", {"kind": "gathering", "controlled": "followers", "max_cycles": 300,
                          "sensing_range": 15.0, "sensing_dropout": 0.2}, GENTLE, 0.0,
         "mean follower distance to its slot below 1 m within 300 steps (sensing limits the observations only)",
         "paper_no_tilt"),
    Task("gather_alloc", "hard", "gather with no slot allocated by the env: each follower sees every slot "
         "and the team's formation reward, and the nine must share the slots out themselves",
         {"kind": "gathering", "controlled": "followers", "max_cycles": 300, "self_allocation": True}, GENTLE, 0.0,
         "mean follower distance to its slot below 1 m within 300 steps, the slots allocated by the env's eq. (4) "
         "to the robots' positions (not by the agents' own choice)",
         "paper_no_tilt", ("`formation_v2` (0.5.0): introduced, with `TaskConfig.self_allocation`; no other "
                           "task's observations or rewards changed.",)),
    Task("gather_lead", "hard", "all ten robots are agents; the leader must hold still while the team forms",
         {"kind": "gathering", "controlled": "all", "max_cycles": 300}, GENTLE, 0.0,
         "mean follower distance to its slot below 1 m within 300 steps (the slots move with the leader)",
         "paper_no_tilt"),
    Task("gather_steep", "easy", "gather on steep fields (99th-percentile slope 16-24 degrees) with a 5 x 5 "
         "height patch observed; a toppled robot is out", {"kind": "gathering", "controlled": "followers",
                                                          "max_cycles": 300, "heightmap_patch": 5}, 1.0, 0.6,
         "mean follower distance to its slot below 1 m within 300 steps; a toppled robot ends the team's "
         "chance (its slot stays empty)", "paper"),
    Task("mission_lead", "hard", "all ten robots are agents: gather, then follow 8 waypoints on a 40 m circle",
         {"kind": "mission", "controlled": "all", "max_cycles": 1500}, GENTLE, 0.0,
         "the leader reaches the last waypoint (within 3 m) after the team formed, within 1,500 steps",
         "paper_no_tilt"),
    Task("mission_steep", "hard", "the mission with every robot an agent on steep fields, height patch observed",
         {"kind": "mission", "controlled": "all", "max_cycles": 1500, "heightmap_patch": 5}, 1.0, 0.6,
         "the leader reaches the last waypoint (within 3 m) after the team formed, within 1,500 steps; a "
         "toppled robot leaves the team", "paper"),
)}


#: Level thresholds, hardest last: a task is the first level whose threshold its best
#: learned baseline's mean test success reaches (module docstring).
LEVELS = (("easy", 0.9), ("medium", 0.1), ("hard", 0.0))


def level_for(success: float) -> str:
    """The level of a task whose best learned baseline has mean test success ``success``."""
    return next(name for name, threshold in LEVELS if success >= threshold)


#: The paper's own settings as tasks (see the module docstring): the former named scenarios.
PAPER_TASKS: dict[str, Task] = {t.name: t for t in (
    Task("paper_gather", "paper", "the paper's gathering: the nine followers reach their slots around the scripted "
         "leader, who waits, on the default hills", {"kind": "gathering", "controlled": "followers", "max_cycles": 300},
         0.0, 0.0, "mean follower distance to its slot below 1 m within 300 steps", "paper",
         ("0.10.0: the named scenario `gathering` (0.2.0) as a task.",), terrain="paper"),
    Task("paper_gather_lead", "paper", "the paper's gathering with all ten robots agents; the leader should hold "
         "still", {"kind": "gathering", "controlled": "all", "max_cycles": 300}, 0.0, 0.0,
         "mean follower distance to its slot below 1 m within 300 steps (the slots move with the leader)", "paper",
         ("0.10.0: the named scenario `gathering_all` (0.2.0) as a task.",), terrain="paper"),
    Task("paper_mission", "paper", "the paper's mission: gather, then the leader (scripted) follows 8 waypoints on a "
         "40 m circle with the nine followers in formation", {"kind": "mission", "controlled": "followers",
                                                                "max_cycles": 1500}, 0.0, 0.0,
         "the leader reaches the last waypoint (within 3 m) after the team formed, within 1,500 steps", "paper",
         ("0.10.0: the named scenario `mission` (0.2.0) as a task.",), terrain="paper"),
)}

#: The line every task's history gains with ``formation_v3`` (docs/versioning.md: a new env
#: version that changes the task's numbers bumps the task).
_V3 = ("`formation_v3` (0.11.0): the env's parallel step moves every number by float32 rounding, and a "
       "robot that topples gives back its progress reward; settings, terrain range and success test unchanged.")


_V3_ROLE = (" Where the leader is an agent (`controlled=\"all\"`) each observation has one more entry, "
            "`role` (1 for the leader), so that a policy shared by every robot can tell the leader's part.")


def _on_v3(tasks: dict[str, Task]) -> dict[str, Task]:
    out = {}
    for k, t in tasks.items():
        line = _V3 + (_V3_ROLE if t.settings.get("controlled") == "all" else "")
        out[k] = dataclasses.replace(t, version=t.version + 1, history=(*t.history, line))
    return out


TASKS = _on_v3(TASKS)
PAPER_TASKS = _on_v3(PAPER_TASKS)
#: Every named task, the suite's and the paper's: the one namespace of ``--task``.
ALL_TASKS: dict[str, Task] = {**TASKS, **PAPER_TASKS}
#: The default env's settings and the main job's task.
DEFAULT_TASK = "paper_gather"


#: The measure behind a task's normalised score, by kind, and whether more is better. It
#: is what the task asks, not the return (rewards are shaped: a learned policy already beats
#: every scripted one on return on gather_steep): the mean follower distance to its slot
#: at the episode's end when gathering (m), and the waypoints passed with the team in
#: formation on a mission (the env counts a waypoint only then).
SCORE_MEASURES: dict[str, tuple[str, bool]] = {"gathering": ("final_formation_error_m", False),
                                                "mission": ("waypoints_passed", True)}
#: Where the score's references live: per task id and split, the mean of the measure for
#: the random policy (score 0) and the best scripted one (score 1) on the task's fields.
SCORE_REFS_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "task_scores.json")


def score_refs() -> dict[str, Any]:
    """The references of the normalised score (:data:`SCORE_REFS_FILE`, written by
    ``benchmarks/score_refs.py``): ``{task id: {split: {"random", "scripted",
    "scripted_policy", "fields", "measure"}}}``; empty where the file is missing."""
    import json

    if not os.path.exists(SCORE_REFS_FILE):
        return {}
    with open(SCORE_REFS_FILE) as f:
        return json.load(f)["refs"]  # type: ignore[no-any-return]


def task_score(name: str, split: str | None, value: float | None) -> float | None:
    """The normalised score of one episode of task ``name`` on ``split`` whose score
    measure (:data:`SCORE_MEASURES`) is ``value``: 0 at the random policy's mean, 1 at
    the best scripted policy's, linear between and beyond (a policy better than every
    scripted one scores above 1). None where the task and split have no references or
    the episode no value."""
    t = ALL_TASKS[task_name(name)]
    ref = score_refs().get(t.id, {}).get(split or "")
    if ref is None or value is None:
        return None
    lo, hi = float(ref["random"]), float(ref["scripted"])
    return (float(value) - lo) / (hi - lo) if hi != lo else None


def splits_of(name: str) -> tuple[str, ...]:
    """The terrain splits task ``name`` runs on: ``("train", "test", "real")`` for the
    suite, ``("paper",)`` for a paper task."""
    return ("paper",) if ALL_TASKS[task_name(name)].terrain == "paper" else ("train", "test", "real")


def task_name(name: str) -> str:
    """The task's plain name from ``name`` or its versioned id (``gather_steep-v2``);
    ``ValueError`` for an unknown task or a version this release does not have."""
    if not isinstance(name, str):
        raise ValueError(f"a task name must be a string, got {name!r}")
    base, sep, ver = name.rpartition("-v")
    if sep and base in ALL_TASKS and ver.isdigit():
        t = ALL_TASKS[base]
        if int(ver) != t.version:
            raise ValueError(f"task {base!r} is at version {t.version} ({t.id}) in this release, not v{ver}; "
                             "install the release that has it to reproduce its numbers")
        return base
    if name not in ALL_TASKS:
        from undulating_marl.envs.scenarios import SCENARIO_ALIASES

        hint = (f"; the former scenario {name!r} is the task {SCENARIO_ALIASES[name]!r}"
                if name in SCENARIO_ALIASES else "")
        raise ValueError(f"unknown task {name!r}{hint}; known: {sorted(ALL_TASKS)} (or their ids: "
                         f"{', '.join(t.id for t in ALL_TASKS.values())})")
    return name


def _checked_overrides(t: Task, split: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """A task's overrides, with the deprecated kind-as-``task`` turned into ``kind`` and a
    ``terrain`` that cannot stand in for the split refused by name."""
    overrides = dict(overrides)
    if isinstance(overrides.get("task"), str):
        if "kind" in overrides:
            raise ValueError(f"task {t.name!r}: overrides task={overrides['task']!r} and kind={overrides['kind']!r} "
                             "both name the task kind; give kind= alone")
        import warnings

        from undulating_marl.core._validation import user_stacklevel

        kind = overrides.pop("task")
        if kind not in ("gathering", "mission"):
            raise ValueError(f"task {t.name!r}: override task={kind!r} is not a task kind ('gathering' or "
                             "'mission', given as kind=)")
        warnings.warn(f"task {t.name!r}: the override task={kind!r} (a task kind) is deprecated since 0.10.0 and "
                      f"will be refused in 1.0: give kind={kind!r}", FutureWarning, stacklevel=user_stacklevel())
        overrides["kind"] = kind
    if t.terrain == "splits" and "terrain" in overrides:
        from undulating_marl.core.splits import SPLITS
        from undulating_marl.core.terrain_bank import TerrainBank

        terrain = overrides["terrain"]
        if isinstance(terrain, str) and terrain in SPLITS:
            if terrain != split:
                raise ValueError(f"task {t.name!r}: terrain={terrain!r} contradicts split {split!r}; give the split "
                                 f"as the split (task_settings({t.name!r}, {terrain!r}), evaluate --split {terrain})")
        elif not isinstance(terrain, TerrainBank) and split != "real":
            raise ValueError(f"task {t.name!r}: terrain={terrain!r} replaces the {split} split, whose resets draw "
                             "fields by difficulty (the task's range), which only a bank of fields has. Put the "
                             "task's settings on your own terrain with split 'real' (no difficulty draw): "
                             f"task_settings({t.name!r}, 'real', terrain=...), or give a TerrainBank "
                             "(splits.crops_of)")
    return overrides


def task_settings(name: str, split: str | None = None, **overrides: Any) -> dict[str, Any]:
    """The env settings of task ``name`` on terrain ``split``, with ``overrides`` on top.
    A suite task's splits are ``"train"`` (the default), ``"test"`` and ``"real"``: on
    ``train`` and ``test`` resets draw among the fields at most as hard as the task;
    ``real`` has one difficulty for all. A paper task's only split is ``"paper"`` (the
    default hills)."""
    name = task_name(name)
    t = ALL_TASKS[name]
    splits = splits_of(name)
    split = splits[0] if split is None else split
    overrides = _checked_overrides(t, split, overrides)
    if split not in splits:
        raise ValueError(f"task {name!r} runs on split(s) {list(splits)}, not {split!r}"
                         + (" (a paper task is the paper's one field; its episodes differ by seed)"
                            if t.terrain == "paper" else ""))
    if t.terrain == "paper":
        settings = {**t.settings, **overrides}
        from undulating_marl.core.config import EnvConfig

        EnvConfig.from_settings(settings)
        return settings
    terrain_params: dict[str, Any] = ({"difficulty": t.difficulty, "min_difficulty": t.min_difficulty}
                                      if split != "real" else {})
    settings = {**t.settings, "terrain": split, "terrain_params": terrain_params, **overrides}
    from undulating_marl.core.config import EnvConfig

    EnvConfig.from_settings(settings)  # a bad override fails here, named
    return settings


def task_fields(name: str, split: str = "test", count: int | None = None) -> Any:
    """The field indices of task ``name`` on ``split``: every field of the split whose
    difficulty lies in the task's range (every crop of ``real``), in index order; with
    ``count``, that many of them spread evenly over the range (all when fewer). These are
    the fields the benchmark's tables and ``undulating-marl evaluate --task`` use."""
    import numpy as np

    from undulating_marl.core._validation import check_int
    from undulating_marl.core.splits import split_bank

    if ALL_TASKS[task_name(name)].terrain == "paper":
        raise ValueError(f"task {name!r} runs on the paper's one field: it has no fields to list (its episodes "
                         "differ by seed)")
    task_settings(name, split)  # the name and split, checked
    bank = split_bank(split)
    if split == "real":
        pool = np.arange(len(bank))
    else:
        t = TASKS[task_name(name)]
        pool = bank.pool(t.difficulty, t.min_difficulty)
    if count is None or len(pool) <= check_int("task_fields", "count", count, minimum=1):
        return pool
    return pool[np.round(np.linspace(0, len(pool) - 1, count)).astype(int)]


def make_task(name: str, split: str | None = None, render_mode: str | None = None, **overrides: Any) -> Any:
    """The PettingZoo env of task ``name`` on ``split``."""
    from undulating_marl.envs.parallel_env import FormationEnv

    return FormationEnv(render_mode=render_mode, **task_settings(name, split, **overrides))


def card(name: str) -> str:
    """The task's card as a Markdown table: agents, observations, actions, reward terms
    and weights, success, episode length, difficulty."""
    from undulating_marl.core import observations as obs_layout
    from undulating_marl.core.config import EnvConfig
    from undulating_marl.core.splits import difficulty_params

    t = ALL_TASKS[task_name(name)]
    cfg = EnvConfig.from_settings(task_settings(name))
    agents = "robots 1-9 (the leader is scripted)" if cfg.controlled == "followers" else "robots 0-9"
    sensing = ""
    if cfg.sensing_range is not None:
        sensing = f"; neighbours within {cfg.sensing_range:g} m, each lost with p = {cfg.sensing_dropout:g}"
    parts = ", ".join(f"{f.name}" for f in obs_layout.FIELDS
                      if (f.width != "patch" or cfg.heightmap_patch) and (f.width != "slots" or cfg.observed_slots)
                      and (f.width != "role" or cfg.observes_role))
    w = cfg.reward_weights.as_dict()
    dp, lo = difficulty_params(t.difficulty), difficulty_params(t.min_difficulty)
    rows = [
        ("task", f"`{t.id}` ({t.level}): {t.summary}"),
        ("agents", agents),
        ("observation", f"Box({cfg.obs_size},) float32 per agent: {parts} "
                        f"({cfg.n_neighbours} neighbours{sensing}"
                        + (f", {cfg.heightmap_patch} x {cfg.heightmap_patch} height patch" if cfg.heightmap_patch
                           else "")
                        + (f", all {cfg.observed_slots} slots, no own slot" if cfg.observed_slots else "")
                        + "); global `state()` of size " + str(cfg.state_size)),
        ("action", "Box(-1, 1, (2,)): forward speed and yaw rate as fractions of their limits"),
        ("reward", ", ".join(f"{k} {v:g}" for k, v in w.items())),
        ("success", t.success),
        ("episode", f"{cfg.max_cycles} steps of {cfg.sim.dt:g} s; an agent ends when it topples "
                    f"(topple='{cfg.topple}') or the task is done"),
        ("terrain", "the paper's default hills (14 Gaussian hills over 200 m x 200 m, -6 to 10 m): one field, "
                    "every seed draws new start poses" if t.terrain == "paper" else
                    f"train: procedural fields of difficulty {t.min_difficulty:g}-{t.difficulty:g} "
                    f"(99th-percentile slope {lo['steepness']:.0f}-{dp['steepness']:.0f} degrees); evaluated on the "
                    "frozen test fields of that range and on the real DEM crops"),
        ("scripted baseline", f"`{t.scripted}`"),
    ]
    return "\n".join(["| | |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows])
