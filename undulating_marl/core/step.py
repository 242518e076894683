"""The pure core step: ``step(state, actions, params) -> (state, StepResult)``.

Everything an environment does in one control step is here, as functions of an
immutable :class:`WorldState` (the B environments' robots, task, pose, step counts,
alive mask and the derived quantities every consumer needs: steering goals and each
robot's nearest neighbours) and :class:`Params` (what stays fixed between resets: the
config, the terrain in the simulation's frame, the task with its waypoints in that
frame). Nothing here keeps state or draws random numbers except :func:`initial_state`,
which takes the generator.

One step, in order (:func:`step`):

1. actions (already validated, see ``_actions``) are clipped and read by the robot
   model into (v, omega); with ``controlled="followers"`` the leader's column is the
   paper's leader law (``guidance.leader_law``);
2. the robots move (``robot.step_with_pose``; robots that have left their episode do
   not), the step counter advances, targets are reallocated and phases advance
   (``task.advance_task``, one compiled pass with the steering goals and distances to go);
3. the reward terms of the registry (``rewards``) are computed for robots alive before
   the step, and weighted into rewards;
4. episode bookkeeping: terminated / truncated are True on the step a robot's episode
   ends, only for robots alive before it; ``alive`` drops them, ``terminated`` remembers
   termination; with ``controlled="followers"`` the scripted leader leaves with the
   last agent;
5. the new state's goals, neighbours and observations.

:class:`undulating_marl.core.world.World` holds one state and calls these; every env
(PettingZoo, vector, SB3, Gymnasium) goes through ``World.advance``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from undulating_marl.core import _kernels, _step_kernels, rewards
from undulating_marl.core import observations as obs_layout
from undulating_marl.core._validation import check_field_indices
from undulating_marl.core.config import DISCRETE_ACTIONS, EnvConfig
from undulating_marl.core.formation import Formation
from undulating_marl.core.guidance import leader_law, progress_potential, steering_goals
from undulating_marl.core.rewards import (
    REWARD_TERMS,
    TermInputs,
    compute_terms,
)
from undulating_marl.core.robot import (
    Pose,
    RobotConfig,
    RobotState,
    SimConfig,
    init_state,
    pose,
    step_with_pose,
)
from undulating_marl.core.starts import sample_starts
from undulating_marl.core.task import DONE, TaskConfig, TaskState, advance_task, init_task
from undulating_marl.core.terrain import Terrain, local_frame
from undulating_marl.core.terrain_bank import TerrainBank

__all__ = ["Params", "WorldState", "StepResult", "make_params", "terrain_of", "initial_state", "merge", "step",
           "observe", "global_state", "measures", "clip_actions"]


@dataclasses.dataclass(frozen=True)
class Params:
    """What a step needs besides the state; fixed between resets (a redrawn terrain
    makes new Params, see :func:`make_params`)."""

    config: EnvConfig
    """The settings."""
    terrain: Terrain | TerrainBank
    """The terrain in the simulation's frame: the map moved so that its bounds are
    centred on (0, 0); or a bank of fields, one per environment (see :func:`terrain_of`)."""
    origin: tuple[float, float]
    """The map point (float64) that is the simulation's (0, 0): map = local + origin."""
    task: TaskConfig
    """The task, its waypoints in the simulation's frame."""
    weights32: np.ndarray
    """The reward weights, float32, in :attr:`term_names` order."""
    difficulty: float = 1.0
    """With a bank: resets draw among the fields of difficulty at most this (the
    curriculum knob, ``World.set_difficulty``)."""
    min_difficulty: float = 0.0
    """With a bank: ... and at least this (``terrain_params['min_difficulty']``)."""

    @property
    def term_names(self) -> tuple[str, ...]:
        """The reward terms of every step, in the rows' order: the built-in terms, then
        the user terms the config's ``reward_weights`` name."""
        return self.config.reward_weights.names  # type: ignore[no-any-return]

    @property
    def sim(self) -> SimConfig:
        return self.config.sim  # type: ignore[no-any-return]

    @property
    def robot(self) -> RobotConfig:
        return self.config.robot  # type: ignore[no-any-return]

    @property
    def formation(self) -> Formation:
        return self.config.formation_obj  # type: ignore[attr-defined,no-any-return]

    @property
    def neighbours(self) -> int:
        """K of each state's neighbour lists: ``n_neighbours`` (at least 1) capped at n - 1."""
        return min(max(self.config.n_neighbours, 1), self.config.n_robots - 1)


def check_waypoints_on_map(task: TaskConfig, bounds: Any) -> None:
    """``ValueError`` naming the first waypoint of a mission that lies off the map
    (``bounds``, map coordinates): the leader would drive off the terrain."""
    wp = task.route if task.waypoints is not None else task.route + np.asarray(bounds.center)  # the default: centred
    off = ~((wp[:, 0] >= bounds.xmin) & (wp[:, 0] <= bounds.xmax) & (wp[:, 1] >= bounds.ymin)
            & (wp[:, 1] <= bounds.ymax))
    if off.any():
        i = int(np.flatnonzero(off)[0])
        given = "waypoints" if task.waypoints is not None else "the default route (8 on a 40 m circle)"
        raise ValueError(
            f"TaskConfig.waypoints: waypoint {i} of {given} at ({wp[i, 0]:.6g}, {wp[i, 1]:.6g}) lies off the map, "
            f"x in [{bounds.xmin:.6g}, {bounds.xmax:.6g}], y in [{bounds.ymin:.6g}, {bounds.ymax:.6g}] "
            f"({int(off.sum())} of {len(wp)} off it). Waypoints are in the map's coordinates: a heightmap loaded "
            "with scale s has its file's coordinates times s (GeoTIFF UTM metres x s)")


def make_params(config: EnvConfig, terrain: Terrain | None = None) -> Params:
    """Params of ``config`` on ``terrain`` (map coordinates; default the config's own).
    Waypoints given in map coordinates move into the simulation's frame with the map
    (only the construction-time terrain's centre counts; the default circle is already
    around the map's centre)."""
    first: Terrain | TerrainBank = config.terrain_obj  # type: ignore[attr-defined]
    local, origin = local_frame(first if terrain is None else terrain)
    task: TaskConfig = config.task
    if task.kind == "mission":
        check_waypoints_on_map(task, first.bounds)
    if task.waypoints is None:
        task = dataclasses.replace(task, waypoints=task.route)
    elif first.bounds.center != (0.0, 0.0):
        task = dataclasses.replace(task, waypoints=task.waypoints - np.asarray(first.bounds.center))
    w = config.reward_weights.as_dict()
    # float32 weights for the compiled sum: numpy rounds a Python float so against a float32 term
    weights32 = np.array([w[k] for k in config.reward_weights.names], dtype=np.float32)
    return Params(config=config, terrain=local, origin=origin, task=task, weights32=weights32,
                  difficulty=config.difficulty,
                  min_difficulty=float((config.terrain_params or {}).get("min_difficulty", 0.0)))


def terrain_of(params: Params, field: np.ndarray) -> Terrain:
    """The terrain of environments with bank fields ``field`` (B,): the bank's view, or
    the one terrain where there is no bank."""
    t = params.terrain
    return t.select(field) if isinstance(t, TerrainBank) else t


@dataclasses.dataclass(frozen=True)
class WorldState:
    """The state of B environments of n robots. Immutable by convention: every function
    here returns a new one and never writes into the arrays of its input."""

    robots: RobotState
    task: TaskState
    pose: Pose
    """The robots' pose (pitch, roll, theta, margin, toppled), computed with the step."""
    steps: np.ndarray
    """(B,) int64 steps since each environment's reset."""
    alive: np.ndarray
    """(B, n) bool: robots still in their episode."""
    terminated: np.ndarray
    """(B, n) bool: robots whose episode ended by termination (not the time limit)."""
    terms: np.ndarray
    """(terms, B, n) float32: the reward terms of the step that led here, in
    ``Params.term_names`` order (zeros after a reset)."""
    goals: np.ndarray
    """(B, n, 2): every robot's steering goal (``guidance.steering_goals``)."""
    potential: np.ndarray
    """(B, n): every robot's distance still to go (``guidance.progress_potential``)."""
    potential_start: np.ndarray
    """(B, n): every robot's distance still to go at its episode's start (a toppled robot
    gives back the progress it was paid, see ``rewards``)."""
    near: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    """(order, rx, ry, d2), each (B, n, K) with K = :attr:`Params.neighbours`: every
    robot's K nearest others (nearest first, ties by lower index), their offsets
    x_j - x_i, y_j - y_i and squared distances."""
    field: np.ndarray
    """(B,) int64: each environment's field of the terrain bank (0 without a bank)."""
    key: np.ndarray
    """(B,) uint64: each episode's key for the sensing dropout (0 without dropout)."""


@dataclasses.dataclass(frozen=True)
class StepResult:
    """What one :func:`step` returns beside the new state, each (B, n) but ``obs``."""

    obs: np.ndarray
    """(B, n, obs_size) float32 observations of the new state (a fresh array)."""
    rewards: np.ndarray
    """float32 weighted sum of the terms."""
    terminated: np.ndarray
    """True on the step a robot's episode ended by termination (robots alive before it only)."""
    truncated: np.ndarray
    """True on the step a robot's episode hit ``max_cycles``."""
    was_alive: np.ndarray
    """The alive mask before the step."""


# ---------------------------------------------------------------------- derived parts
# Module-level so that tests/reference/numpy_routes.py can swap each for its reference.


def _nearest(pos: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return _kernels.nearest_from_positions(pos, k)


def _advance_task(task: TaskState, pos: np.ndarray, psi: np.ndarray, params: Params,
                  steps: np.ndarray) -> tuple[TaskState, dict[str, np.ndarray]]:
    return advance_task(task, pos, psi, params.formation, params.task, steps)


def _derived(robots: RobotState, task: TaskState, params: Params) -> dict[str, Any]:
    """The state's derived fields: steering goals, distances to go, neighbour lists."""
    return {"goals": steering_goals(robots, task, params.task)[0],
            "potential": progress_potential(robots, task, params.task),
            "near": _nearest(robots.pos, params.neighbours)}


def _compiled_terms(inputs: TermInputs, pose_after: Pose, alive: np.ndarray, out: np.ndarray,
                   names: tuple[str, ...]) -> list[int]:
    """The terms of ``names`` that have a compiled form (``rewards.COMPILED_FORMS``: every
    built-in one, and user terms registered with one), in one kernel, into their rows of
    ``out``. Returns the rows it left for the others."""
    forms = rewards.COMPILED_FORMS  # read at each step: a term registered later is seen
    rows = tuple(i for i, k in enumerate(names) if k in forms)
    if rows:
        _step_kernels.reward_terms(
            tuple(names[i] for i in rows), rows, inputs.slot_distance, inputs.potential_before,
            inputs.potential_after, inputs.potential_start, pose_after, inputs.toppled_before, inputs.topple_ends,
            inputs.phase_after, inputs.phase_before, DONE, inputs.collision, inputs.effort, inputs.z_before,
            inputs.z_after, alive, out)
        for i in rows:  # a user's compiled form is held to what its numpy form is held to
            if names[i] not in REWARD_TERMS and not np.isfinite(out[i]).all():
                raise ValueError(f"user reward term {names[i]!r} (its compiled form) returned a NaN or an infinite "
                                 "value, or one beyond float32's range; a reward must be finite")
    return [i for i in range(len(names)) if i not in rows]


def _combine(block: np.ndarray, params: Params) -> np.ndarray:
    return _step_kernels.combine(block, params.weights32)


def _done_flags(robots: RobotState, task: TaskState, steps: np.ndarray,
                params: Params) -> tuple[np.ndarray, np.ndarray]:
    cfg = params.config
    return _step_kernels.done_flags(task.phase, DONE, robots.toppled, robots.out_of_bounds,
                                    cfg.topple == "terminate", params.sim.boundary == "terminate", steps,
                                    cfg.max_cycles)


def _observe_parts(state: WorldState, params: Params) -> np.ndarray:
    """Every part of the observation but the height patch (compiled)."""
    return _step_kernels.observations(state, params.config)


# ---------------------------------------------------------------------- reset


def initial_state(rng: np.random.Generator, params: Params, count: int,
                  fields: np.ndarray | None = None) -> WorldState:
    """``count`` fresh environments: with a bank, each one's field (``fields``, or drawn
    from ``rng`` among those of difficulty at most ``params.difficulty``), then start
    poses drawn from ``rng`` (``starts``), the task's first allocation, step 0, everyone
    alive, zero terms."""
    cfg = params.config
    bank = params.terrain if isinstance(params.terrain, TerrainBank) else None
    if fields is not None:
        if bank is None:
            raise ValueError("fields can only be chosen with a terrain bank or split")
        field = check_field_indices("fields", fields, count, len(bank))
    else:
        field = (bank.choose(rng, count, params.difficulty, params.min_difficulty) if bank is not None
                 else np.zeros(count, np.int64))
    # drawn only where used, so that other configs keep their random streams
    key = (rng.integers(0, 2**63, size=count, dtype=np.int64).astype(np.uint64) if cfg.sensing_dropout > 0
           else np.zeros(count, np.uint64))
    terrain = terrain_of(params, field)
    pos, psi = sample_starts(rng, count, cfg.n_robots, terrain, params.robot, params.sim,
                             cfg.start_spread, cfg.start_margin)
    robots = init_state(pos, psi, terrain, params.sim)
    task = init_task(robots.pos, robots.psi, params.formation, params.task)
    shape = (count, cfg.n_robots)
    derived = _derived(robots, task, params)
    return WorldState(robots=robots, task=task, pose=pose(robots, params.robot),
                      steps=np.zeros(count, dtype=np.int64), alive=np.ones(shape, dtype=bool),
                      terminated=np.zeros(shape, dtype=bool),
                      terms=np.zeros((len(params.term_names),) + shape, dtype=np.float32), field=field, key=key,
                      potential_start=derived["potential"], **derived)


def merge(old: WorldState, fresh: WorldState, envs: np.ndarray) -> WorldState:
    """``old`` with the environments ``envs`` (indices) replaced by ``fresh``'s rows."""

    def put(a: np.ndarray, b: np.ndarray, axis: int = 0) -> np.ndarray:
        out = a.copy()
        if axis == 0:
            out[envs] = b
        else:
            out[:, envs] = b
        return out

    def rows(a: Any, b: Any) -> Any:
        return type(a)(**{f.name: put(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)})

    return WorldState(robots=rows(old.robots, fresh.robots), task=rows(old.task, fresh.task),
                      pose=rows(old.pose, fresh.pose), steps=put(old.steps, fresh.steps),
                      alive=put(old.alive, fresh.alive), terminated=put(old.terminated, fresh.terminated),
                      terms=put(old.terms, fresh.terms, axis=1), goals=put(old.goals, fresh.goals),
                      potential=put(old.potential, fresh.potential),
                      potential_start=put(old.potential_start, fresh.potential_start), field=put(old.field, fresh.field),
                      key=put(old.key, fresh.key),
                      near=tuple(put(a, b) for a, b in zip(old.near, fresh.near, strict=True)))  # type: ignore[arg-type]


# ---------------------------------------------------------------------- step


def clip_actions(actions: np.ndarray, config: EnvConfig) -> np.ndarray:
    """Actions as (B, n, 2) fractions of (v_max, omega_max) in [-1, 1]: continuous ones
    clipped, discrete ones looked up in ``DISCRETE_ACTIONS``."""
    if config.action_type == "discrete":
        return DISCRETE_ACTIONS[actions]
    return np.minimum(np.maximum(actions, -1.0), 1.0)


def step(state: WorldState, actions: np.ndarray, params: Params) -> tuple[WorldState, StepResult]:
    """One control step of every environment (see the module docstring for the order).

    ``actions`` are validated policy actions: (B, n, 2) fractions of (v_max, omega_max)
    (clipped to [-1, 1] here) or (B, n) discrete indices. The control term is half the
    squared norm of the clipped action. A robot that has left its episode is frozen and
    earns 0 until its environment is reset (:func:`merge` of an :func:`initial_state`).
    """
    cfg = params.config
    a = clip_actions(actions, cfg)
    effort = 0.5 * (a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1])
    v, omega = cfg.robot_model.commands(a, params.robot)
    robots, task, was_alive = state.robots, state.task, state.alive
    if cfg.controlled == "followers":
        lv, lw = leader_law(robots, task, params.task, params.robot, params.sim, goals=state.goals)
        v = np.array(v, dtype=lv.dtype, copy=True)
        omega = np.array(omega, dtype=lw.dtype, copy=True)
        v[:, 0], omega[:, 0] = lv, lw
    new, p = step_with_pose(robots, v, omega, terrain_of(params, state.field), params.robot, params.sim,
                            active=was_alive)
    steps = state.steps + 1
    new_task, of_task = _advance_task(task, new.pos, new.psi, params, steps)
    near = _nearest(new.pos, params.neighbours)
    derived = {"goals": of_task["goals"], "potential": of_task["potential"], "near": near}
    thr = (2.0 * params.robot.body_radius) ** 2
    # with self-allocation every follower's formation term is the team's
    slot_distance = of_task["slot_distance"]
    inputs = TermInputs(goals_before=state.goals, pos_before=robots.pos, pos_after=new.pos, z_before=robots.z,
                        z_after=new.z, slot_distance=slot_distance, potential_before=state.potential,
                        potential_after=derived["potential"], potential_start=state.potential_start,
                        theta=p.theta, margin=p.margin,
                        toppled_before=robots.toppled, topple_ends=cfg.topple == "terminate",
                        phase_before=task.phase, phase_after=new_task.phase, done_phase=DONE,
                        collision=near[3][..., 0] < thr,  # nearest other within the radius <=> any other
                        effort=effort)
    # One fresh float32 block (terms, B, n) per step; each term is a row of it,
    # computed in the state's dtype and rounded once to float32 on the way in.
    names = params.term_names
    block = np.empty((len(names),) + was_alive.shape, dtype=np.float32)
    rest = _compiled_terms(inputs, p, was_alive, block, names)
    if rest:  # terms without a compiled form: their numpy functions, row by row
        alive_f = was_alive.astype(np.float32) if not was_alive.all() else np.float32(1.0)
        for i in rest:
            compute_terms(inputs, alive_f, block[i:i + 1], names[i:i + 1])
    rewards = _combine(block, params)
    term, trunc = _done_flags(new, new_task, steps, params)
    term &= was_alive
    trunc &= was_alive
    alive = was_alive & ~(term | trunc)
    if cfg.controlled == "followers":
        alive[:, 0] &= alive[:, 1:].any(axis=1)
    out = WorldState(robots=new, task=new_task, pose=p, steps=steps, alive=alive,
                     terminated=state.terminated | term, terms=block, field=state.field,
                     key=state.key, potential_start=state.potential_start, **derived)
    return out, StepResult(obs=observe(out, params), rewards=rewards, terminated=term, truncated=trunc,
                           was_alive=was_alive)


# ---------------------------------------------------------------------- reading a state


def observe(state: WorldState, params: Params) -> np.ndarray:
    """(B, n, obs_size) float32 observations, laid out by :mod:`undulating_marl.core.observations`.
    A new array on every call."""
    cfg = params.config
    if params.task.self_allocation:  # no follower is told its slot: its goal is itself
        goals = state.goals.copy()
        goals[:, 1:] = state.robots.pos[:, 1:]
        out = _observe_parts(dataclasses.replace(state, goals=goals), params)
        r = state.robots
        _slot_kernel(r.pos, r.psi, state.task.targets[:, 1:], cfg.obs_scale, cfg.obs_size - 2 * cfg.observed_slots,
                     out)
    else:
        out = _observe_parts(state, params)
    if cfg.n_neighbours and (cfg.sensing_range is not None or cfg.sensing_dropout > 0):
        _sensing_kernel(out, state, params)
    col = obs_layout.FIXED + 3 * cfg.n_neighbours
    if cfg.heightmap_patch:
        r = state.robots
        fw, rt = _patch_offsets(cfg)
        if not _step_kernels.height_patch(r.pos, r.psi, r.z, terrain_of(params, state.field), fw, rt, col, out):
            out[..., col:col + fw.size] = height_patch(state, params, np.cos(r.psi), np.sin(r.psi))
    if cfg.observes_role:  # after the patch, before the slots
        role = col + cfg.heightmap_patch * cfg.heightmap_patch
        out[..., role] = 0.0
        out[:, 0, role] = 1.0
    return out


def _sensing_kernel(out: np.ndarray, state: WorldState, params: Params) -> None:
    cfg = params.config
    kk = min(cfg.n_neighbours, cfg.n_robots - 1)
    _step_kernels.limit_sensing(state.near[0], state.near[3], state.key, state.steps, kk, cfg.sensing_range,
                                cfg.sensing_dropout, obs_layout.FIXED, out)


def _slot_kernel(pos: np.ndarray, psi: np.ndarray, slots: np.ndarray, obs_scale: float, col: int,
                 out: np.ndarray) -> None:
    _step_kernels.slot_block(pos, psi, slots, obs_scale, col, out)


def _patch_offsets(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(ahead, right) offsets (m) of the height patch's points, row-major, rows ahead first."""
    return _offsets_of(cfg.heightmap_patch, cfg.patch_spacing)


@functools.lru_cache(maxsize=16)
def _offsets_of(m: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_patch_offsets` of an m x m patch, made once per (m, spacing): every
    observation asks for them (read-only)."""
    g = (np.arange(m) - 0.5 * (m - 1)) * spacing
    fw, rt = np.meshgrid(g[::-1], g, indexing="ij")
    fw, rt = fw.ravel(), rt.ravel()
    fw.setflags(write=False)
    rt.setflags(write=False)
    return fw, rt


def height_patch(state: WorldState, params: Params, c: np.ndarray, sn: np.ndarray) -> np.ndarray:
    """(B, n, m * m) float32: the egocentric height patch, tanh(dz / 2 m), rows ahead first
    (the route for terrains without a compiled form; ``_step_kernels.height_patch`` is
    the compiled one)."""
    r = state.robots
    fw, rt = _patch_offsets(params.config)
    x = r.pos[..., 0:1] + fw * c[..., None] + rt * sn[..., None]
    y = r.pos[..., 1:2] + fw * sn[..., None] - rt * c[..., None]
    terrain = terrain_of(params, state.field)
    x, y = terrain.bounds.clip(x, y)
    z = terrain.height(x.astype(r.pos.dtype), y.astype(r.pos.dtype))
    return np.tanh((z - r.z[..., None]) / 2.0).astype(np.float32)  # type: ignore[no-any-return]


_PHASE_ONE_HOT = np.eye(3, dtype=np.float32)


def global_state(state: WorldState, params: Params) -> np.ndarray:
    """(B, state_size) float32 global state for centralised critics.

    Per robot: x, y scaled to [-1, 1] over the bounds, cos psi, sin psi, v / v_max,
    omega / omega_max, theta, margin, target offset tanh(dx / s), tanh(dy / s);
    then the phase one-hot and the current waypoint scaled to [-1, 1].
    """
    r, b, s, p = state.robots, params.terrain.bounds, params.config.obs_scale, state.pose
    batch = r.psi.shape[0]
    sx = 2.0 / (b.xmax - b.xmin)
    sy = 2.0 / (b.ymax - b.ymin)
    d = state.task.targets - r.pos
    per = np.stack([
        (r.pos[..., 0] - b.xmin) * sx - 1.0, (r.pos[..., 1] - b.ymin) * sy - 1.0,
        np.cos(r.psi), np.sin(r.psi), r.v / params.robot.v_max, r.omega / params.robot.omega_max,
        p.theta, p.margin, np.tanh(d[..., 0] / s), np.tanh(d[..., 1] / s),
    ], axis=-1).reshape(batch, -1)
    wp = params.task.route[state.task.waypoint]
    wps = np.clip(np.stack([(wp[:, 0] - b.xmin) * sx - 1.0, (wp[:, 1] - b.ymin) * sy - 1.0], -1), -1, 1)
    phase = _PHASE_ONE_HOT[state.task.phase]
    return np.concatenate([np.clip(per, -1.0, 1.0), phase, wps], axis=-1).astype(np.float32)


def measures(state: WorldState, params: Params | None = None) -> dict[str, np.ndarray]:
    """Team measures per environment (B,), float64: P(k) (sum of slot distances, m),
    Q(k) (smallest distance between two robots, m), phase and waypoint; with a terrain
    bank also ``field``, the environment's field index (int64)."""
    out = {
        "P": state.task.distances.sum(-1).astype(np.float64),
        "Q": np.sqrt(state.near[3][..., 0].min(axis=-1)).astype(np.float64),
        "phase": state.task.phase.astype(np.float64),
        "waypoint": state.task.waypoint.astype(np.float64),
    }
    if params is not None and isinstance(params.terrain, TerrainBank):
        out["field"] = state.field.astype(np.int64)
    return out
