"""Traction: a robot that turns about its driven axle and slides where friction gives out.

The motion model ``traction``; off by default (``RobotConfig.motion`` is then
``"kinematic"``, and nothing the env returns changes). ``RobotConfig(traction=
Traction())``, ``RobotConfig(motion="traction")`` (default settings) or ``robot={"traction":
{...}}`` in the env's settings makes every robot step go through :func:`step` here, a numpy route fitted to the
MuJoCo fidelity study (``benchmarks/fidelity_mujoco.py``, ``docs/fidelity.md``), with two
effects the kinematic model lacks:

* **It turns about its driven axle.** A differential drive turns about the midpoint of
  its driven axle, ``axle`` (rear or front) at ``x_a = -+ wheelbase / 2`` from the
  support's centre, not about the centre. The axle's midpoint drives the exact arc of
  (v, omega); the centre follows, ``x_a`` away along the heading. Turning on the spot
  therefore moves the centre on a circle of radius ``wheelbase / 2``.
* **Its driven wheels hold only what friction holds.** On a slope of pitch ``a`` along
  its heading (nose up positive) the driven axle carries the share of the weight that
  the moments about the casters' contact line leave it,
  ``N = ((c - x_c) cos a - h sin a) / (x_a - x_c)`` (casters at ``x_c = -x_a``, centre
  of gravity ``c = cog_offset`` ahead of the centre and ``h = cog_height`` up), and can
  push or brake with at most ``friction * N * g`` per unit mass. Where gravity along the
  slope, ``g sin a``, asks for more, the robot slides: a slip speed ``slip`` (m/s along
  its heading, kept in ``RobotState.slip``) grows by the difference; where the wheels
  hold again it decays at the spare friction. The robot covers ``(v + slip) dt`` along
  the surface. On a plane this predicts the slopes where MuJoCo's robot starts to slide
  (10.7 degrees nose down for the rear-axle default; MuJoCo: between 10 and 15).

Not modelled: the casters' end swinging downhill across a slope (a free caster holds
no sideways force), the yaw lag after a change of command, wheel-servo compliance, and
rollover under dynamic loads; the fidelity study measures what each costs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _robot_kernels
from undulating_marl.core._validation import check_choice, check_positive, set_field
from undulating_marl.core.motion.base import MotionResult, commands, motion_model

__all__ = ["Traction", "AXLES", "GRAVITY", "axle_load", "step"]

#: Where the driven axle can sit.
AXLES = ("rear", "front")
#: Gravity (m/s^2).
GRAVITY = 9.81


@dataclasses.dataclass(frozen=True)
class Traction:
    """The traction option of :class:`~undulating_marl.core.robot.RobotConfig`."""

    friction: float = 0.9
    """Tyre-ground friction coefficient (rubber on dry soil or grass: about 0.6-1.0)."""
    axle: str = "rear"
    """Where the driven axle sits: ``"rear"`` (casters in front) or ``"front"``."""

    def __post_init__(self) -> None:
        set_field(self, "friction", check_positive("Traction", "friction", self.friction))
        set_field(self, "axle", check_choice("Traction", "axle", self.axle, AXLES))

    def axle_x(self, robot: Any) -> float:
        """Forward offset (m) of the driven axle's midpoint from the robot's centre."""
        return -0.5 * robot.wheelbase if self.axle == "rear" else 0.5 * robot.wheelbase


def axle_load(sin_a: np.ndarray, cos_a: np.ndarray, robot: Any, traction: Traction) -> np.ndarray:
    """Share of the robot's weight on its driven axle at pitch ``a`` (nose up positive),
    from the moments about the casters' contact line; clipped to [0, 1]."""
    xa = traction.axle_x(robot)
    xc = -xa
    load = ((robot.cog_offset - xc) * cos_a - robot.cog_height * sin_a) / (xa - xc)
    return np.clip(load, 0.0, 1.0)


@motion_model("traction", "turns about its driven axle and slides along its heading where friction cannot hold it "
                          "on a slope")
def step(pos: np.ndarray, psi0: np.ndarray, grad: np.ndarray, distance: np.ndarray, toppled0: np.ndarray,
         motion: Any, v: Any, omega: Any, terrain: Any, robot: Any, sim: Any, active: Any) -> MotionResult:
    """The robot step with traction on (B, n) arrays (the signature of
    :mod:`undulating_marl.core.motion`): a fresh :class:`~undulating_marl.core.motion.base.MotionResult`, ``slip`` the new
    slip speed. The commands are limited and frozen robots held as in the kinematic
    step; ``sim.substeps`` sub-steps each move the axle's midpoint along one exact arc."""
    traction: Traction = robot.traction
    dt = psi0.dtype
    shape = psi0.shape
    v, omega, stop = commands(v, omega, toppled0, active, sim, dt)
    v, omega = _robot_kernels.limit(v, omega, robot)
    moving = ~stop
    slip = np.asarray(motion.slip, dtype=dt)
    v, omega, slip = v * moving, omega * moving, slip * moving
    h = dt.type(sim.dt / sim.substeps)
    xa = dt.type(traction.axle_x(robot))
    grip = dt.type(traction.friction * GRAVITY)
    g0 = dt.type(GRAVITY)
    b = terrain.bounds
    x, y, psi = pos[..., 0], pos[..., 1], psi0
    gx, gy = grad[..., 0], grad[..., 1]
    oob = np.zeros(shape, dtype=bool)
    travelled = np.zeros(shape, dtype=dt)
    dpsi = omega * h
    for _ in range(sim.substeps):
        c, s = np.cos(psi), np.sin(psi)
        sf = gx * c + gy * s  # slope along the heading: tan of the pitch
        inv = 1.0 / np.sqrt(1.0 + sf * sf)
        sin_a, cos_a = sf * inv, inv
        cap = grip * axle_load(sin_a, cos_a, robot, traction)  # the wheels' largest acceleration
        pull = -g0 * sin_a  # gravity along the heading
        excess = np.abs(pull) - cap
        sliding = excess > 0
        # sliding: the slip speed grows by what friction cannot hold; holding: it decays
        # towards 0 at the spare friction
        grown = slip + np.sign(pull) * excess * h
        decay = np.maximum(np.abs(slip) - (-excess) * h, 0.0) * np.sign(slip)
        slip = np.where(sliding, grown, decay).astype(dt, copy=False) * moving
        surface = (v + slip) * h
        travelled = travelled + np.abs(surface)
        # the axle's midpoint drives the arc; the centre stays xa behind it along the heading
        ax, ay = x + xa * c, y + xa * s
        chord = surface * inv * _robot_kernels.chord_factor(dpsi)
        mid = psi + 0.5 * dpsi
        ax, ay = ax + chord * np.cos(mid), ay + chord * np.sin(mid)
        psi = psi + dpsi
        xn, yn = ax - xa * np.cos(psi), ay - xa * np.sin(psi)
        x, y = b.clip(xn, yn)
        oob |= (x != xn) | (y != yn)
        z, gx, gy = terrain.evaluate(x, y)
        gx, gy = np.asarray(gx, dtype=dt), np.asarray(gy, dtype=dt)
    psi = (np.mod(psi + dt.type(np.pi), dt.type(2 * np.pi)) - dt.type(np.pi)).astype(dt, copy=False)
    theta, margin, pitch, roll = _robot_kernels.pose(psi, gx, gy, robot)
    new_pos = np.empty(shape + (2,), dtype=dt)
    new_pos[..., 0], new_pos[..., 1] = x, y
    new_grad = np.empty(shape + (2,), dtype=dt)
    new_grad[..., 0], new_grad[..., 1] = gx, gy
    return MotionResult(new_pos, psi, np.asarray(z, dtype=dt), new_grad, v.astype(dt), omega.astype(dt),
                        (distance + travelled).astype(dt), toppled0 | (margin < 0), oob, pitch, roll, theta, margin,
                        slip, motion.slip_lateral, motion.slip_yaw)
