"""How real is the kinematic robot? The core's robot against the same robot in MuJoCo.

Our robot is kinematic: it drives exactly the commanded arc on the surface, never slips,
its attitude is that of the ground under its centre, and it topples when the
support-rectangle margin crosses zero (``undulating_marl.core.robot``). Here the default
robot (``RobotConfig()``) is built in MuJoCo with mass and contacts, on a MuJoCo height
field sampled from the same terrain, and driven by the same wheel speeds:

* geometry from ``RobotConfig``: two driven wheels of radius ``r2`` on the rear axle
  (``x = -wheelbase / 2``, ``track_width`` apart), two casters of radius ``r1`` at the
  front corners (frictionless spheres: a free caster resists no direction), the centre
  of gravity ``cog_offset`` ahead of the centre and ``cog_height`` above the ground;
* :data:`MASS` kg of body (``RobotConfig`` has no mass; the kinematic model needs none),
  :data:`WHEEL_MASS` kg per wheel, tyre friction :data:`FRICTION`, velocity-servo wheel
  motors (gain :data:`KV`, torque limit :data:`TORQUE` N m), time step 2 ms;
* commands ``(v, omega)``, limited by ``robot.limit_commands`` as in the core, become
  wheel speeds ``(v -+ omega W / 2) / r2``.

What is compared, each 0.1 s:

* **attitude**: MuJoCo's pitch, roll and theta against the core's at MuJoCo's own
  position and heading (so that path drift does not count twice);
* **path**: where MuJoCo's robot ends against where the core's does, from the same start
  under the same commands, per metre the core drove;
* **toppling**: MuJoCo's robot has toppled when its up axis leans more than
  :data:`TOPPLE_LEAN` degrees from the ground's normal under it (wheels off the
  ground); the core's, when its margin is below 0.

Command sequences: straight runs up, down and across planes of 0-45 degrees; circles and
turning on the spot on flat and sloped planes; and recorded episodes of the paper's
controller and of the shipped PPO policy on the default hills and on a real-DEM crop,
replayed robot by robot. ``python benchmarks/fidelity_mujoco.py`` (``make fidelity``,
extra ``fidelity``) writes ``benchmarks/results/fidelity.md``, ``fidelity.json`` and the
plots ``fidelity_*.png``; ``--quick`` runs one slope for a few seconds (the test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from undulating_marl.core import robot as rb  # noqa: E402
from undulating_marl.core.motion.dynamic import Dynamic  # noqa: E402
from undulating_marl.core.motion.traction import AXLES, Traction, axle_load  # noqa: E402
from undulating_marl.core.robot import RobotConfig, SimConfig  # noqa: E402
from undulating_marl.core.terrain import SlopeTerrain, Terrain  # noqa: E402

try:
    import mujoco
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError("the fidelity study needs MuJoCo: pip install 'undulating_marl[fidelity]'") from exc

#: Body mass (kg): a field robot of this size (1.2 m x 1.4 m support, CoG 0.8 m up).
MASS = 60.0
#: Mass of each driven wheel (kg); casters 0.5 kg each.
WHEEL_MASS = 2.0
#: Tyre-ground friction coefficient (rubber on dry soil or grass: about 0.6-1.0).
FRICTION = 0.9
#: Wheel velocity servo gain (N m per rad/s) and torque limit (N m).
KV = 400.0
TORQUE = 150.0
#: MuJoCo's time step (s).
TIMESTEP = 0.002
#: A MuJoCo robot whose up axis leans this far from the ground's normal (degrees) has toppled.
TOPPLE_LEAN = 20.0
#: Samples per side of the height field built from a terrain.
GRID = 257
#: Sampling period of the comparison (s).
SAMPLE = 0.1

SIM = SimConfig(dtype="float64")


def robot_mjcf(robot: RobotConfig, hfield: tuple[int, int, float, float, float], centre: tuple[float, float, float],
               friction: float = FRICTION, mass: float = MASS, axle: str = "rear") -> str:
    """The MJCF of one robot on a height field ``(nrow, ncol, half_x, half_y, z_range)``
    whose lowest point is at height ``centre[2]``; the driven ``axle`` at the ``"rear"``
    (casters in front) or the ``"front"`` (``traction.AXLES``; the paper does not say)."""
    ax = axle_x(robot, axle)
    nrow, ncol, hx, hy, zr = hfield
    hw = robot.track_width / 2
    cz = robot.cog_height - robot.r2  # the body frame sits at the wheel axles' height
    ixx, iyy, izz = (mass * (robot.track_width ** 2 + 1.0) / 12, mass * (robot.wheelbase ** 2 + 1.0) / 12,
                     mass * (robot.wheelbase ** 2 + robot.track_width ** 2) / 12)
    wheel = (f'<geom type="cylinder" size="{robot.r2} 0.06" euler="1.5708 0 0" mass="{WHEEL_MASS}" group="1" '
             f'friction="{friction} 0.01 0.001"/>')
    caster = (f'type="sphere" size="{robot.r1}" mass="0.5" group="1" condim="1" priority="1" friction="0 0 0"')
    return f"""
<mujoco model="undulating_marl_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <asset><hfield name="ground" nrow="{nrow}" ncol="{ncol}" size="{hx} {hy} {zr} 1"/></asset>
  <default><geom solref="0.004 1" solimp="0.95 0.99 0.001"/></default>
  <worldbody>
    <geom name="ground" type="hfield" hfield="ground" group="0" pos="{centre[0]} {centre[1]} {centre[2]}"
          friction="{friction} 0.01 0.001"/>
    <body name="robot" pos="0 0 1">
      <freejoint name="root"/>
      <inertial pos="{robot.cog_offset} 0 {cz}" mass="{mass}" diaginertia="{ixx} {iyy} {izz}"/>
      <body name="wheel_left" pos="{ax} {hw} 0"><joint name="left" type="hinge" axis="0 1 0" damping="0.01"/>
        {wheel}</body>
      <body name="wheel_right" pos="{ax} {-hw} 0"><joint name="right" type="hinge" axis="0 1 0" damping="0.01"/>
        {wheel}</body>
      <geom name="caster_left" {caster} pos="{-ax} {hw} {robot.r1 - robot.r2}"/>
      <geom name="caster_right" {caster} pos="{-ax} {-hw} {robot.r1 - robot.r2}"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left" joint="left" kv="{KV}" forcerange="{-TORQUE} {TORQUE}"/>
    <velocity name="right" joint="right" kv="{KV}" forcerange="{-TORQUE} {TORQUE}"/>
  </actuator>
</mujoco>"""


def _quat(fwd: np.ndarray, left: np.ndarray, up: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.stack([fwd, left, up], axis=1).ravel())
    return q


def ground_frame(terrain: Terrain, x: float, y: float, psi: float) -> tuple[np.ndarray, ...]:
    """(point, forward, left, normal) of the ground under (x, y) for heading ``psi``, as the core sees it."""
    h, gx, gy = (float(a) for a in terrain.evaluate(np.float64(x), np.float64(y)))
    n = np.array([-gx, -gy, 1.0]) / math.sqrt(1.0 + gx * gx + gy * gy)
    e = np.array([math.cos(psi), math.sin(psi), gx * math.cos(psi) + gy * math.sin(psi)])
    left = np.cross(n, e)
    left /= np.linalg.norm(left)
    return np.array([x, y, h]), np.cross(left, n), left, n


def axle_x(robot: RobotConfig, axle: str) -> float:
    """Forward offset (m) of the driven axle's midpoint from the robot's centre (the
    traction model's, which also refuses an unknown ``axle``)."""
    return Traction(axle=axle).axle_x(robot)


def dynamic_settings(axle: str) -> Dynamic:
    """The dynamic model's settings for the MuJoCo robot below: its whole mass, the yaw
    inertia of its body's box plus its wheels and casters about the centre, its tyre
    friction and servo torque limit."""
    robot = RobotConfig()
    body = MASS * (robot.wheelbase ** 2 + robot.track_width ** 2) / 12
    corners = (0.25 * robot.wheelbase ** 2 + 0.25 * robot.track_width ** 2)
    body += MASS * robot.cog_offset ** 2  # the body's inertia sits at its centre of gravity
    return Dynamic(mass=MASS + 2 * WHEEL_MASS + 1.0, yaw_inertia=body + (2 * WHEEL_MASS + 1.0) * corners,
                   friction=FRICTION, axle=axle, wheel_torque=TORQUE)


class MujocoRobot:
    """The robot of ``robot`` in MuJoCo on ``terrain`` (a height field of ``grid`` x ``grid``
    samples over its bounds)."""

    def __init__(self, terrain: Terrain, robot: RobotConfig | None = None, grid: int = GRID,
                 friction: float = FRICTION, axle: str = "rear"):
        self.terrain, self.robot, self.axle = terrain, robot or RobotConfig(), axle
        b = terrain.bounds
        _, _, h = terrain.sample_grid(grid, grid)  # rows along +y: MuJoCo's order
        zmin, zr = float(h.min()), max(float(h.max() - h.min()), 1e-3)
        xml = robot_mjcf(self.robot, (grid, grid, (b.xmax - b.xmin) / 2, (b.ymax - b.ymin) / 2, zr),
                         ((b.xmin + b.xmax) / 2, (b.ymin + b.ymax) / 2, zmin), friction, axle=axle)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.model.hfield_data[:] = ((h - zmin) / zr).ravel()
        self.data = mujoco.MjData(self.model)
        self.body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "robot")

    def place(self, x: float, y: float, psi: float, settle: float = 1.0) -> None:
        """Put the robot at rest on the ground at (x, y) facing ``psi``, then let it settle
        for ``settle`` seconds with its wheels held."""
        p, e, left, n = ground_frame(self.terrain, x, y, psi)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:3] = p + n * (self.robot.r2 + 0.002)
        self.data.qpos[3:7] = _quat(e, left, n)
        mujoco.mj_forward(self.model, self.data)
        self.drive(0.0, 0.0, settle)

    def drive(self, v: float, omega: float, seconds: float) -> None:
        """Wheel speeds for commands (v, omega), limited as the core limits them, for ``seconds``."""
        lv, lw = rb.limit_commands(np.float64(v), np.float64(omega), self.robot)
        hw = self.robot.track_width / 2
        self.data.ctrl[0] = (float(lv) - float(lw) * hw) / self.robot.r2
        self.data.ctrl[1] = (float(lv) + float(lw) * hw) / self.robot.r2
        for _ in range(int(round(seconds / TIMESTEP))):
            mujoco.mj_step(self.model, self.data)

    def state(self) -> dict[str, float]:
        """Ground point under the centre, heading, pitch, roll, theta, and the lean of the
        body's up axis from the ground's normal there (degrees)."""
        rmat = self.data.xmat[self.body].reshape(3, 3)
        fwd, left, up = rmat[:, 0], rmat[:, 1], rmat[:, 2]
        p = self.data.xpos[self.body] - up * self.robot.r2
        _, _, _, n = ground_frame(self.terrain, float(p[0]), float(p[1]), 0.0)
        return {"x": float(p[0]), "y": float(p[1]), "psi": float(math.atan2(fwd[1], fwd[0])),
                "speed": float(self.data.qvel[:3] @ fwd), "lateral": float(self.data.qvel[:3] @ left),
                "yaw_rate": float(self.data.qvel[5]),
                "pitch": float(math.asin(np.clip(fwd[2], -1, 1))), "roll": float(math.asin(np.clip(left[2], -1, 1))),
                "theta": float(abs(fwd[2])), "lean": float(math.degrees(math.acos(np.clip(up @ n, -1, 1))))}


def kinematic_pose(terrain: Terrain, robot: RobotConfig, x: float, y: float, psi: float) -> dict[str, float]:
    """The core's pitch, roll, theta and margin for a robot at (x, y) facing ``psi``."""
    st = rb.init_state(np.array([[x, y]]), np.array([psi]), terrain, SIM)
    p = rb.pose(st, robot)
    return {"pitch": float(p.pitch[0]), "roll": float(p.roll[0]), "theta": float(p.theta[0]),
            "margin": float(p.margin[0])}


def compare(terrain: Terrain, start: tuple[float, float, float], commands: np.ndarray, dt: float,
            robot: RobotConfig | None = None, sim: MujocoRobot | None = None) -> dict[str, Any]:
    """Drive both robots from ``start`` = (x, y, psi) under ``commands`` (K, 2) of ``dt``
    seconds each (see the module docstring).

    Two path measures: **open loop**, the gap between where the two robots end after all
    K commands, over the distance the core drove (drift, as a replayed plan would see
    it); and **one step**, the core restarted from MuJoCo's state at every command and
    compared with MuJoCo at the command's end, summed over the commands and divided by
    the distance (what a policy that observes and acts every ``dt`` sees). Attitude is
    compared every :data:`SAMPLE` seconds at MuJoCo's pose. Outcome: ``toppled`` (lean
    past :data:`TOPPLE_LEAN`), ``slid`` (a one-step error above 25% of the step's
    commanded distance, or over 0.3 m), ``left the field`` or ``tracked``."""
    robot = robot or RobotConfig()
    sim = sim or MujocoRobot(terrain, robot)
    sim.place(*start)
    s0 = sim.state()
    fine = SimConfig(dt=SAMPLE, dtype="float64")
    step_cfg = SimConfig(dt=dt, dtype="float64", substeps=max(1, int(round(dt / SAMPLE))))
    core = rb.init_state(np.array([[s0["x"], s0["y"]]]), np.array([s0["psi"]]), terrain, fine)
    sub = max(1, int(round(dt / SAMPLE)))
    err: dict[str, list[float]] = {"pitch": [], "roll": [], "theta": []}
    lean, one_gap, one_dist, one_heading, trac_gap = [], 0.0, 0.0, [], 0.0
    trac = dataclasses.replace(robot, traction=Traction(friction=FRICTION, axle=sim.axle))
    dyn = dataclasses.replace(robot, motion="dynamic", traction=None, dynamic=dynamic_settings(sim.axle))
    dyn_core = rb.init_state(np.array([[s0["x"], s0["y"]]]), np.array([s0["psi"]]), terrain, fine)
    dyn_gap = 0.0
    dyn_topple = None
    last_w = 0.0
    trac_core = rb.init_state(np.array([[s0["x"], s0["y"]]]), np.array([s0["psi"]]), terrain, fine)
    last_v = 0.0
    topple_mj = topple_core = None
    outcome = "tracked"
    b = terrain.bounds
    t = 0.0
    for v, w in np.asarray(commands, dtype=np.float64):
        s_k = sim.state()
        ahead = rb.step(rb.init_state(np.array([[s_k["x"], s_k["y"]]]), np.array([s_k["psi"]]), terrain, step_cfg),
                        v, w, terrain, robot, step_cfg)
        # the core with its traction option, from MuJoCo's state and slip speed
        st_k = rb.init_state(np.array([[s_k["x"], s_k["y"]]]), np.array([s_k["psi"]]), terrain, step_cfg)
        st_k = dataclasses.replace(st_k, slip=np.array([s_k["speed"] - last_v]))
        with_traction = rb.step(st_k, v, w, terrain, trac, step_cfg)
        # the dynamic robot, from MuJoCo's state and velocities
        lv, lw = rb.limit_commands(np.float64(last_v), np.float64(last_w), robot)
        sd_k = dataclasses.replace(st_k, v=np.array([float(lv)]), omega=np.array([float(lw)]),
                                   slip=np.array([s_k["speed"] - float(lv)]), slip_lateral=np.array([s_k["lateral"]]),
                                   slip_yaw=np.array([s_k["yaw_rate"] - float(lw)]))
        with_dynamic = rb.step(sd_k, v, w, terrain, dyn, step_cfg)
        last_v = float(v)
        last_w = float(w)
        for _ in range(sub):
            sim.drive(v, w, SAMPLE)
            core = rb.step(core, v, w, terrain, robot, fine)
            trac_core = rb.step(trac_core, v, w, terrain, trac, fine)
            dyn_core = rb.step(dyn_core, v, w, terrain, dyn, fine)
            if dyn_topple is None and bool(dyn_core.toppled[0]):
                dyn_topple = t + SAMPLE
            t += SAMPLE
            s = sim.state()
            ours = kinematic_pose(terrain, robot, s["x"], s["y"], s["psi"])
            for key in err:
                err[key].append(s[key] - ours[key])
            lean.append(s["lean"])
            if topple_mj is None and s["lean"] > TOPPLE_LEAN:
                topple_mj = t
            if topple_core is None and float(rb.pose(core, robot).margin[0]) < 0:
                topple_core = t
        s = sim.state()
        gap = math.hypot(s["x"] - float(ahead.pos[0, 0]), s["y"] - float(ahead.pos[0, 1]))
        one_gap += gap
        trac_gap += math.hypot(s["x"] - float(with_traction.pos[0, 0]), s["y"] - float(with_traction.pos[0, 1]))
        dyn_gap += math.hypot(s["x"] - float(with_dynamic.pos[0, 0]), s["y"] - float(with_dynamic.pos[0, 1]))
        one_dist += float(ahead.distance[0])
        one_heading.append(math.degrees(float(np.angle(np.exp(1j * (s["psi"] - float(ahead.psi[0])))))))
        if outcome == "tracked" and gap > max(0.3, 0.25 * abs(v) * dt):
            outcome = "slid"
        if topple_mj is not None:
            outcome = "toppled"
            break
        if not (b.xmin + 5 < s["x"] < b.xmax - 5 and b.ymin + 5 < s["y"] < b.ymax - 5):
            outcome = "left the field"
            break
    s = sim.state()
    distance = float(core.distance[0])
    gap = math.hypot(s["x"] - float(core.pos[0, 0]), s["y"] - float(core.pos[0, 1]))
    a = {k: np.degrees(np.asarray(v)) for k, v in err.items()}
    return {"rmse_deg": {k: float(np.sqrt(np.mean(v ** 2))) for k, v in a.items()},
            "max_abs_deg": {k: float(np.max(np.abs(v))) for k, v in a.items()},
            "distance_m": distance, "end_gap_m": gap, "path_error": gap / distance if distance > 0.5 else None,
            "one_step_error": one_gap / one_dist if one_dist > 0.5 else None, "one_step_gap_m": one_gap,
            "traction_one_step_gap_m": trac_gap,
            "traction_end_gap_m": math.hypot(s["x"] - float(trac_core.pos[0, 0]), s["y"] - float(trac_core.pos[0, 1])),
            "dynamic_one_step_gap_m": dyn_gap,
            "dynamic_end_gap_m": math.hypot(s["x"] - float(dyn_core.pos[0, 0]), s["y"] - float(dyn_core.pos[0, 1])),
            "dynamic_toppled_at": dyn_topple,
            "one_step_heading_rmse_deg": float(np.sqrt(np.mean(np.square(one_heading)))) if one_heading else 0.0,
            "heading_gap_deg": float(np.degrees(np.angle(np.exp(1j * (s["psi"] - float(core.psi[0])))))),
            "mj_toppled_at": topple_mj, "core_toppled_at": topple_core, "max_lean_deg": float(max(lean)),
            "outcome": outcome, "seconds": t}


# ------------------------------------------------------------------ the command sequences
DIRECTIONS = {"uphill": 0.0, "downhill": math.pi, "across": math.pi / 2}


def slope_runs(angles: list[float], seconds: float = 10.0, speed: float = 1.0,
               axles: tuple[str, ...] = AXLES) -> list[dict[str, Any]]:
    """Straight runs up, down and across planes of each angle (degrees), from standing,
    for each place of the driven axle."""
    out = []
    for deg in angles:
        terrain = SlopeTerrain(slope_x=math.tan(math.radians(deg)), slope_y=0.0, bounds=(-100, 100, -100, 100))
        for axle in axles:
            sim = MujocoRobot(terrain, grid=65, axle=axle)
            for name, psi in DIRECTIONS.items():
                r = compare(terrain, (0.0, 0.0, psi), np.array([[speed, 0.0]]), seconds, sim=sim)
                static = kinematic_pose(terrain, RobotConfig(), 0.0, 0.0, psi)["margin"]
                out.append({"kind": "slope", "axle": axle, "angle_deg": deg, "direction": name,
                            "core_margin": static, **r})
    return out


def manoeuvre_runs(seconds: float = 30.0) -> list[dict[str, Any]]:
    """Circles (v 1 m/s, omega 0.2 rad/s: 5 m radius) and turning on the spot (0.5 rad/s)."""
    out = []
    for deg in (0.0, 10.0, 20.0):
        terrain = SlopeTerrain(slope_x=math.tan(math.radians(deg)), slope_y=0.0)
        sim = MujocoRobot(terrain)
        for name, cmd, secs in (("circle", (1.0, 0.2), seconds), ("turn_on_spot", (0.0, 0.5), seconds / 3)):
            r = compare(terrain, (0.0, 0.0, 0.0), np.tile(cmd, (int(round(secs / 1.2)), 1)), 1.2, sim=sim)
            out.append({"kind": name, "angle_deg": deg, **r})
    return out


def record_episode(settings: dict[str, Any], policy: str, seed: int, options: dict[str, Any] | None = None,
                   max_steps: int | None = None) -> dict[str, Any]:
    """One episode of ``policy`` in the PettingZoo env: its terrain, every robot's start
    pose and its limited commands (v, omega) per step (zero once its robot stopped)."""
    import undulating_marl as um
    from undulating_marl.tools.measures import make_policy

    env = um.parallel_env(**settings)
    obs, _ = env.reset(seed=seed, options=options)
    act = make_policy(policy, env, seed=seed)
    w = env.unwrapped.world
    start = np.c_[w.robots.pos[0], w.robots.psi[0]].astype(np.float64)
    cmds = []
    while env.agents and (max_steps is None or len(cmds) < max_steps):
        obs, *_ = env.step(act(obs))
        cmds.append(np.c_[w.robots.v[0], w.robots.omega[0]].astype(np.float64))
    return {"terrain": w.terrain, "dt": float(w.sim.dt), "start": start, "commands": np.array(cmds),
            "toppled": w.robots.toppled[0].copy()}


def episode_runs(max_steps: int | None = None, robots: int | None = None) -> list[dict[str, Any]]:
    """The paper's controller (with and without tilt stabilisation) and the shipped PPO
    policy on the default hills (the default scenario), and the paper's controller on
    real-DEM crop 10, replayed robot by robot from the recorded commands."""
    from undulating_marl.tools.evaluation import SHIPPED_MODEL

    cases = [("default hills", {}, None, "paper", 10000), ("default hills", {}, None, "paper_no_tilt", 10001),
             ("real DEM crop 10", {"terrain": "real"}, {"field": 10}, "paper", 10002)]
    if os.path.exists(SHIPPED_MODEL):
        cases.append(("default hills", {}, None, SHIPPED_MODEL, 10003))
    out = []
    for where, settings, options, policy, seed in cases:
        ep = record_episode(settings, policy, seed, options, max_steps)
        sim = MujocoRobot(ep["terrain"])
        label = "ppo_gathering" if policy == SHIPPED_MODEL else policy
        n = ep["start"].shape[0] if robots is None else min(robots, ep["start"].shape[0])
        for i in range(n):
            moving = np.abs(ep["commands"][:, i]).sum(axis=1) > 0
            if not moving.any():
                continue
            last = int(np.flatnonzero(moving)[-1]) + 1
            r = compare(ep["terrain"], tuple(ep["start"][i]), ep["commands"][:last, i], ep["dt"], sim=sim)
            out.append({"kind": "episode", "where": where, "policy": label, "seed": seed, "robot": i, **r})
    return out


# ------------------------------------------------------------------ the report
def _fmt(x: Any, f: str = ".2f") -> str:
    return "-" if x is None else format(x, f)


def slip_onset_deg(robot: RobotConfig, axle: str, direction: str, friction: float = FRICTION) -> float | None:
    """The slope (degrees) from which the driven wheels cannot hold the robot on a plane,
    quasi-statically: the load on the driven axle from the moments about the casters'
    contact line, ``N = m g ((c - x_c) cos a - h sin a) / (x_a - x_c)`` (pitch ``a``, nose
    up positive; axle at ``x_a``, casters at ``x_c``, centre of gravity ``c`` ahead of the
    centre and ``h`` up), against the gravity along the slope, ``m g |sin a| <= mu N``.
    None: they hold up to 60 degrees. What a traction option would build on."""
    traction = Traction(friction=friction, axle=axle)
    sign = {"uphill": 1.0, "downhill": -1.0}[direction]
    for tenth in range(0, 601):
        a = sign * math.radians(tenth / 10)
        load = float(axle_load(np.float64(math.sin(a)), np.float64(math.cos(a)), robot, traction))
        if abs(math.sin(a)) > friction * load:
            return tenth / 10
    return None


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0.5 else None


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def good_up_to(slope: list[dict[str, Any]], axle: str, direction: str) -> float | None:
    """The steepest slope up to which every run of ``axle`` and ``direction`` meets the
    thresholds: pitch and roll RMSE under 2 degrees, one-step path error under 5%, tracked."""
    best = None
    for r in sorted((r for r in slope if r["axle"] == axle and r["direction"] == direction),
                    key=lambda r: r["angle_deg"]):
        ok = (r["rmse_deg"]["pitch"] < 2 and r["rmse_deg"]["roll"] < 2 and r["outcome"] == "tracked"
              and (r["one_step_error"] or 0) < 0.05)
        if not ok:
            break
        best = r["angle_deg"]
    return best


def report(results: list[dict[str, Any]], seconds: float, out: str, plots: bool = True) -> str:
    """``fidelity.md`` (returned), ``fidelity.json`` and the plots into ``out``."""
    os.makedirs(out, exist_ok=True)
    tip = {k: math.degrees(v) for k, v in rb.tipping_angles(RobotConfig()).items()}
    key_of = {"uphill": "nose_up", "downhill": "nose_down", "across": "sideways"}
    slope = [r for r in results if r["kind"] == "slope"]
    md = ["# Fidelity of the kinematic robot against MuJoCo", "",
          f"Generated by `python benchmarks/fidelity_mujoco.py` (`make fidelity`) in {seconds:.0f} s, MuJoCo "
          f"{mujoco.__version__}. The default robot in MuJoCo: {MASS:g} kg, tyre friction {FRICTION:g}, "
          f"frictionless casters, wheel servos of {KV:g} N m s/rad limited to {TORQUE:g} N m. The core's tipping "
          f"angles: nose down {tip['nose_down']:.1f}, nose up {tip['nose_up']:.1f}, sideways "
          f"{tip['sideways']:.1f} degrees. Attitude: MuJoCo minus the core at MuJoCo's own pose, every 0.1 s. "
          "Path: one step, the core restarted from MuJoCo's state at every command (what a policy acting every "
          "step sees), and open loop, the end-point gap after all commands; both over the distance the core "
          "drove. Thresholds: pitch and roll RMSE under 2 degrees, path error under 5%.", ""]
    if slope:
        md += ["## Where the kinematic model is good enough", "",
               "The steepest plane on which every run met the thresholds (pitch and roll RMSE < 2 degrees, one-step "
               "path error < 5%, no slide, no topple), by the place of the driven axle:", "",
               "| axle | uphill | downhill | across |", "|---|---:|---:|---:|"]
        for axle in sorted({r["axle"] for r in slope}, reverse=True):
            cells = [_fmt(good_up_to(slope, axle, d), "g") for d in DIRECTIONS]
            md.append(f"| {axle} | " + " | ".join(f"{c} deg" if c != "-" else "none" for c in cells) + " |")
        md += ["", "## Straight runs on planes (10 s at 1 m/s from standing)", "",
               "| axle | slope (deg) | direction | pitch RMSE | roll RMSE (deg) | one-step path error: kinematic / "
               "traction / dynamic | open-loop path error: kinematic / traction / dynamic | heading gap (deg) | "
               "outcome | core margin |",
               "|---|---:|---|---:|---:|---|---|---:|---|---:|"]
        for r in slope:
            md.append(f"| {r['axle']} | {r['angle_deg']:g} | {r['direction']} | {r['rmse_deg']['pitch']:.2f} | "
                      f"{r['rmse_deg']['roll']:.2f} | {_pct(r['one_step_error'])} / "
                      f"{_pct(_ratio(r['traction_one_step_gap_m'], r['distance_m']))} / "
                      f"{_pct(_ratio(r['dynamic_one_step_gap_m'], r['distance_m']))} | {_pct(r['path_error'])} / "
                      f"{_pct(_ratio(r['traction_end_gap_m'], r['distance_m']))} / "
                      f"{_pct(_ratio(r['dynamic_end_gap_m'], r['distance_m']))} | "
                      f"{r['heading_gap_deg']:.1f} | {r['outcome']}"
                      + (f" at {r['mj_toppled_at']:.1f} s" if r["outcome"] == "toppled" else "")
                      + f" | {r['core_margin']:.2f} |")
        md.append("")
        for axle in sorted({r["axle"] for r in slope}, reverse=True):
            rs = [r for r in slope if r["axle"] == axle]
            near = [r for r in rs if abs(r["angle_deg"] - tip[key_of[r["direction"]]]) <= 10]
            agree = [(r["outcome"] == "toppled") == (r["core_margin"] < 0) for r in near]
            dyn_agree = [(r["outcome"] == "toppled") == (r.get("dynamic_toppled_at") is not None) for r in near]
            md.append(f"Axle at the {axle}: the topple prediction agrees with MuJoCo on {sum(agree)} of "
                      f"{len(agree)} runs within 10 degrees of the core's tipping angle "
                      f"({100 * sum(agree) / max(len(agree), 1):.0f}%) for the static margin, and on "
                      f"{sum(dyn_agree)} ({100 * sum(dyn_agree) / max(len(dyn_agree), 1):.0f}%) for the dynamic "
                      f"robot's.")
            for name, key in key_of.items():
                runs = sorted((r for r in rs if r["direction"] == name), key=lambda r: r["angle_deg"])
                first = next((r["angle_deg"] for r in runs if r["outcome"] == "toppled"), None)
                slid = next((r["angle_deg"] for r in runs if r["outcome"] != "tracked"), None)
                onset = slip_onset_deg(RobotConfig(), axle, name) if name != "across" else None
                md.append(f"- {name}: MuJoCo's robot first slid or toppled at {_fmt(slid, 'g')} and first "
                          f"toppled at {_fmt(first, 'g')} degrees; the core's margin says it tips at {tip[key]:.1f}"
                          + (f"; the quasi-static load transfer says the wheels slip from {onset:.1f}"
                             if onset is not None else "") + ".")
            md.append("")
    other = [r for r in results if r["kind"] in ("circle", "turn_on_spot")]
    if other:
        md += ["## Circles and turning on the spot (rear axle)", "",
               "Circle: v 1 m/s, omega 0.2 rad/s for 30 s; on the spot: omega 0.5 rad/s for 10 s; commands of "
               "1.2 s. One-step gap: the mean distance between MuJoCo and the core after each command, for the "
               "kinematic core (turning about the support's centre) and with its traction option (turning about "
               "the driven axle's midpoint, sliding where friction gives out).", "",
               "| manoeuvre | slope (deg) | pitch RMSE | roll RMSE (deg) | one-step gap (m): kinematic / traction / "
               "dynamic | "
               "open-loop gap (m) | heading gap (deg) | outcome |", "|---|---:|---:|---:|---|---:|---:|---|"]
        for r in other:
            k = max(1, round(r["seconds"] / 1.2))
            md.append(f"| {r['kind']} | {r['angle_deg']:g} | {r['rmse_deg']['pitch']:.2f} | "
                      f"{r['rmse_deg']['roll']:.2f} | {r['one_step_gap_m'] / k:.3f} / {r['traction_one_step_gap_m'] / k:.3f}"
                      f" / {r['dynamic_one_step_gap_m'] / k:.3f} | "
                      f"{r['end_gap_m']:.2f} | {r['heading_gap_deg']:.1f} | {r['outcome']} |")
        md.append("")
    eps = [r for r in results if r["kind"] == "episode"]
    if eps:
        md += ["## Recorded episodes, replayed robot by robot (rear axle)", "",
               "Each robot's recorded commands from its recorded start. One-step path error: the gaps after "
               "every command summed over the robots, over the distance they drove; for the kinematic core and "
               "with its traction option.", "",
               "| terrain | policy | robots | pitch RMSE, median / max (deg) | roll RMSE, median / max (deg) | "
               "one-step path error: kinematic / traction / dynamic | open-loop path error, median | robots that slid | "
               "MuJoCo topples | core topples |", "|---|---|---:|---|---|---|---:|---:|---:|---:|"]
        groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for r in eps:
            groups.setdefault((r["where"], r["policy"]), []).append(r)
        for (where, pol), rs in groups.items():
            p = [r["rmse_deg"]["pitch"] for r in rs]
            q = [r["rmse_deg"]["roll"] for r in rs]
            dist = max(sum(r["distance_m"] for r in rs), 1e-9)
            one = sum(r["one_step_gap_m"] for r in rs) / dist
            axl = sum(r["traction_one_step_gap_m"] for r in rs) / dist
            dyn1 = sum(r["dynamic_one_step_gap_m"] for r in rs) / dist
            ol = [r["path_error"] for r in rs if r["path_error"] is not None]
            md.append(f"| {where} | `{pol}` | {len(rs)} | {np.median(p):.2f} / {max(p):.2f} | {np.median(q):.2f} / "
                      f"{max(q):.2f} | {_pct(one)} / {_pct(axl)} / {_pct(dyn1)} | "
                      f"{_pct(float(np.median(ol)) if ol else None)} | "
                      f"{sum(r['outcome'] == 'slid' for r in rs)} | {sum(r['outcome'] == 'toppled' for r in rs)} | "
                      f"{sum(r['core_toppled_at'] is not None for r in rs)} |")
        md.append("")
    text = "\n".join(md)
    with open(os.path.join(out, "fidelity.md"), "w") as f:
        f.write(text)
    with open(os.path.join(out, "fidelity.json"), "w") as f:
        json.dump({"mass": MASS, "friction": FRICTION, "kv": KV, "torque": TORQUE, "results": results}, f, indent=1)
    if plots and slope:
        _plots(slope, out)
    return text


def _plots(slope: list[dict[str, Any]], out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for axle, style in (("rear", "o-"), ("front", "s--")):
        for c, name in enumerate(DIRECTIONS):
            rs = sorted((r for r in slope if r["direction"] == name and r["axle"] == axle), key=lambda r: r["angle_deg"])
            if not rs:
                continue
            a = [r["angle_deg"] for r in rs]
            kw = {"color": f"C{c}", "label": f"{name}, axle {axle}"}
            axes[0].plot(a, [r["rmse_deg"]["pitch"] for r in rs], style, **kw)
            axes[1].plot(a, [r["rmse_deg"]["roll"] for r in rs], style, **kw)
            axes[2].plot(a, [100 * (r["one_step_error"] or np.nan) for r in rs], style, **kw)
    for ax, title in zip(axes, ("pitch RMSE (deg)", "roll RMSE (deg)", "one-step path error (% of distance)"), strict=True):
        ax.set_xlabel("slope (deg)")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].axhline(2.0, color="r", lw=0.8, ls="--")
    axes[1].axhline(2.0, color="r", lw=0.8, ls="--")
    axes[2].axhline(5.0, color="r", lw=0.8, ls="--")
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fidelity_slopes.png"), dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one slope, a few seconds (the test's version)")
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results"), help="output folder")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.quick:
        results = slope_runs([10.0], seconds=3.0, axles=("rear",))
    else:
        results = (slope_runs([0, 5, 10, 15, 20, 25, 30, 35, 40, 45]) + manoeuvre_runs()
                   + episode_runs())
    text = report(results, time.perf_counter() - t0, args.out, plots=not args.quick)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
