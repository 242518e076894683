"""The MuJoCo fidelity study (``benchmarks/fidelity_mujoco.py``): its tiny version runs,
and its robot is the core's robot (geometry, height field, attitude), so that the study
cannot rot. Runs where the ``fidelity`` extra (MuJoCo) is installed."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import fidelity_mujoco as fm  # noqa: E402

from undulating_marl.core.robot import RobotConfig  # noqa: E402
from undulating_marl.core.terrain import GaussianHillsTerrain, SlopeTerrain  # noqa: E402


def test_the_height_field_is_the_terrain():
    import mujoco

    t = GaussianHillsTerrain.random(seed=3, n_hills=6)
    sim = fm.MujocoRobot(t, grid=257)
    mujoco.mj_forward(sim.model, sim.data)
    rng = np.random.default_rng(0)
    for x, y in rng.uniform(-90, 90, (20, 2)):
        geom = np.zeros(1, np.int32)
        dist = mujoco.mj_ray(sim.model, sim.data, np.array([x, y, 500.0]), np.array([0, 0, -1.0]),
                             np.array([1, 0, 0, 0, 0, 0], np.uint8), 1, -1, geom)
        assert abs((500.0 - dist) - float(t.height(np.float64(x), np.float64(y)))) < 0.05


def test_a_robot_standing_on_a_plane_has_the_cores_attitude():
    robot = RobotConfig()
    for deg, psi in ((0.0, 0.0), (10.0, 0.0), (15.0, math.pi / 2), (12.0, 2.0)):
        t = SlopeTerrain(slope_x=math.tan(math.radians(deg)), slope_y=0.0, bounds=(-30, 30, -30, 30))
        sim = fm.MujocoRobot(t, grid=65)
        sim.place(0.0, 0.0, psi, settle=0.5)
        s = sim.state()
        ours = fm.kinematic_pose(t, robot, s["x"], s["y"], s["psi"])
        for k in ("pitch", "roll", "theta"):
            assert abs(s[k] - ours[k]) < math.radians(0.3), (deg, psi, k, s[k], ours[k])
        assert s["lean"] < 0.5


def test_the_mjcf_puts_wheels_casters_and_mass_where_robotconfig_says():
    robot = RobotConfig()
    xml = fm.robot_mjcf(robot, (9, 9, 10.0, 10.0, 1.0), (0.0, 0.0, 0.0), axle="rear")
    assert f'pos="{-robot.wheelbase / 2} {robot.track_width / 2} 0"' in xml  # left driven wheel, rear
    assert f'size="{robot.r2} 0.06"' in xml and f'size="{robot.r1}"' in xml
    assert f'<inertial pos="{robot.cog_offset} 0 {robot.cog_height - robot.r2}" mass="{fm.MASS}"' in xml
    with pytest.raises(ValueError, match="axle"):
        fm.robot_mjcf(robot, (9, 9, 10.0, 10.0, 1.0), (0.0, 0.0, 0.0), axle="middle")


def test_the_quick_study_writes_its_report(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "fidelity_mujoco.py"), "--quick", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    text = (tmp_path / "fidelity.md").read_text()
    assert "| rear | 10 | uphill |" in text and "| rear | 10 | across |" in text
    assert (tmp_path / "fidelity.json").exists()
