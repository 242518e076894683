"""The batched world: B environments of n robots, stepped as one array operation.

:class:`World` owns the terrain, the robot states, the task state and the random
generator, and produces observations, the global state, reward terms and done flags.
The PettingZoo env is a World with B = 1 plus dict plumbing; the vectorised env uses
the same class with B > 1. The physics comes from :mod:`undulating_marl.robot` only.

Observation of one robot (float32, all bounded; ``s`` = ``EnvConfig.obs_scale`` metres):

=========  ==============================================================  ==========
index      quantity                                                        bounds
=========  ==============================================================  ==========
0          own speed v / v_max                                             [-1, 1]
1          own yaw rate omega / omega_max                                  [-1, 1]
2, 3       direction to own steering goal in the body frame (cos, sin)     [-1, 1]
4          distance to own steering goal, tanh(d / s)                      [0, 1]
5          pitch (rad, + nose up)                                          [-pi/2, pi/2]
6          roll (rad, + right side down)                                   [-pi/2, pi/2]
7          theta (the paper's tilt)                                        [0, 1]
8          stability margin (1 flat, 0 tipping)                            [-1, 1]
9, 10      terrain slope along heading / to the right, atan (rad)          [-pi/2, pi/2]
11, 12     leader position in the body frame, tanh(x / s)                  [-1, 1]
13, 14     leader heading relative to own (cos, sin)                       [-1, 1]
15 - 17    phase one-hot (gathering, path following, done)                 [0, 1]
18 + 3k    k-th nearest neighbour: forward, right (tanh(. / s)), present   [-1, 1]
...        optional egocentric heightmap patch, tanh(dz / 2 m), row-major   [-1, 1]
=========  ==============================================================  ==========

The steering goal is the allocated slot for a follower, the current waypoint for the
leader in the mission task (its own position, i.e. distance 0, when gathering).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl._validation import (
    check_bool,
    check_choice,
    check_int,
    check_positive,
    from_mapping,
    set_field,
)
from undulating_marl.controller import CONTROLLER_VARIANTS, control, steering_goals
from undulating_marl.formation import Formation, collision_pairs, make_formation, pairwise_distances
from undulating_marl.rewards import REWARD_TERMS, RewardWeights, combine
from undulating_marl.robot import RobotConfig, RobotState, SimConfig, init_state, pose, step
from undulating_marl.task import DONE, TaskConfig, TaskState, init_task, update_task
from undulating_marl.terrain import DEFAULT_BOUNDS, GaussianHillsTerrain, Terrain, make_terrain

__all__ = ["EnvConfig", "World", "DISCRETE_ACTIONS"]

#: Discrete action k -> (v, omega) as fractions of (v_max, omega_max).
DISCRETE_ACTIONS = np.array(
    [[v, w] for v in (0.0, 0.5, 1.0) for w in (-1.0, 0.0, 1.0)], dtype=np.float32
)


def _default_terrain() -> Terrain:
    return GaussianHillsTerrain.random(seed=0, n_hills=14, bounds=DEFAULT_BOUNDS)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Every setting of the environment. Unknown keyword arguments raise ``ValueError``.

    ``terrain`` is a kind name (see ``terrain.TERRAIN_KINDS``) with ``terrain_params``,
    a :class:`Terrain`, a 2-D heightmap array or a ``.npy``/``.npz`` path.
    """

    n_robots: int = 10
    formation: Any = "paper"
    """Formation name (``formation.FORMATION_KINDS``), (n, 2) array or Formation."""
    formation_spacing: float = 10.0
    terrain: Any = None
    """None: 14 seeded Gaussian hills over [-100, 100]^2 m (heights -6..10 m)."""
    terrain_params: Mapping[str, Any] | None = None
    terrain_randomize: bool = False
    """Redraw a procedural/hills terrain from the episode's seed at every reset."""
    task: str = "gathering"
    waypoints: Any = None
    allocation: str = "swap"
    formation_tolerance: float = 1.0
    waypoint_radius: float = 3.0
    controlled: str = "all"
    """``"all"`` robots are agents, or ``"followers"`` (the leader runs the paper's law)."""
    action_type: str = "continuous"
    dt: float = 1.2
    substeps: int = 1
    max_cycles: int = 500
    topple: str = "terminate"
    """A toppled robot ends its agent's episode (``"terminate"``) or is only penalised
    and keeps driving (``"penalty"``)."""
    boundary: str = "clip"
    start_spread: float = 60.0
    """Side (m) of the square, centred on the field, where robots start."""
    n_neighbours: int = 4
    obs_scale: float = 20.0
    heightmap_patch: int = 0
    """Side (cells) of an egocentric height patch in the observation; 0 for none."""
    patch_spacing: float = 2.0
    reward_weights: Any = None
    robot: Any = None
    """A RobotConfig or a mapping of its fields."""
    dtype: str = "float32"

    def __post_init__(self) -> None:
        check_int("EnvConfig", "n_robots", self.n_robots, minimum=2)
        set_field(self, "formation_spacing",
                  check_positive("EnvConfig", "formation_spacing", self.formation_spacing))
        check_bool("EnvConfig", "terrain_randomize", self.terrain_randomize)
        check_choice("EnvConfig", "task", self.task, ("gathering", "mission"))
        check_choice("EnvConfig", "controlled", self.controlled, ("all", "followers"))
        check_choice("EnvConfig", "action_type", self.action_type, ("continuous", "discrete"))
        check_int("EnvConfig", "max_cycles", self.max_cycles, minimum=1)
        check_choice("EnvConfig", "topple", self.topple, ("terminate", "penalty"))
        set_field(self, "start_spread", check_positive("EnvConfig", "start_spread", self.start_spread))
        check_int("EnvConfig", "n_neighbours", self.n_neighbours, minimum=0)
        set_field(self, "obs_scale", check_positive("EnvConfig", "obs_scale", self.obs_scale))
        check_int("EnvConfig", "heightmap_patch", self.heightmap_patch, minimum=0)
        set_field(self, "patch_spacing", check_positive("EnvConfig", "patch_spacing", self.patch_spacing))
        set_field(self, "reward_weights", RewardWeights.from_any(self.reward_weights))
        if self.robot is None:
            set_field(self, "robot", RobotConfig())
        elif isinstance(self.robot, Mapping):
            set_field(self, "robot", from_mapping(RobotConfig, self.robot))
        elif not isinstance(self.robot, RobotConfig):
            raise ValueError(f"EnvConfig.robot must be a RobotConfig or a mapping, got {self.robot!r}")
        if self.terrain_params is not None and not isinstance(self.terrain_params, Mapping):
            raise ValueError(f"EnvConfig.terrain_params must be a mapping, got {self.terrain_params!r}")
        # Built here so that every bad value fails at construction, naming its field.
        set_field(self, "sim", SimConfig(dt=self.dt, substeps=self.substeps, boundary=self.boundary,
                                         dtype=self.dtype, freeze_toppled=self.topple == "terminate"))
        set_field(self, "task_config", TaskConfig(kind=self.task, allocation=self.allocation,
                                                  formation_tolerance=self.formation_tolerance,
                                                  waypoint_radius=self.waypoint_radius,
                                                  waypoints=self.waypoints))
        set_field(self, "formation_obj", make_formation(self.formation, self.n_robots, self.formation_spacing))
        set_field(self, "terrain_obj", self.build_terrain(None))

    def build_terrain(self, seed: int | None) -> Terrain:
        """The terrain; with ``seed`` and ``terrain_randomize``, a fresh seeded draw."""
        if self.terrain is None:
            if seed is not None and self.terrain_randomize:
                return GaussianHillsTerrain.random(seed=seed, n_hills=14, bounds=DEFAULT_BOUNDS)
            return _default_terrain()
        params = dict(self.terrain_params or {})
        if seed is not None and self.terrain_randomize:
            if self.terrain == "procedural":
                params["seed"] = seed
            elif self.terrain == "hills":
                return GaussianHillsTerrain.random(seed=seed, **params)
        return make_terrain(self.terrain, params)

    @property
    def obs_size(self) -> int:
        return 18 + 3 * self.n_neighbours + self.heightmap_patch ** 2

    @property
    def state_size(self) -> int:
        return 10 * self.n_robots + 3 + 2


class World:
    """B environments of one config, stepped together. See the module docstring."""

    def __init__(self, config: EnvConfig, batch: int = 1):
        self.config = config
        self.batch = check_int("World", "batch", batch, minimum=1)
        self.terrain: Terrain = config.terrain_obj  # type: ignore[attr-defined]
        self.formation: Formation = config.formation_obj  # type: ignore[attr-defined]
        self.sim: SimConfig = config.sim  # type: ignore[attr-defined]
        self.task_cfg: TaskConfig = config.task_config  # type: ignore[attr-defined]
        self.robot_cfg: RobotConfig = config.robot
        self.weights = config.reward_weights.as_dict()
        self.n = config.n_robots
        self.rng = np.random.default_rng()
        self.robots: RobotState | None = None
        self.task: TaskState | None = None
        self.steps = np.zeros(batch, dtype=np.int64)
        self.alive = np.ones((batch, self.n), dtype=bool)
        self._leader_law = CONTROLLER_VARIANTS["paper_no_tilt"]
        self.last_terms: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------------ reset
    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def _start_poses(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Random start poses in the start square, at least 3 body radii apart."""
        cx, cy = self.terrain.bounds.center
        half = 0.5 * min(self.config.start_spread, *self.terrain.bounds.size)
        min_d = 3.0 * self.robot_cfg.body_radius
        pos = np.empty((count, self.n, 2))
        for b in range(count):
            pts: list[np.ndarray] = []
            for _ in range(1000 * self.n):  # capped rejection sampling
                p = self.rng.uniform(-half, half, 2) + (cx, cy)
                if all(np.hypot(*(p - q)) >= min_d for q in pts):
                    pts.append(p)
                    if len(pts) == self.n:
                        break
            if len(pts) < self.n:
                raise ValueError(
                    f"cannot place {self.n} robots {min_d} m apart in a {2 * half} m square; "
                    "raise start_spread"
                )
            pos[b] = pts
        psi = self.rng.uniform(-np.pi, np.pi, (count, self.n))
        return pos, psi

    def reset(self, seed: int | None = None, envs: np.ndarray | None = None) -> None:
        """Reset all environments, or only those in the boolean mask ``envs``."""
        if seed is not None:
            self.seed(seed)
        if self.config.terrain_randomize:
            self.terrain = self.config.build_terrain(int(self.rng.integers(2**31)))
        idx = np.arange(self.batch) if envs is None else np.flatnonzero(envs)
        pos, psi = self._start_poses(len(idx))
        fresh = init_state(pos, psi, self.terrain, self.sim)
        fresh_task = init_task(fresh.pos, fresh.psi, self.formation, self.task_cfg)
        if self.robots is None or envs is None:
            self.robots, self.task = fresh, fresh_task
        else:
            self.robots = _scatter(self.robots, fresh, idx)
            self.task = _scatter(self.task, fresh_task, idx)
        self.steps[idx] = 0
        self.alive[idx] = True
        zeros = np.zeros((self.batch, self.n), dtype=np.float32)
        if not self.last_terms:
            self.last_terms = {k: zeros.copy() for k in REWARD_TERMS}
        else:
            for k in REWARD_TERMS:
                self.last_terms[k][idx] = 0.0

    # ------------------------------------------------------------------ step
    def scale_actions(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Policy actions (B, n, 2) in [-1, 1] (clipped) or (B, n) discrete -> (v, omega)."""
        if self.config.action_type == "discrete":
            a = DISCRETE_ACTIONS[actions]
        else:
            a = np.clip(actions, -1.0, 1.0)
        return a[..., 0] * self.robot_cfg.v_max, a[..., 1] * self.robot_cfg.omega_max

    def step(self, v: np.ndarray, omega: np.ndarray, effort: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every environment one control step under commands (B, n).

        ``effort`` (B, n) is the control term of the scaled action. When
        ``controlled == "followers"`` column 0 of v/omega is replaced by the leader law.
        Returns the reward terms; done flags are read with :meth:`done_flags`.
        """
        assert self.robots is not None and self.task is not None, "reset first"
        robots, task = self.robots, self.task
        if self.config.controlled == "followers":
            lv, lw = control(robots, task, self.terrain, self.robot_cfg, self.sim, self.task_cfg,
                             self._leader_law)
            v = v.copy()
            omega = omega.copy()
            v[:, 0], omega[:, 0] = lv[:, 0], lw[:, 0]
        goals_before, _ = steering_goals(robots, task, self.task_cfg)
        dist_before = np.sqrt(((goals_before - robots.pos) ** 2).sum(-1))
        new = step(robots, v, omega, self.terrain, self.robot_cfg, self.sim, active=self.alive)
        self.steps += 1
        new_task = update_task(task, new.pos, new.psi, self.formation, self.task_cfg, self.steps)
        p = pose(new, self.robot_cfg)
        dist_after = np.sqrt(((goals_before - new.pos) ** 2).sum(-1))
        was_toppled = robots.toppled
        terms = {
            "formation": new_task.distances.astype(np.float32),
            "progress": (dist_before - dist_after).astype(np.float32),
            "tilt": p.theta.astype(np.float32),
            "collision": collision_pairs(new.pos, self.robot_cfg.body_radius).any(-1).astype(np.float32),
            "toppled": (p.margin < 0) & (~was_toppled if self.config.topple == "terminate" else True),
            "control": effort.astype(np.float32),
            "success": np.broadcast_to(((new_task.phase == DONE) & (task.phase != DONE))[:, None],
                                       (self.batch, self.n)),
        }
        terms = {k: np.asarray(t, dtype=np.float32) * self.alive for k, t in terms.items()}
        self.robots, self.task = new, new_task
        self.last_terms = terms
        return terms

    def rewards(self, terms: Mapping[str, np.ndarray]) -> np.ndarray:
        return combine(terms, self.weights)

    def done_flags(self) -> tuple[np.ndarray, np.ndarray]:
        """(terminated, truncated), each (B, n) bool, for robots alive before this step."""
        assert self.robots is not None and self.task is not None
        term = np.broadcast_to((self.task.phase == DONE)[:, None], (self.batch, self.n)).copy()
        if self.config.topple == "terminate":
            term |= self.robots.toppled
        if self.sim.boundary == "terminate":
            term |= self.robots.out_of_bounds
        trunc = np.broadcast_to((self.steps >= self.config.max_cycles)[:, None], term.shape) & ~term
        return term, trunc

    # ------------------------------------------------------------------ observations
    def observations(self) -> np.ndarray:
        """(B, n, obs_size) float32, laid out as in the module docstring."""
        assert self.robots is not None and self.task is not None
        r, cfg, rc = self.robots, self.config, self.robot_cfg
        s = cfg.obs_scale
        p = pose(r, rc)
        c, sn = np.cos(r.psi), np.sin(r.psi)
        goals, _ = steering_goals(r, self.task, self.task_cfg)
        d = goals - r.pos
        fwd = d[..., 0] * c + d[..., 1] * sn
        rgt = d[..., 0] * sn - d[..., 1] * c
        dist = np.sqrt(fwd * fwd + rgt * rgt)
        safe = np.maximum(dist, 1e-6)
        ux = np.where(dist > 1e-6, fwd / safe, 1.0)
        uy = np.where(dist > 1e-6, -rgt / safe, 0.0)  # sin of the angle, + to the left
        slope_f = r.grad[..., 0] * c + r.grad[..., 1] * sn
        slope_r = r.grad[..., 0] * sn - r.grad[..., 1] * c
        lp = r.pos[:, :1] - r.pos
        l_f = lp[..., 0] * c + lp[..., 1] * sn
        l_r = lp[..., 0] * sn - lp[..., 1] * c
        dpsi = r.psi[:, :1] - r.psi
        phase = np.eye(3, dtype=np.float32)[self.task.phase][:, None, :]
        cols = [
            r.v / rc.v_max, r.omega / rc.omega_max, ux, uy, np.tanh(dist / s),
            p.pitch, p.roll, p.theta, p.margin, np.arctan(slope_f), np.arctan(slope_r),
            np.tanh(l_f / s), np.tanh(l_r / s), np.cos(dpsi), np.sin(dpsi),
        ]
        parts = [np.stack(cols, axis=-1).astype(np.float32),
                 np.broadcast_to(phase, (self.batch, self.n, 3))]
        k = cfg.n_neighbours
        if k:
            parts.append(self._neighbours(c, sn, k))
        if cfg.heightmap_patch:
            parts.append(self._patch(c, sn))
        obs = np.concatenate(parts, axis=-1).astype(np.float32)
        return obs

    def _neighbours(self, c: np.ndarray, sn: np.ndarray, k: int) -> np.ndarray:
        r = self.robots
        assert r is not None
        dm = pairwise_distances(r.pos)
        kk = min(k, self.n - 1)
        order = np.argsort(dm, axis=-1, kind="stable")[..., :kk]  # (B, n, kk)
        other = np.take_along_axis(r.pos[:, None, :, :], order[..., None], axis=2)
        rel = other - r.pos[:, :, None, :]
        f = rel[..., 0] * c[..., None] + rel[..., 1] * sn[..., None]
        rt = rel[..., 0] * sn[..., None] - rel[..., 1] * c[..., None]
        s = self.config.obs_scale
        feats = np.stack([np.tanh(f / s), np.tanh(rt / s), np.ones_like(f)], axis=-1)
        out = np.zeros((self.batch, self.n, k, 3), dtype=np.float32)
        out[:, :, :kk] = feats
        return out.reshape(self.batch, self.n, 3 * k)

    def _patch(self, c: np.ndarray, sn: np.ndarray) -> np.ndarray:
        r = self.robots
        assert r is not None
        m = self.config.heightmap_patch
        g = (np.arange(m) - 0.5 * (m - 1)) * self.config.patch_spacing
        fw, rt = np.meshgrid(g[::-1], g, indexing="ij")  # rows: ahead first
        fw, rt = fw.ravel(), rt.ravel()
        x = r.pos[..., 0:1] + fw * c[..., None] + rt * sn[..., None]
        y = r.pos[..., 1:2] + fw * sn[..., None] - rt * c[..., None]
        x, y = self.terrain.bounds.clip(x, y)
        z = self.terrain.height(x.astype(r.pos.dtype), y.astype(r.pos.dtype))
        return np.tanh((z - r.z[..., None]) / 2.0).astype(np.float32)

    def state(self) -> np.ndarray:
        """(B, state_size) float32 global state for centralised critics.

        Per robot: x, y scaled to [-1, 1] over the bounds, cos psi, sin psi, v / v_max,
        omega / omega_max, theta, margin, target offset tanh(dx / s), tanh(dy / s);
        then the phase one-hot and the current waypoint scaled to [-1, 1].
        """
        assert self.robots is not None and self.task is not None
        r, b, s = self.robots, self.terrain.bounds, self.config.obs_scale
        p = pose(r, self.robot_cfg)
        sx = 2.0 / (b.xmax - b.xmin)
        sy = 2.0 / (b.ymax - b.ymin)
        d = self.task.targets - r.pos
        per = np.stack([
            (r.pos[..., 0] - b.xmin) * sx - 1.0, (r.pos[..., 1] - b.ymin) * sy - 1.0,
            np.cos(r.psi), np.sin(r.psi), r.v / self.robot_cfg.v_max, r.omega / self.robot_cfg.omega_max,
            p.theta, p.margin, np.tanh(d[..., 0] / s), np.tanh(d[..., 1] / s),
        ], axis=-1).reshape(self.batch, -1)
        wp = self.task_cfg.waypoints[self.task.waypoint]
        wps = np.clip(np.stack([(wp[:, 0] - b.xmin) * sx - 1.0, (wp[:, 1] - b.ymin) * sy - 1.0], -1), -1, 1)
        phase = np.eye(3)[self.task.phase]
        return np.concatenate([per, phase, wps], axis=-1).astype(np.float32)

    def measures(self) -> dict[str, np.ndarray]:
        """Team measures per environment (B,): P(k), Q(k), phase, waypoint, mean theta."""
        assert self.robots is not None and self.task is not None
        q = pairwise_distances(self.robots.pos).min(axis=(-2, -1))
        return {
            "P": self.task.distances.sum(-1).astype(np.float64),
            "Q": q.astype(np.float64),
            "phase": self.task.phase.astype(np.float64),
            "waypoint": self.task.waypoint.astype(np.float64),
        }


def _scatter(old: Any, new: Any, idx: np.ndarray) -> Any:
    """Copy of dataclass ``old`` with rows ``idx`` replaced by ``new``'s rows."""
    out = {}
    for f in dataclasses.fields(old):
        arr = getattr(old, f.name).copy()
        arr[idx] = getattr(new, f.name)
        out[f.name] = arr
    return type(old)(**out)
