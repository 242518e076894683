"""Four-wheel differential-drive robots on a terrain: configuration, state, kinematics.

This module is the physics core. Every function is pure and batched: arrays are shaped
``(batch, robots, ...)`` (a single environment is batch 1; any leading shape works).
The PettingZoo env, the vectorised env and the scripted controller all call
:func:`step`; none keeps its own copy of the motion model. The model below is the
default motion model, ``kinematic``; :mod:`undulating_marl.core.motion` holds it and the
others (``RobotConfig.motion``), each one file behind one step signature.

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
* ``theta = |e . (0, 0, 1)|`` in [0, 1], the paper's tilt measure (smaller is more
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
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core import _robot_kernels
from undulating_marl.core._validation import (
    check_bool,
    check_choice,
    check_int,
    check_positive,
    check_real,
    set_field,
)
from undulating_marl.core.motion import MOTION_MODELS, MotionState, get_motion_model
from undulating_marl.core.motion.base import built_in, check_result
from undulating_marl.core.motion.dynamic import Dynamic
from undulating_marl.core.motion.traction import Traction
from undulating_marl.core.terrain import Terrain

__all__ = [
    "RobotConfig",
    "SimConfig",
    "RobotState",
    "Pose",
    "init_state",
    "limit_commands",
    "wheel_speeds",
    "step",
    "step_with_pose",
    "predict",
    "body_axes",
    "pose",
    "theta_at",
    "stability_margin",
    "tipping_angles",
    "worst_margin",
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
    motion: Any = None
    """The motion model, by name (:mod:`undulating_marl.core.motion`): ``"kinematic"``
    (exact arcs, turning about the centre, no slip; the paper's robot) or
    ``"traction"`` (turns about its driven axle and slides where friction cannot hold
    it on a slope) or ``"dynamic"`` (a rigid body with its velocities in the state, tyre
    friction, load transfer and free casters; :mod:`undulating_marl.core.motion.dynamic`).
    None (the default) picks the model whose settings are given (``traction`` or
    ``dynamic``), and ``"kinematic"`` where neither is (:attr:`motion_name` says which)."""
    traction: Any = None
    """The traction model's settings: a :class:`~undulating_marl.core.motion.traction.Traction`
    or a mapping of its fields (``{"friction": 0.9, "axle": "rear"}``). Giving them picks
    ``motion="traction"``; ``motion="traction"`` without them takes ``Traction()``."""
    dynamic: Any = None
    """The dynamic model's settings: a :class:`~undulating_marl.core.motion.dynamic.Dynamic`
    or a mapping of its fields (mass, yaw inertia, friction, axle, wheel torque,
    sub-step). Giving them picks ``motion="dynamic"``; ``motion="dynamic"`` without them
    takes ``Dynamic()``."""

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
        from undulating_marl.core._validation import from_mapping

        for name, cls in (("traction", Traction), ("dynamic", Dynamic)):
            value = getattr(self, name)
            if isinstance(value, Mapping):
                set_field(self, name, from_mapping(cls, value))
            elif value is not None and not isinstance(value, cls):
                raise ValueError(f"RobotConfig.{name} must be None, a {cls.__name__} or a mapping of its fields, "
                                 f"got {value!r}")
        given = [name for name in ("traction", "dynamic") if getattr(self, name) is not None]
        if self.motion is None and len(given) > 1:
            raise ValueError("RobotConfig: both traction and dynamic settings are given; they are two motion "
                             "models, choose one (motion=...)")
        if self.motion is not None:
            get_motion_model(self.motion)  # a ValueError naming the known models
        for name, cls in (("traction", Traction), ("dynamic", Dynamic)):
            if self.motion == name and getattr(self, name) is None:
                set_field(self, name, cls())
            elif self.motion is not None and self.motion != name and getattr(self, name) is not None:
                raise ValueError(f"RobotConfig.{name} is the {name} model's settings, but motion is {self.motion!r}: "
                                 f"leave {name} None or set motion={name!r}")

    @property
    def motion_name(self) -> str:
        """The motion model that moves this robot: ``motion``, or where that is None the
        model whose settings are given (``traction`` or ``dynamic``), else ``"kinematic"``."""
        if self.motion is not None:
            return str(self.motion)
        if self.traction is not None:
            return "traction"
        return "dynamic" if self.dynamic is not None else "kinematic"


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """How the core integrates motion."""

    dt: float = 1.2
    """Control step (s); the paper's sampling interval is 1.2 s."""
    substeps: int = 1
    """Arc sub-steps per control step. Each costs two terrain lookups; one is accurate
    to millimetres per step on the default fields (see ``tests/core/test_robot.py``), more
    only matter on terrain that bends sharply within one step's travel."""
    boundary: str = "clip"
    """At the terrain's border: ``"clip"`` holds the robot at the edge, ``"terminate"``
    also clips but the env ends the robot's episode (see ``RobotState.out_of_bounds``)."""
    dtype: str = "float32"
    """Floating dtype of the state: ``"float32"`` (fast) or ``"float64"``."""
    freeze_toppled: bool = True
    """Whether a robot whose stability margin fell below 0 stops moving."""

    def __post_init__(self) -> None:
        set_field(self, "dt", check_positive("SimConfig", "dt", self.dt, maximum=3600.0))
        check_int("SimConfig", "substeps", self.substeps, minimum=1, maximum=1000)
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
    slip: np.ndarray
    """Slip speed along the heading (m/s): how fast the body moves beyond its commanded
    speed ``v``; 0 for the kinematic robot (the traction and dynamic models slide)."""
    slip_lateral: np.ndarray = None  # type: ignore[assignment]
    """The speed of the robot's centre to its left (m/s): the dynamic robot's (turning
    about its driven axle moves the centre sideways); 0 in the models that keep no
    lateral velocity."""
    slip_yaw: np.ndarray = None  # type: ignore[assignment]
    """The body's yaw rate beyond its commanded ``omega`` (rad/s); 0 but for the dynamic robot."""

    def __post_init__(self) -> None:
        for name in ("slip_lateral", "slip_yaw"):  # a state built without them: at rest
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.zeros_like(self.slip))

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
    """Derived, batched pose quantities (see module docstring for conventions).

    The body axes themselves (forward, right, normal, lateral vectors) are returned
    by :func:`body_axes`; the hot path needs only these scalars.
    """

    pitch: np.ndarray
    roll: np.ndarray
    theta: np.ndarray
    margin: np.ndarray
    toppled: np.ndarray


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
        slip=zeros.copy(),
        slip_lateral=zeros.copy(),
        slip_yaw=zeros.copy(),
    )


def limit_commands(
    v: np.ndarray, omega: np.ndarray, robot: RobotConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Clip commands to the robot's speed and yaw-rate limits, then scale both by one
    factor where a wheel would turn faster than ``wheel_speed_max`` (which keeps the
    path's curvature): ``_formulas.limit_command``, the step's own formula. Fresh arrays
    in the dtype of ``v`` (float64 for integers), broadcast to one shape.

    Non-finite commands raise ``ValueError``: a NaN must never reach the state.
    """
    v = np.asarray(v)
    omega = np.asarray(omega)
    if not (np.isfinite(v).all() and np.isfinite(omega).all()):
        raise ValueError("commands v and omega must be finite (got NaN or inf)")
    dt = v.dtype if v.dtype.kind == "f" else np.dtype(np.float64)
    return _robot_kernels.limit(v.astype(dt, copy=False), omega.astype(dt, copy=False), robot)


def wheel_speeds(v: np.ndarray, omega: np.ndarray, robot: RobotConfig) -> np.ndarray:
    """Driven-wheel angular speeds (left, right) in rad/s, last axis of size 2."""
    half = 0.5 * robot.track_width
    return np.stack([(v - omega * half) / robot.r2, (v + omega * half) / robot.r2], axis=-1)


def _chord_factor(dpsi: np.ndarray) -> np.ndarray:
    """sin(dpsi/2) / (dpsi/2): chord over arc length for a turn of ``dpsi`` (1 at 0)."""
    return _robot_kernels.chord_factor(dpsi)


def _stack2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(a.shape + (2,), dtype=np.result_type(a, b))
    out[..., 0] = a
    out[..., 1] = b
    return out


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
    return step_with_pose(state, v, omega, terrain, robot, sim, active)[0]


def step_with_pose(
    state: RobotState,
    v: Any,
    omega: Any,
    terrain: Terrain,
    robot: RobotConfig,
    sim: SimConfig,
    active: np.ndarray | None = None,
) -> tuple[RobotState, Pose]:
    """:func:`step`, also returning the :func:`pose` of the new state (computed once,
    since the topple check needs it anyway).

    The step is the robot's motion model (``robot.motion``, :mod:`undulating_marl.core.motion`).
    The default, ``kinematic``, is one compiled kernel on a built-in terrain kind, split at
    the terrain lookups for any other :class:`~undulating_marl.core.terrain.Terrain`, which
    then plugs in; the numpy reference it reproduces to rounding is
    ``tests/reference/numpy_routes.py``."""
    shape = state.psi.shape
    two = shape if len(shape) == 2 else ((1, state.psi.size) if len(shape) < 2 else (-1, shape[-1]))
    dt = state.psi.dtype

    def flat(a: Any, dtype: Any = None) -> np.ndarray:
        a = np.asarray(a, dtype=dtype)
        return a if a.shape == shape and len(shape) == 2 else np.broadcast_to(a, shape).reshape(two)

    act = None if active is None else flat(active, bool)
    arrays = (state.pos.reshape(two + (2,)), state.psi.reshape(two), state.grad.reshape(two + (2,)),
              state.distance.reshape(two), state.toppled.reshape(two))
    motion = MotionState(*(a.reshape(two) for a in (state.v, state.omega, state.slip, state.slip_lateral,
                                                    state.slip_yaw)))
    model = MOTION_MODELS.get(robot.motion_name) or get_motion_model(robot.motion_name)
    out = model.step(*arrays, motion, flat(v, dt), flat(omega, dtype=dt), terrain, robot, sim, act)
    if not built_in(model):  # a user's model: its results are checked before they reach the state
        out = check_result(model, out, two, dt)
    pos, psi, z, grad, v2, w2, dist, top, oob, pitch, roll, theta, margin, slip, slip_l, slip_y = (
        a.reshape(shape + a.shape[2:]) for a in out)
    new = RobotState(pos=pos, psi=psi, z=z, grad=grad, v=v2, omega=w2, distance=dist, toppled=top,
                     out_of_bounds=oob, slip=slip, slip_lateral=slip_l, slip_yaw=slip_y)
    return new, Pose(pitch=pitch, roll=roll, theta=theta, margin=margin, toppled=top)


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
    c0 = _robot_kernels.slope_factor(grad[..., 0], grad[..., 1], psi)
    x, y = _robot_kernels.arc(pos[..., 0], pos[..., 1], psi, v * dt.type(duration) * c0, dpsi)
    x, y = terrain.bounds.clip(x, y)
    _, gx, gy = terrain.evaluate(x, y)
    return _stack2(x, y), psi + dpsi, _stack2(gx, gy)


def body_axes(state: RobotState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors (..., 3): forward e, right e_r (MODEL.md's definition), normal n, and
    the body's lateral axis e x n, orthogonal to e and pointing to the robot's right
    (e_r is not orthogonal to e on a general slope)."""
    c, s = np.cos(state.psi), np.sin(state.psi)
    gx, gy = state.grad[..., 0], state.grad[..., 1]
    sf = gx * c + gy * s
    sr = gx * s - gy * c
    inv_f = 1.0 / np.sqrt(1.0 + sf * sf)
    inv_r = 1.0 / np.sqrt(1.0 + sr * sr)
    inv_n = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    fwd = np.stack([c * inv_f, s * inv_f, sf * inv_f], axis=-1)
    right = np.stack([s * inv_r, -c * inv_r, sr * inv_r], axis=-1)
    normal = np.stack([-gx * inv_n, -gy * inv_n, inv_n], axis=-1)
    lateral = np.cross(fwd, normal)
    return fwd, right, normal, lateral


def _pose(psi: np.ndarray, gx: np.ndarray, gy: np.ndarray, toppled: np.ndarray, robot: RobotConfig) -> Pose:
    """Pose from heading and gradient by ``_formulas.pose_of``, with only the z
    components of the body axes: e_z = s_f / sqrt(1 + s_f^2), n_z = 1 / sqrt(1 + |grad|^2)
    and (e x n)_z = e_x n_y - e_y n_x = s_r e_n / (sqrt(1 + s_f^2)), where s_f and s_r are
    the slopes along the heading and along the right direction; the margin by
    ``_formulas.stability_margin``."""
    theta, margin, pitch, roll = _robot_kernels.pose(psi, gx, gy, robot)
    return Pose(pitch=pitch, roll=roll, theta=theta, margin=margin, toppled=toppled | (margin < 0))


def stability_margin(state: RobotState, robot: RobotConfig) -> np.ndarray:
    """Static stability margin in [-1, 1]: 1 on flat ground, 0 at the tipping point."""
    return pose(state, robot).margin


def pose(state: RobotState, robot: RobotConfig) -> Pose:
    """Pitch, roll, theta and stability of every robot (vectors: :func:`body_axes`)."""
    return _pose(state.psi, state.grad[..., 0], state.grad[..., 1], state.toppled, robot)


def worst_margin(grad: Any, robot: RobotConfig, headings: int = 24) -> np.ndarray:
    """Smallest stability margin over ``headings`` equally spaced headings on ground of
    gradient ``grad`` (..., 2): how close a robot standing there comes to tipping if it
    turns on the spot. Used to draw start poses that are stable whatever the heading."""
    g = np.asarray(grad, dtype=np.float64)
    psi = np.linspace(-np.pi, np.pi, headings, endpoint=False)
    gx = np.broadcast_to(g[..., 0, None], g.shape[:-1] + (headings,))
    gy = np.broadcast_to(g[..., 1, None], g.shape[:-1] + (headings,))
    p = _pose(np.broadcast_to(psi, gx.shape), gx, gy, np.zeros(gx.shape, dtype=bool), robot)
    return p.margin.min(axis=-1)  # type: ignore[no-any-return]


def theta_at(grad: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """The paper's tilt ``theta = |e_z|`` for heading ``psi`` on ground of gradient ``grad``
    (the pose's own formula, ``_formulas.pose_of``), broadcast over grad's and psi's shapes."""
    g = np.asarray(grad)
    return _robot_kernels.theta(psi, g[..., 0], g[..., 1])


def tipping_angles(robot: RobotConfig) -> dict[str, float]:
    """Slope angles (rad) at which the robot tips on a plane: nose down, nose up, sideways."""
    half_l = 0.5 * robot.wheelbase
    return {
        "nose_down": float(np.arctan((half_l - robot.cog_offset) / robot.cog_height)),
        "nose_up": float(np.arctan((half_l + robot.cog_offset) / robot.cog_height)),
        "sideways": float(np.arctan(0.5 * robot.track_width / robot.cog_height)),
    }

