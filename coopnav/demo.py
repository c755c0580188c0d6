"""``coopnav-negotiate``: watch a team negotiate its heading, no physics.

Robots in a chain (each hears the robots beside it) all see the goal straight
ahead; one of them also sees an obstacle. The plot shows every robot's
negotiated heading per round converging on a common, avoiding heading.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from coopnav.core import (
    ControllerConfig,
    LightReading,
    Mounting,
    Perception,
    RangeScan,
    RobotController,
    load_config,
)
from coopnav.core.geometry import circular_std


def run_chain(
    n: int, rounds: int, cfg: ControllerConfig, obstacle_deg: float, d_obs_m: float
) -> np.ndarray:
    robots = [
        RobotController(i, Mounting(0.5 - i / max(1, n - 1), 0.0, 0.5), cfg, 0.0) for i in range(n)
    ]
    angles = np.linspace(-math.pi / 2, math.pi / 2, 25)
    free = RangeScan(angles, np.full(25, np.inf))
    seen = np.full(25, np.inf)
    seen[int(np.argmin(np.abs(angles - math.radians(obstacle_deg))))] = d_obs_m
    p_free = Perception(0.0, free, LightReading(0.0))
    p_obs = Perception(0.0, RangeScan(angles, seen), LightReading(0.0))
    history = np.zeros((rounds, n))
    for k in range(rounds):
        msgs = [r.message for r in robots]
        for i, r in enumerate(robots):
            nb = [m for j in (i - 1, i + 1) if 0 <= j < n and (m := msgs[j]) is not None]
            r.step(p_obs if i == 0 else p_free, nb, k * cfg.control_period_s)
        history[k] = [r.theta_social_rad for r in robots]
    return history


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="coopnav-negotiate", description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=90)
    ap.add_argument(
        "--obstacle-deg",
        type=float,
        default=-25.0,
        help="bearing of the obstacle robot 0 sees (right is negative)",
    )
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("out/negotiate"))
    args = ap.parse_args(argv)
    if args.robots < 1:
        ap.error("--robots must be at least 1")
    try:
        cfg = load_config(args.config)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    h = run_chain(args.robots, args.rounds, cfg, args.obstacle_deg, 0.8)
    spread = [math.degrees(circular_std(list(row))) for row in h]
    for k in [*range(0, args.rounds, max(1, args.rounds // 9)), args.rounds - 1]:
        print(
            f"round {k:3d}: headings "
            + " ".join(f"{math.degrees(a):6.1f}" for a in h[k])
            + f"  spread {spread[k]:5.2f} deg"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(args.robots):
        ax.plot(np.degrees(h[:, i]), label=f"robot {i}" + (" (sees obstacle)" if i == 0 else ""))
    ax.set_xlabel("negotiation round")
    ax.set_ylabel("theta_social (deg)")
    ax.set_title("Negotiated team heading")
    ax.legend()
    fig.tight_layout()
    png = args.out / "negotiation.png"
    fig.savefig(png, dpi=110)
    print(
        f"final heading {math.degrees(h[-1, 0]):.1f} deg (goal at 0), spread "
        f"{spread[-1]:.3f} deg; picture: {png}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
