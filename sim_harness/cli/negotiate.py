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

from coopnav.config_files import load_config
from coopnav.core import (
    ControllerConfig,
    ControlOutput,
    LightReading,
    Mounting,
    NeighbourState,
    Perception,
    RangeScan,
    RobotController,
)
from coopnav.core.geometry import circular_std
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS


class Chain:
    """Robots in a row; robot i hears robots i-1 and i+1 (at most two neighbours),
    each round using the messages its neighbours published in the round before (with
    ``negotiation.rounds`` > 1, several rounds a control period)."""

    def __init__(
        self,
        n: int,
        cfg: ControllerConfig | None = None,
        initial_headings: list[float] | None = None,
    ) -> None:
        self.cfg = cfg or ControllerConfig()
        init = initial_headings or [0.0] * n
        self.robots = [
            RobotController(
                i,
                Mounting(x_m=0.5 - i / max(1, n - 1), y_m=0.0, half_length_m=0.5),
                self.cfg,
                initial_heading_rad=init[i],
                limits=LIMITS,
            )
            for i in range(n)
        ]
        self.t = 0.0
        self.outputs: list[ControlOutput] = []

    def neighbours_of(self, i: int) -> list[NeighbourState]:
        return [
            m
            for j in (i - 1, i + 1)
            if 0 <= j < len(self.robots) and (m := self.robots[j].message) is not None
        ]

    def round(self, perceptions: list[Perception]) -> list[ControlOutput]:
        """One control period: every robot's first round, ``negotiation.rounds`` - 1
        relay rounds, then every robot drives."""
        robots = self.robots
        inbox = [self.neighbours_of(i) for i in range(len(robots))]
        for r, p, nb in zip(robots, perceptions, inbox, strict=True):
            r.negotiate(p, nb, self.t)
        for _ in range(self.cfg.negotiation.rounds - 1):
            inbox = [self.neighbours_of(i) for i in range(len(robots))]
            for r, nb in zip(robots, inbox, strict=True):
                r.relay(nb, self.t)
        self.outputs = [r.drive(self.t) for r in robots]
        self.t += self.cfg.control_period_s
        return self.outputs

    @property
    def headings(self) -> list[float]:
        return [r.theta_social_rad for r in self.robots]


def run_chain(
    n: int, rounds: int, cfg: ControllerConfig, obstacle_deg: float, d_obs_m: float
) -> np.ndarray:
    """Headings per round of a chain in which robot 0 also sees an obstacle."""
    angles = np.linspace(-math.pi / 2, math.pi / 2, 25)
    free = RangeScan(angles, np.full(25, np.inf))
    seen = np.full(25, np.inf)
    seen[int(np.argmin(np.abs(angles - math.radians(obstacle_deg))))] = d_obs_m
    p_free = Perception(0.0, free, LightReading(0.0))
    p_obs = Perception(0.0, RangeScan(angles, seen), LightReading(0.0))
    chain = Chain(n, cfg)
    history = np.zeros((rounds, n))
    for k in range(rounds):
        chain.round([p_obs] + [p_free] * (n - 1))
        history[k] = chain.headings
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
