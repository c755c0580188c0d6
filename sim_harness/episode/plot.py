"""The picture of a run: arena, obstacles, goal, the team every 300 control steps (the
payload and each robot at its mounting, its front wheels turned by the steering sent, a
failed robot in red), the path. ``coopnav-sim animate`` draws its frames with the same
pieces (sim_harness.view.animate)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Polygon, Rectangle

from sim_harness.episode.scene_shapes import WHEEL_X_M, WHEELS
from sim_harness.world.team import ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M

SNAPSHOT_EVERY = 300
LIVE_COLOUR = "tab:blue"
FAILED_COLOUR = "tab:purple"
WHEEL_HALF_LENGTH_M = 0.05  # drawn a wheel's radius either side of its axle
WHEEL_HALF_WIDTH_M = 0.012


def _team_outline(x: float, y: float, yaw: float, length: float, width: float):
    c, s = math.cos(yaw), math.sin(yaw)
    pts = []
    for dx, dy in (
        (length / 2, width / 2),
        (-length / 2, width / 2),
        (-length / 2, -width / 2),
        (length / 2, -width / 2),
    ):
        pts.append((x + c * dx - s * dy, y + s * dx + c * dy))
    return pts


def box_corners(
    x: float, y: float, yaw: float, hl: float, hw: float, dx: float = 0.0, dy: float = 0.0
) -> list[tuple[float, float]]:
    """The corners of a box of half sizes (hl, hw) centred at (dx, dy) in the frame of a
    body at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    cx, cy = x + c * dx - s * dy, y + s * dx + c * dy
    return _team_outline(cx, cy, yaw, 2 * hl, 2 * hw)


def robot_outlines(row: dict[str, Any]) -> list[list[tuple[float, float]]]:
    """A robot's chassis and its two front wheels (turned by its steering) from its
    /robots row, in world coordinates."""
    x, y, yaw = row["x_m"], row["y_m"], row["yaw_rad"]
    steer = row.get("steering_rad") or 0.0
    parts = [box_corners(x, y, yaw, ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M)]
    c, s = math.cos(yaw), math.sin(yaw)
    for _name, wy in WHEELS:
        wx, wyw = x + c * WHEEL_X_M - s * wy, y + s * WHEEL_X_M + c * wy
        parts.append(box_corners(wx, wyw, yaw + steer, WHEEL_HALF_LENGTH_M, WHEEL_HALF_WIDTH_M))
    return parts


def draw_robots(ax, rows: list[dict[str, Any]], alpha: float = 1.0) -> None:
    """Each robot as drawn by ``robot_outlines``: live ones blue, failed ones red."""
    for row in rows:
        colour = FAILED_COLOUR if row["failed"] else LIVE_COLOUR
        chassis, *wheels = robot_outlines(row)
        ax.add_patch(Polygon(chassis, closed=True, fc=colour, ec="k", lw=0.3, alpha=alpha))
        for w in wheels:
            ax.add_patch(Polygon(w, closed=True, fc="k", ec="none", alpha=alpha))


def _draw_team(ax, pose: dict[str, Any], layout: dict[str, Any], **style: Any) -> None:
    outline = _team_outline(
        pose["x_m"],
        pose["y_m"],
        pose["yaw_rad"],
        layout["payload_length_m"],
        layout["payload_width_m"],
    )
    ax.add_patch(Polygon(outline, closed=True, **style))


def plot_trajectory(
    record: dict[str, list[Any]], path: str | Path, result: dict[str, Any] | None = None
) -> Path:
    run = record["/run"][0]
    arena = run["arena"]
    goal = arena["goals"][run["goal_index"]]
    lay = run["layout"]
    w, h = arena["size_m"]
    fig, ax = plt.subplots(figsize=(7, 7 * h / w if w else 7))
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.0, ec="0.4"))
    for ob in arena["obstacles"]:
        ax.add_patch(Circle((ob["x_m"], ob["y_m"]), ob["radius_m"], color="black"))
    ax.add_patch(
        Circle(
            (goal["x_m"], goal["y_m"]),
            arena["goal_radius_m"],
            color="tab:green",
            alpha=0.35,
            label="goal area",
        )
    )
    ax.plot(goal["x_m"], goal["y_m"], marker="*", color="gold", ms=14, mec="k", label="light")
    poses = record["/payload"]
    robots = record["/robots"]
    if poses:
        xs = [p["x_m"] for p in poses]
        ys = [p["y_m"] for p in poses]
        for k in range(SNAPSHOT_EVERY, len(poses) - 1, SNAPSHOT_EVERY):
            _draw_team(ax, poses[k], lay, fc="0.75", ec="0.45", lw=0.6, alpha=0.8)
            if k < len(robots):
                draw_robots(ax, robots[k]["robots"], alpha=0.6)
        for k, label in ((0, "start"), (len(poses) - 1, "end")):
            p = poses[k]
            _draw_team(ax, p, lay, fc="tab:orange", ec="k", lw=0.8, alpha=0.7)
            if k < len(robots):
                draw_robots(ax, robots[k]["robots"])
            ax.annotate(
                label, (p["x_m"], p["y_m"]), textcoords="offset points", xytext=(6, 6), fontsize=8
            )
        ax.plot(xs, ys, color="tab:red", lw=1.2, label="payload centre")
        if run["failed"]:
            ax.plot([], [], "s", color=FAILED_COLOUR, label="failed robot")
    for c in record["/collisions"]:
        ob = arena["obstacles"][c["obstacle"]]
        ax.plot(
            ob["x_m"],
            ob["y_m"],
            marker="x",
            color="red" if c["kind"] == "major" else "orange",
            ms=12,
            mew=2,
        )
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    title = f"{arena['name']} — goal {run['goal_index']}, {run['robots']} robots"
    if run["failed"]:
        title += f" ({len(run['failed'])} failed)"
    if result is not None:
        outcome = (
            f"reached in {result['completion_time_s']:.1f} s"
            if result["reached"]
            else "did not reach the goal"
        )
        col = result["collisions"]
        title += f"\n{outcome}; collisions: {col['major']} major, {col['minor']} minor"
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
