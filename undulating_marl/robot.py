"""Four-wheel differential-drive robots on a terrain: configuration, state, kinematics.

This module is the physics core. Every function is pure and batched: arrays are shaped
``(batch, robots, ...)`` (a single environment is batch 1; any leading shape works).
The PettingZoo env, the vectorised env and the scripted controller all call
:func:`step`; none keeps its own copy of the motion model.

Model (see ``MODEL.md`` in the project's shared notes and the paper's Figure 1)
-------------------------------------------------------------------------------
* Two driven wheels of radius ``r2`` on one axle (track width ``track_width``), two
  free casters of radius ``r1``; no slip; the body follows the ground under its centre.
* State: horizontal position ``p = (x, y)``, heading ``psi`` (yaw of the forward axis
  projected on the ground, radians, counter-clockwise from +x), ``z = h(p)``.
* Commands: forward speed ``v`` along the surface (m/s) and yaw rate ``omega``
  (rad/s, about the vertical: ``d psi / dt = omega``). They are clipped to
  ``[-v_max, v_max]`` and ``[-omega_max, omega_max]``; if a wheel would then exceed
  ``wheel_speed_max`` both are scaled down by one factor, which keeps the path's
  curvature.
* Moving at ``v`` covers ``v * dt`` along the surface: the horizontal speed is
  ``v * |e_xy| = v / sqrt(1 + s^2)``, with ``s`` the slope along the heading.
* Integration: each of ``SimConfig.substeps`` sub-steps moves along an exact circular
  arc in the ground plane (so turning in place never drifts and straight driving on
  flat ground is exactly straight), with the slope factor taken by Heun's rule
  (average of start and predicted end). On a plane this is exact.

Derived quantities (:func:`pose`)
---------------------------------
* ``forward`` e = normalize(cos psi, sin psi, grad h . (cos psi, sin psi)) and
  ``right`` e_r = normalize(sin psi, -cos psi, grad h . (sin psi, -cos psi)).
* ``theta`` = |e . (0, 0, 1)| in [0, 1], the paper's tilt measure (smaller is more
  stable); it is the sine of the pitch magnitude.
* ``pitch`` = asin(e_z), positive nose up; ``roll`` = -asin(l_z) with l = e x n the
  body's lateral (right) axis, orthogonal to e, positive when the right side is lower
  (leaning right). Radians. (MODEL.md's e_r is tangent but not orthogonal to e on a
  general slope; the lateral axis is what the body rolls about.)
* ``stability margin``: the centre of gravity (``cog_height`` above the ground along
  the normal, ``cog_offset`` ahead of the centre) is projected along gravity onto the
  support rectangle (``wheelbase`` long, ``track_width`` wide). For each edge, the
  distance from the projected point to the edge divided by the same distance on flat
  ground; the margin is the smallest, clipped to [-1, 1]. It is 1 on flat ground and 0
  at the tipping point; below 0 the robot has toppled.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl._validation import (
    check_bool,
    check_choice,
    check_int,
    check_positive,
    check_real,
    set_field,
)
from undulating_marl.terrain import Terrain

__all__ = [
    "RobotConfig",
    "SimConfig",
    "RobotState",
    "Pose",
    "init_state",
    "limit_commands",
    "wheel_speeds",
    "step",
    "predict",
    "pose",
    "theta_at",
    "stability_margin",
    "tipping_angles",
]


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Geometry and limits of one robot (SI units).

    The defaults describe a field robot about 1.4 m wide and 1.2 m long whose centre
    of gravity sits ahead of the centre, so that, as in the paper, it topples forward
    (downhill, nose down) first: tipping angles are about 27 degrees nose down, 40
    degrees nose up and 41 degrees sideways.
    """

    r1: float = 0.15
    """Radius of the two free-turning casters (m)."""
    r2: float = 0.30
    """Radius of the two driven wheels (m)."""
    track_width: float = 1.4
    """Distance between the driven wheels (m); also the support width."""
    wheelbase: float = 1.2
    """Distance between the driven axle and the casters (m); the support length."""
    cog_height: float = 0.8
    """Height of the centre of gravity above the ground, along the normal (m)."""
    cog_offset: float = 0.2
    """Forward offset of the centre of gravity from the robot's centre (m)."""
    body_radius: float = 1.0
    """Radius of the disc that bounds the body; a collision is a distance < 2x this (m)."""
    v_max: float = 1.0
    """Largest forward speed along the surface (m/s)."""
    omega_max: float = 0.8
    """Largest yaw rate (rad/s)."""
    wheel_speed_max: float = 6.0
    """Largest driven-wheel angular speed (rad/s)."""

    def __post_init__(self) -> None:
        for name in ("r1", "r2", "track_width", "wheelbase", "cog_height", "body_radius",
                     "v_max", "omega_max", "wheel_speed_max"):
            set_field(self, name, check_positive("RobotConfig", name, getattr(self, name)))
        set_field(self, "cog_offset", check_real("RobotConfig", "cog_offset", self.cog_offset))
        if abs(self.cog_offset) >= 0.5 * self.wheelbase:
            raise ValueError(
                f"RobotConfig.cog_offset must lie inside the wheelbase "
                f"(|cog_offset| < {0.5 * self.wheelbase}), got {self.cog_offset}"
            )


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How the core integrates motion."""

    dt: float = 1.2
    """Control step (s); the paper's sampling interval is 1.2 s."""
    substeps: int = 1
    """Arc sub-steps per control step. Each costs two terrain lookups; one is accurate
    to millimetres per step on the default fields (see ``tests/test_robot.py``), more
    only matter on terrain that bends sharply within one step's travel."""
    boundary: str = "clip"
    """At the terrain's border: ``"clip"`` holds the robot at the edge, ``"terminate"``
    also clips but the env ends the robot's episode (see ``RobotState.out_of_bounds``)."""
    dtype: str = "float32"
    """Floating dtype of the state: ``"float32"`` (fast) or ``"float64"``."""
    freeze_toppled: bool = True
    """Whether a robot whose stability margin fell below 0 stops moving."""

    def __post_init__(self) -> None:
        set_field(self, "dt", check_positive("SimConfig", "dt", self.dt))
        check_int("SimConfig", "substeps", self.substeps, minimum=1)
        check_choice("SimConfig", "boundary", self.boundary, ("clip", "terminate"))
        check_choice("SimConfig", "dtype", self.dtype, ("float32", "float64"))
        check_bool("SimConfig", "freeze_toppled", self.freeze_toppled)

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)


@dataclasses.dataclass(frozen=True)
class RobotState:
    """Batched state of every robot. Arrays are (batch, robots[, 2]).

    ``grad`` caches the terrain gradient at ``pos`` so derived quantities cost no
    terrain lookup. ``toppled`` is sticky: once set it stays set. ``distance`` is the
    surface distance driven since :func:`init_state` (m).
    """

    pos: np.ndarray
    psi: np.ndarray
    z: np.ndarray
    grad: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    distance: np.ndarray
    toppled: np.ndarray
    out_of_bounds: np.ndarray

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.psi.shape  # type: ignore[no-any-return]

    def replace(self, **changes: Any) -> RobotState:
        return dataclasses.replace(self, **changes)

    def index(self, idx: Any) -> RobotState:
        """The state of a sub-batch, e.g. ``state.index(slice(0, 1))``."""
        return RobotState(**{f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self)})


@dataclasses.dataclass(frozen=True)
class Pose:
    """Derived, batched pose quantities (see module docstring for conventions)."""

    forward: np.ndarray
    right: np.ndarray
    normal: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    theta: np.ndarray
    margin: np.ndarray
    toppled: np.ndarray


def _unit_tangent(cos: np.ndarray, sin: np.ndarray, grad: np.ndarray) -> np.ndarray:
    s = grad[..., 0] * cos + grad[..., 1] * sin
    inv = 1.0 / np.sqrt(1.0 + s * s)
    return np.stack([cos * inv, sin * inv, s * inv], axis=-1)


def init_state(
    pos: Any, psi: Any, terrain: Terrain, sim: SimConfig | None = None
) -> RobotState:
    """State at rest at positions ``pos`` (..., 2) with headings ``psi`` (...)."""
    sim = sim or SimConfig()
    dt = sim.np_dtype
    pos = np.asarray(pos, dtype=dt)
    psi = np.asarray(psi, dtype=dt)
    if pos.shape[-1:] != (2,) or pos.shape[:-1] != psi.shape:
        raise ValueError(f"pos must be (..., 2) and psi (...) of one shape, got {pos.shape} and {psi.shape}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(psi))):
        raise ValueError("init_state: pos and psi must be finite")
    b = terrain.bounds
    oob = ~b.contains(pos[..., 0], pos[..., 1])
    x, y = b.clip(pos[..., 0], pos[..., 1])
    z, hx, hy = terrain.evaluate(x, y)
    zeros = np.zeros(psi.shape, dtype=dt)
    return RobotState(
        pos=np.stack([x, y], axis=-1).astype(dt, copy=False),
        psi=np.mod(psi + np.pi, 2 * np.pi).astype(dt) - dt.type(np.pi),
        z=z.astype(dt, copy=False),
        grad=np.stack([hx, hy], axis=-1).astype(dt, copy=False),
        v=zeros,
        omega=zeros.copy(),
        distance=zeros.copy(),
        toppled=np.zeros(psi.shape, dtype=bool),
        out_of_bounds=oob,
    )


def limit_commands(
    v: np.ndarray, omega: np.ndarray, robot: RobotConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Clip commands to the robot's speed, yaw-rate and wheel-speed limits.

    Non-finite commands raise ``ValueError``: a NaN must never reach the state.
    """
    v = np.asarray(v)
    omega = np.asarray(omega)
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(omega))):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    v = np.clip(v, -robot.v_max, robot.v_max)
    omega = np.clip(omega, -robot.omega_max, robot.omega_max)
    # Largest wheel speed |v| + |omega| W/2, over r2; scale both to keep the curvature.
    wheel = (np.abs(v) + np.abs(omega) * (0.5 * robot.track_width)) / robot.r2
    scale = np.minimum(1.0, robot.wheel_speed_max / np.maximum(wheel, 1e-12)).astype(v.dtype)
    return v * scale, omega * scale


def wheel_speeds(v: np.ndarray, omega: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Driven-wheel angular speeds (left, right) in rad/s, last axis of size 2."""
    half = 0.5 * robot.track_width
    return np.stack([(v - omega * half) / robot.r2, (v + omega * half) / robot.r2], axis=-1)


def _slope_factor(grad_x: np.ndarray, grad_y: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """|e_xy|: horizontal distance per unit of surface distance along heading psi."""
    s = grad_x * np.cos(psi) + grad_y * np.sin(psi)
    return 1.0 / np.sqrt(1.0 + s * s)


def _arc(x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: np.ndarray, dpsi: np.ndarray):
    """End point of a planar arc of ``length`` turning by ``dpsi`` (exact, any dpsi)."""
    # Chord = length * sin(dpsi/2) / (dpsi/2), along the mean heading.
    chord = length * np.sinc(dpsi * (0.5 / np.pi))
    mid = psi + 0.5 * dpsi
    return x + chord * np.cos(mid), y + chord * np.sin(mid)


def step(
    state: RobotState,
    v: Any,
    omega: Any,
    terrain: Terrain,
    robot: RobotConfig,
    sim: SimConfig,
    active: np.ndarray | None = None,
) -> RobotState:
    """Advance every robot by ``sim.dt`` under commands ``v`` (m/s) and ``omega`` (rad/s).

    Pure: returns a new state. ``v`` and ``omega`` broadcast to the state's batch
    shape; they are limited by :func:`limit_commands`. Robots with ``active`` False,
    and toppled robots when ``sim.freeze_toppled``, do not move. Robots are held at
    the terrain's border; ``out_of_bounds`` says which ones reached past it this step.
    """
    dt = state.psi.dtype
    shape = state.psi.shape
    v = np.broadcast_to(np.asarray(v, dtype=dt), shape)
    omega = np.broadcast_to(np.asarray(omega, dtype=dt), shape)
    v, omega = limit_commands(v, omega, robot)
    moving = np.ones(shape, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    if sim.freeze_toppled:
        moving = moving & ~state.toppled
    v = np.where(moving, v, dt.type(0.0))
    omega = np.where(moving, omega, dt.type(0.0))

    h = dt.type(sim.dt / sim.substeps)
    dpsi = omega * h
    length = np.abs(v) * h
    sign = np.where(v < 0, dt.type(-1.0), dt.type(1.0))
    b = terrain.bounds
    x, y = state.pos[..., 0], state.pos[..., 1]
    gx, gy = state.grad[..., 0], state.grad[..., 1]
    psi = state.psi
    oob = np.zeros(shape, dtype=bool)
    z = state.z
    for _ in range(sim.substeps):
        psi_end = psi + dpsi
        # Driving backwards moves along heading + pi; the arc turns the same way.
        c0 = _slope_factor(gx, gy, psi)
        xp, yp = _arc(x, y, psi, sign * length * c0, dpsi)
        xp, yp = b.clip(xp, yp)
        _, gxp, gyp = terrain.evaluate(xp, yp)
        c1 = _slope_factor(gxp, gyp, psi_end)
        xn, yn = _arc(x, y, psi, sign * length * (0.5 * (c0 + c1)), dpsi)
        oob |= ~b.contains(xn, yn)
        x, y = b.clip(xn, yn)
        z, gx, gy = terrain.evaluate(x, y)
        psi = psi_end
    psi = np.mod(psi + dt.type(np.pi), dt.type(2 * np.pi)) - dt.type(np.pi)
    new = RobotState(
        pos=np.stack([x, y], axis=-1),
        psi=psi.astype(dt, copy=False),
        z=z,
        grad=np.stack([gx, gy], axis=-1),
        v=v.copy(),
        omega=omega.copy(),
        distance=state.distance + np.abs(v) * dt.type(sim.dt),
        toppled=state.toppled.copy(),
        out_of_bounds=oob,
    )
    margin = stability_margin(new, robot)
    return dataclasses.replace(new, toppled=state.toppled | (margin < 0))


def predict(
    pos: np.ndarray,
    psi: np.ndarray,
    grad: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    terrain: Terrain,
    duration: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cheap look-ahead for planners: one arc of ``duration`` seconds under (v, omega).

    The same arc and slope-factor model as :func:`step`, with the slope factor taken
    at the start only (one terrain lookup instead of two per sub-step, no limits, no
    border flags). Returns the predicted position (..., 2), heading and gradient
    (..., 2). The tilt stabiliser evaluates many candidate yaw rates with it.
    """
    dt = psi.dtype
    dpsi = omega * dt.type(duration)
    c0 = _slope_factor(grad[..., 0], grad[..., 1], psi)
    x, y = _arc(pos[..., 0], pos[..., 1], psi, v * dt.type(duration) * c0, dpsi)
    x, y = terrain.bounds.clip(x, y)
    _, gx, gy = terrain.evaluate(x, y)
    return np.stack([x, y], axis=-1), psi + dpsi, np.stack([gx, gy], axis=-1)


def _body_axes(state: RobotState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Forward e, right e_r (MODEL.md's definition), normal n, and the body's lateral
    axis n x e (orthogonal to e; e_r is not, on a general slope)."""
    c, s = np.cos(state.psi), np.sin(state.psi)
    fwd = _unit_tangent(c, s, state.grad)
    right = _unit_tangent(s, -c, state.grad)
    gx, gy = state.grad[..., 0], state.grad[..., 1]
    inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    normal = np.stack([-gx * inv, -gy * inv, inv], axis=-1)
    # fwd x normal points to the robot's right (x forward, z up => y left; -y = right).
    lateral = np.cross(fwd, normal)
    return fwd, right, normal, lateral


def _margin_from_axes(fwd_z: np.ndarray, right_z: np.ndarray, normal_z: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Margin from the z components of the orthonormal body axes (forward, lateral right,
    normal)."""
    # Gravity (0, 0, -1) in body coordinates: -fwd_z along forward, -right_z along right,
    # -normal_z along the normal. Moving the CoG along gravity down to the support plane
    # shifts it by cog_height / normal_z times the in-plane components.
    k = robot.cog_height / normal_z
    f = robot.cog_offset - k * fwd_z
    r = -k * right_z
    half_l = 0.5 * robot.wheelbase
    half_w = 0.5 * robot.track_width
    front = (half_l - f) / (half_l - robot.cog_offset)
    rear = (half_l + f) / (half_l + robot.cog_offset)
    side = (half_w - np.abs(r)) / half_w
    margin = np.minimum(np.minimum(front, rear), side)
    return np.clip(margin, -1.0, 1.0).astype(fwd_z.dtype, copy=False)


def stability_margin(state: RobotState, robot: RobotConfig) -> np.ndarray:
    """Static stability margin in [-1, 1]: 1 on flat ground, 0 at the tipping point."""
    fwd, _, normal, lateral = _body_axes(state)
    return _margin_from_axes(fwd[..., 2], lateral[..., 2], normal[..., 2], robot)


def pose(state: RobotState, robot: RobotConfig) -> Pose:
    """Forward/right/normal vectors, pitch, roll, theta and stability of every robot."""
    fwd, right, normal, lateral = _body_axes(state)
    margin = _margin_from_axes(fwd[..., 2], lateral[..., 2], normal[..., 2], robot)
    return Pose(
        forward=fwd,
        right=right,
        normal=normal,
        pitch=np.arcsin(np.clip(fwd[..., 2], -1.0, 1.0)),
        roll=-np.arcsin(np.clip(lateral[..., 2], -1.0, 1.0)),
        theta=np.abs(fwd[..., 2]),
        margin=margin,
        toppled=state.toppled | (margin < 0),
    )


def theta_at(grad: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """The paper's tilt theta = |e_z| for heading ``psi`` on ground of gradient ``grad``."""
    s = grad[..., 0] * np.cos(psi) + grad[..., 1] * np.sin(psi)
    return np.abs(s) / np.sqrt(1.0 + s * s)


def tipping_angles(robot: RobotConfig) -> dict[str, float]:
    """Slope angles (rad) at which the robot tips on a plane: nose down, nose up, sideways."""
    half_l = 0.5 * robot.wheelbase
    return {
        "nose_down": float(np.arctan((half_l - robot.cog_offset) / robot.cog_height)),
        "nose_up": float(np.arctan((half_l + robot.cog_offset) / robot.cog_height)),
        "sideways": float(np.arctan(0.5 * robot.track_width / robot.cog_height)),
    }

