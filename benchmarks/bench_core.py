"""Speed of the physics core: one control step of ``robot.step`` plus pose, batched.

10 robots per environment on a 256 x 256 heightmap (procedural field), batch sizes
1, 64, 1024 and 8192, float32 and float64, default SimConfig (1 arc sub-step, Heun
slope factor: two terrain lookups per step). Reports robot-steps per second (median of
repeats). Target (issue 2): >= 2 million robot-steps/s at batch 1024 on a 2-core
machine.

    python benchmarks/bench_core.py [--quick]
    python benchmarks/bench_core.py --traction   # the traction option against the kinematic step

``--dynamic`` does the same for ``RobotConfig(motion="dynamic")`` (``results/dynamic.md``;
target: at most 3x the kinematic step's cost). ``--traction`` times the same step at batch 1024 with ``RobotConfig(traction=Traction())``
(``undulating_marl.core.motion.traction``) beside the kinematic one, in one run, and writes
``results/traction.md``. Target (issue 18): at most 1.5x the kinematic step's cost.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine, median_rate, write_results  # noqa: E402

from undulating_marl.core.motion.dynamic import SWEEPS, Dynamic  # noqa: E402
from undulating_marl.core.robot import RobotConfig, SimConfig, init_state, pose, step  # noqa: E402
from undulating_marl.core.terrain import HeightmapTerrain, ProceduralTerrain  # noqa: E402

N_ROBOTS = 10
TARGET = 2_000_000


def bench(batch: int, dtype: str, repeats: int, motion: str | None = None) -> dict:
    terrain = HeightmapTerrain(ProceduralTerrain(seed=0, resolution=256).heightmap.heights,
                               cell_size=200 / 255, origin=(-100, -100))
    sim = SimConfig(dtype=dtype)
    robot = RobotConfig(motion=motion)  # "traction": RobotConfig(traction=Traction()), the defaults
    rng = np.random.default_rng(0)
    state = init_state(rng.uniform(-80, 80, (batch, N_ROBOTS, 2)), rng.uniform(-3, 3, (batch, N_ROBOTS)),
                       terrain, sim)
    v = rng.uniform(0.2, 1.0, (batch, N_ROBOTS)).astype(dtype)
    w = rng.uniform(-0.3, 0.3, (batch, N_ROBOTS)).astype(dtype)
    box = {"s": state}

    def one() -> None:
        box["s"] = step(box["s"], v, w, terrain, robot, sim)
        pose(box["s"], robot)

    r = median_rate(one, batch * N_ROBOTS, repeats=repeats)
    assert box["s"].pos.dtype == np.dtype(dtype)
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--traction", action="store_true", help="only the traction option against the kinematic step")
    ap.add_argument("--dynamic", action="store_true", help="only the dynamic robot against the kinematic step")
    args = ap.parse_args()
    repeats = 3 if args.quick else 7
    if args.traction:
        return traction_main(repeats)
    if args.dynamic:
        return dynamic_main(repeats)
    rows = []
    for dtype in ("float32", "float64"):
        for batch in (1, 64, 1024, 8192):
            r = bench(batch, dtype, repeats)
            rows.append({"batch": batch, "dtype": dtype, **r})
            print(f"{dtype} B={batch:5d}: {r['median']:>12,.0f} robot-steps/s "
                  f"(min {r['min']:,.0f}, max {r['max']:,.0f})", flush=True)
    info = machine()
    md = ["# Core step benchmark", "",
          f"Machine: {info['cpu']}, {info['cores']} cores; Python {info['python']}; "
          f"numpy {info['versions']['numpy']}; {info['date']}.", "",
          f"10 robots per env, 256x256 heightmap, `robot.step` + `robot.pose`, median of {repeats} repeats.", "",
          "| dtype | batch | robot-steps/s (median) | min | max |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        md.append(f"| {r['dtype']} | {r['batch']} | {r['median']:,.0f} | {r['min']:,.0f} | {r['max']:,.0f} |")
    hit = next(r for r in rows if r["batch"] == 1024 and r["dtype"] == "float32")["median"]
    md += ["", f"Target: >= {TARGET:,} robot-steps/s at batch 1024 (float32): "
           f"{'met' if hit >= TARGET else 'MISSED'} ({hit / TARGET:.2f}x)."]
    write_results("core", {"machine": info, "n_robots": N_ROBOTS, "rows": rows, "target": TARGET},
                  "\n".join(md) + "\n")
    print("\n".join(md))


def model_main(motion: str, title: str, label: str, target: float, note: str, repeats: int) -> None:
    """A motion model's step against the kinematic one, interleaved, at batch 1024:
    ``results/<motion>.md`` and ``.json``."""
    rows = []
    for dtype in ("float32", "float64"):
        kin, other = [], []
        for _ in range(3):  # interleaved, so that machine noise hits both alike
            kin.append(bench(1024, dtype, repeats)["median"])
            other.append(bench(1024, dtype, repeats, motion=motion)["median"])
        k, o = float(np.median(kin)), float(np.median(other))
        rows.append({"dtype": dtype, "kinematic": k, motion: o, "cost_ratio": k / o})
        print(f"{dtype}: kinematic {k:,.0f}, {motion} {o:,.0f} robot-steps/s: cost {k / o:.2f}x", flush=True)
    info = machine()
    md = [f"# {title}", "",
          f"Machine: {info['cpu']}, {info['cores']} cores; Python {info['python']}; "
          f"numpy {info['versions']['numpy']}; {info['date']}.", "",
          "Batch 1024, 10 robots per env, 256x256 heightmap, `robot.step` + `robot.pose`, the kinematic step "
          f"and {label} interleaved, 3 x {repeats} repeats each.", "",
          f"| dtype | kinematic (robot-steps/s) | {motion} (robot-steps/s) | {motion}'s cost |", "|---|---:|---:|---:|"]
    for r in rows:
        md.append(f"| {r['dtype']} | {r['kinematic']:,.0f} | {r[motion]:,.0f} | {r['cost_ratio']:.2f}x |")
    worst = max(r["cost_ratio"] for r in rows)
    md += ["", f"Target: at most {target:g}x the kinematic step: {'met' if worst <= target else 'MISSED'} "
           f"({worst:.2f}x). {note}"]
    write_results(motion, {"machine": info, "rows": rows, "target": target}, "\n".join(md) + "\n")
    print("\n".join(md))


def traction_main(repeats: int) -> None:
    """The traction option's step against the kinematic one."""
    model_main("traction", "Traction option benchmark", "the traction option", 1.5,
               "The traction route is numpy, one terrain lookup per sub-step (the kinematic kernels take two: "
               "Heun's slope factor); it takes the slope factor at each sub-step's start.", repeats)


def dynamic_main(repeats: int) -> None:
    """The dynamic robot's step against the kinematic one."""
    model_main("dynamic", "Dynamic robot benchmark", '`RobotConfig(motion="dynamic")`', 3.0,
               f"The dynamic step takes {Dynamic().substeps(1.2)} sub-steps of {Dynamic().substep:g} s, each "
               f"{SWEEPS} Gauss-Seidel sweeps of the wheels' friction impulses and a terrain query, in one kernel "
               "over chunks of robots; the kinematic step is one sub-step (`SimConfig.substeps` = 1) of two "
               "terrain queries.", repeats)


if __name__ == "__main__":
    main()
