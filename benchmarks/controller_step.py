"""One full control step per robot: behaviours + negotiation + fuzzy motion control.

Teams of 3 and 15 robots in a ring (two neighbours each), 24-ray scans with
obstacles at random bearings, the light seen by half the team, messages from
the previous step. The baseline in the same run is the identical step with
the exact fuzzy inference in place of the tabulated control surface.

Last line: JSON with step_us_3 and step_us_15 (per robot step, control surface)
and targets (each target's verdict, see targets.py).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from targets import Target, report

from coopnav.core import (
    ControllerConfig,
    LightReading,
    Mounting,
    Perception,
    RangeScan,
    RobotController,
)
from coopnav.core.config import MotionConfig
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS


def make_inputs(n: int, steps: int, seed: int) -> list[list[Perception]]:
    rng = np.random.default_rng(seed)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 24)
    out = []
    for _ in range(steps):
        row = []
        for i in range(n):
            ranges = np.full(24, np.inf)
            if rng.random() < 0.5:
                ranges[rng.integers(0, 24, 3)] = rng.uniform(0.2, 1.4, 3)
            light = LightReading(float(rng.uniform(-1, 1))) if i % 2 == 0 else None
            row.append(Perception(float(rng.uniform(-0.2, 0.2)), RangeScan(angles, ranges), light))
        out.append(row)
    return out


def per_robot_step_us(n: int, cfg: ControllerConfig, steps: int = 600) -> float:
    robots = [
        RobotController(
            i,
            Mounting(math.cos(2 * math.pi * i / n) * 0.5, math.sin(2 * math.pi * i / n) * 0.3, 0.5),
            cfg,
            limits=LIMITS,
        )
        for i in range(n)
    ]
    inputs = make_inputs(n, steps, seed=n)
    best = math.inf
    for _ in range(3):
        t = 0.0
        t0 = time.perf_counter()
        for row in inputs:
            msgs = [r.message for r in robots]
            for i, r in enumerate(robots):
                nb = [m for m in (msgs[i - 1], msgs[(i + 1) % n]) if m is not None]
                r.step(row[i], nb, t)
            t += 1 / 60
        best = min(best, (time.perf_counter() - t0) / (steps * n))
    return best * 1e6


def main() -> None:
    fast = ControllerConfig()
    exact = ControllerConfig(motion=MotionConfig(use_surface=False))
    results = {}
    print(f"{'team':>6s}{'surface (us/robot)':>22s}{'exact (us/robot)':>20s}{'speed-up':>10s}")
    for n in (3, 15):
        s = per_robot_step_us(n, fast)
        x = per_robot_step_us(n, exact)
        results[n] = s
        print(f"{n:6d}{s:22.1f}{x:20.1f}{x / s:9.1f}x")
    verdicts = report(
        "targets (µs per robot step):",
        [Target(f"step_us_{n}", "<", 50.0, results[n]) for n in (3, 15)],
    )
    out = {"step_us_3": round(results[3], 2), "step_us_15": round(results[15], 2)}
    print(json.dumps({**out, "targets": verdicts}))


if __name__ == "__main__":
    main()
