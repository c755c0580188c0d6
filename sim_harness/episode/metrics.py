"""Metrics of a run, computed from its record alone (see docs/experiments.md).

- completion time: sim time when the payload centre first comes within the
  goal radius (``None`` if it never does);
- collisions: events by class (major: the payload or a chassis touched an
  obstacle, or the obstacle was displaced; minor: only wheels touched);
- heading error: mean absolute angle between the payload's direction of
  travel and the team's negotiated heading (circular mean of the live robots'
  θ_social), over steps where the payload moves at ≥ 0.05 m/s and nobody
  backtracks;
- convergence error: circular standard deviation of the live robots'
  θ_social, averaged over the run;
- degree of cooperation: share of (robot, step) pairs, over live robots
  moving at ≥ 0.05 m/s, in which the robot moves in its required direction —
  within ``COOPERATION_TOLERANCE_DEG`` of θ_social, or of its body axis in the
  backtrack direction while backtracking.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from typing import Any

from coopnav.core.geometry import angle_diff, circular_mean, circular_std

MOVING_MPS = 0.05
COOPERATION_TOLERANCE_DEG = 90.0


def _live(robots: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in robots if not r["failed"] and r["theta_social_rad"] is not None]


def step_values(
    payload: dict[str, Any], robots: list[dict[str, Any]]
) -> tuple[float | None, float | None, float | None]:
    """One step's convergence error (deg), cooperation share and heading error (deg), from
    its /payload message and its /robots rows (None where the step has none)."""
    tol = math.radians(COOPERATION_TOLERANCE_DEG)
    live = _live(robots)
    thetas = [r["theta_social_rad"] for r in live]
    conv = math.degrees(circular_std(thetas)) if thetas else None
    good = total = 0
    for r in live:
        speed = math.hypot(r["vx_mps"], r["vy_mps"])
        if speed < MOVING_MPS:
            continue
        if r["state"] == "backtrack":
            required = r["yaw_rad"] + (0.0 if r["backtrack_dir"] > 0 else math.pi)
        else:
            required = r["theta_social_rad"]
        total += 1
        good += abs(angle_diff(math.atan2(r["vy_mps"], r["vx_mps"]), required)) < tol
    coop = good / total if total else None
    backtracking = any(r["state"] == "backtrack" for r in live)
    head = None
    if (
        thetas
        and not backtracking
        and math.hypot(payload["vx_mps"], payload["vy_mps"]) >= MOVING_MPS
    ):
        travel = math.atan2(payload["vy_mps"], payload["vx_mps"])
        head = math.degrees(abs(angle_diff(travel, circular_mean(thetas))))
    return conv, coop, head


def step_series(record: dict[str, list[Any]]) -> dict[str, list[float | None]]:
    """Per-step time series: t, convergence error (deg), cooperation share, heading error."""
    t, conv, coop, head = [], [], [], []
    for pay, rob in zip(record["/payload"], record["/robots"], strict=False):
        t.append(rob["t_s"])
        c, o, h = step_values(pay, rob["robots"])
        conv.append(c)
        coop.append(o)
        head.append(h)
    return {"t_s": t, "convergence_error_deg": conv, "cooperation": coop, "heading_error_deg": head}


def mean_or_none(xs: Iterable[float | None]) -> float | None:
    """Mean of the values that are not None; None when there are none."""
    vals = [x for x in xs if x is not None]
    return sum(vals) / len(vals) if vals else None


def compute_metrics(record: dict[str, list[Any]]) -> dict[str, Any]:
    run = record["/run"][0]
    radius = run["arena"]["goal_radius_m"]
    completion = next(
        (p["t_s"] for p in record["/payload"] if p["goal_distance_m"] <= radius), None
    )
    kinds = [c["kind"] for c in record["/collisions"]]
    series = step_series(record)
    # Cooperation over all (robot, step) pairs: weight each step by its movers.
    good = total = 0.0
    tol = math.radians(COOPERATION_TOLERANCE_DEG)
    for rob in record["/robots"]:
        for r in _live(rob["robots"]):
            if math.hypot(r["vx_mps"], r["vy_mps"]) < MOVING_MPS:
                continue
            required = (
                r["yaw_rad"] + (0.0 if r["backtrack_dir"] > 0 else math.pi)
                if r["state"] == "backtrack"
                else r["theta_social_rad"]
            )
            total += 1
            good += abs(angle_diff(math.atan2(r["vy_mps"], r["vx_mps"]), required)) < tol
    # Failed from the start, or later and not come back (an agent that died, or fell
    # silent for good); a robot failed for a while is ``recovered``.
    rows = record["/robots"]
    ever = {r["id"] for rob in rows for r in rob["robots"] if r["failed"]}
    at_end = {r["id"] for r in rows[-1]["robots"] if r["failed"]} if rows else set()
    failed = set(run["failed"]) | at_end
    last_t = record["/payload"][-1]["t_s"] if record["/payload"] else 0.0
    closest = min((p["goal_distance_m"] for p in record["/payload"]), default=None)
    pay = record["/payload"]
    path = sum(
        math.hypot(b["x_m"] - a["x_m"], b["y_m"] - a["y_m"]) for a, b in itertools.pairwise(pay)
    )
    # Time some robot followed a boundary out of a trap (coopnav.core.escape; records
    # written before it have no such field: 0).
    rate = run.get("control_hz") or 60.0
    escaping = sum(any(r.get("escape_side") is not None for r in rob["robots"]) for rob in rows)
    return {
        "reached": completion is not None,
        "completion_time_s": completion,
        "sim_time_s": last_t,
        "closest_to_goal_m": closest,
        "collisions": {"major": kinds.count("major"), "minor": kinds.count("minor")},
        "heading_error_deg": mean_or_none(series["heading_error_deg"]),
        "convergence_error_deg": mean_or_none(series["convergence_error_deg"]),
        "cooperation": good / total if total else None,
        "robots": run["robots"],
        "failed": len(failed),
        "failed_ids": sorted(failed),
        "recovered_ids": sorted(ever - failed),
        "escaping_s": escaping / rate,
        "path_m": path,
    }


def avoidance_series(record: dict[str, list[Any]], every: int = 6) -> dict[str, Any]:
    """The convergence bench's view of a record: the per-step convergence error and
    cooperation (every ``every``-th step) with whether any robot saw an obstacle then,
    and their means over the steps of avoiding (the paper's Fig. 17-18)."""
    s = step_series(record)
    seen = [any(r["d_obs_m"] is not None for r in m["robots"]) for m in record["/robots"]]
    avoid_conv = [
        c for c, a in zip(s["convergence_error_deg"], seen, strict=True) if a and c is not None
    ]
    avoid_coop = [c for c, a in zip(s["cooperation"], seen, strict=True) if a and c is not None]
    return {
        "series": {
            "t_s": s["t_s"][::every],
            "convergence_error_deg": s["convergence_error_deg"][::every],
            "cooperation": s["cooperation"][::every],
            "avoiding": seen[::every],
        },
        "avoidance": {
            "convergence_error_deg": mean_or_none(avoid_conv),
            "convergence_error_max_deg": max(avoid_conv) if avoid_conv else None,
            "cooperation": mean_or_none(avoid_coop),
            "steps": len(avoid_conv),
        },
    }


def payload_path(record: dict[str, list[Any]], every: int = 30) -> list[list[float | bool]]:
    """The payload centre's path, every ``every``-th step: [x, y, whether some robot
    followed a boundary then] (coopnav.core.escape)."""
    out: list[list[float | bool]] = []
    for p, rob in list(zip(record["/payload"], record["/robots"], strict=False))[::every]:
        follow = any(r.get("escape_side") is not None for r in rob["robots"])
        out.append([round(p["x_m"], 3), round(p["y_m"], 3), follow])
    return out
