"""Trap courses (``coopnav-sim bench traps``): dead ends that heading straight at the
light leads into (sim_harness.world.traps), for teams of 3 and 6, beside the paper's
scheme and the defaults without the escape (``configs/ablation/no_escape.toml``).

Every column runs each course with 3 and 6 robots; the last column also runs the
fault cases: 30 % message loss (3 and 6 robots) and one failed robot of 6. Each run
has the course's time limit (``traps.time_limit_s``: three times the way a team
without a map must drive, at cruise speed): a run that arrives later has not
reached. The table gives, per course and team: reached, time, collisions, the
payload's path against the straight line, and how long the team followed a
boundary; ``traps.png`` draws the paths, with where the team began and stopped
following. Rows go to ``runs.jsonl`` as in every bench, so ``--resume`` works the
same.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav.config_files import PAPER_CONFIG
from sim_harness.experiments.bench import Column
from sim_harness.experiments.faults import round_rates
from sim_harness.experiments.formatting import fmt, runs_note
from sim_harness.experiments.jobs import Job
from sim_harness.world.traps import TRAPS, time_limit_s, trap_arena

BEFORE = Path(__file__).resolve().parents[2] / "configs" / "ablation" / "no_escape.toml"
DEFAULT_CONFIGS = [str(PAPER_CONFIG), str(BEFORE), "defaults"]


@dataclass(frozen=True)
class Case:
    name: str
    label: str
    robots: int
    loss: float = 0.0
    fail: int = 0
    faults: bool = False  # a fault case: run for the last column only


CASES = (
    Case("3", "3 robots", 3),
    Case("6", "6 robots", 6),
    Case("3-loss-30", "3 robots, 30% message loss", 3, loss=0.3, faults=True),
    Case("6-loss-30", "6 robots, 30% message loss", 6, loss=0.3, faults=True),
    Case("6-failed-1", "6 robots, 1 failed", 6, fail=1, faults=True),
)


def plan(cols: list[Column], seed: int, quick: bool, courses: tuple[str, ...] = TRAPS) -> list[Job]:
    """Every run: each column's clean cases, the last column's fault cases too
    (``quick``: the first course, 3 robots, clean, each column)."""
    jobs = []
    cases = CASES[:1] if quick else CASES
    for c, (_label, config, scheme) in enumerate(cols):
        last = c == len(cols) - 1
        for course in courses[:1] if quick else courses:
            for case in cases:
                if case.faults and not last:
                    continue
                jobs.append(
                    Job(
                        "traps",
                        scheme,
                        f"trap-{course}",
                        0,
                        case.robots,
                        case.fail,
                        seed * 1000,
                        series=False,
                        config=config,
                        loss=case.loss,
                        condition=case.name,
                        max_time_s=round(time_limit_s(course), 1),
                        path=True,
                    )
                )
    return jobs


def _cell(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    if not rows:
        return None
    res = [r["result"] for r in rows]
    reached = [r for r in res if r["reached"]]
    straight = [r["distance_m"] for r in reached]
    return {
        "runs": len(res),
        "reached": len(reached),
        "completion_time_mean_s": (
            sum(r["completion_time_s"] for r in reached) / len(reached) if reached else None
        ),
        "collisions_major": sum(r["collisions"]["major"] for r in res),
        "collisions_minor": sum(r["collisions"]["minor"] for r in res),
        "detour_ratio": (
            sum(r["path_m"] for r in reached) / sum(straight) if reached and sum(straight) else None
        ),
        "escaping_s": sum(r.get("escaping_s", 0.0) for r in res) / len(res),
        "closest_m": min(r["closest_to_goal_m"] for r in res),
    }


def summarise(cols: list[Column], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per column, per course and case: the cell of the table; and per column the
    clean runs reached, and (last column) the fault runs reached."""
    out: dict[str, Any] = {"columns": {}}
    for label, config, scheme in cols:
        mine = [r for r in rows if r["job"]["config"] == config and r["job"]["scheme"] == scheme]
        cells: dict[str, dict[str, Any]] = {}
        for course in TRAPS:
            for case in CASES:
                sel = [
                    r
                    for r in mine
                    if r["job"]["arena"] == f"trap-{course}" and r["job"]["condition"] == case.name
                ]
                cell = _cell(sel)
                if cell is not None:
                    cells[f"{course}/{case.name}"] = cell
        clean = [v for k, v in cells.items() if k.split("/")[1] in ("3", "6")]
        faulty = [v for k, v in cells.items() if k.split("/")[1] not in ("3", "6")]

        def rate(cs: list[dict[str, Any]]) -> float | None:
            runs = sum(c["runs"] for c in cs)
            return sum(c["reached"] for c in cs) / runs if runs else None

        out["columns"][label] = {
            "cells": cells,
            "reached_rate": rate(clean),
            "collisions_major": sum(c["collisions_major"] for c in clean),
            "faults_reached_rate": rate(faulty),
        }
    out["runs"] = len(rows)
    return out


def markdown(summary: dict[str, Any], wall_s: float, rerun: int = 0, kept: int = 0) -> str:
    cols = list(summary["columns"])
    limits = ", ".join(f"{t} {time_limit_s(t):.0f} s" for t in TRAPS)
    out = [
        "# coopnav on trap courses",
        "",
        f"Time limits: {limits}.",
        "",
        "| course | team | " + " | ".join(cols) + " |",
        "| --- | --- | " + " | ".join("---" for _ in cols) + " |",
    ]
    for course in TRAPS:
        for case in CASES:
            key = f"{course}/{case.name}"
            cells = [summary["columns"][c]["cells"].get(key) for c in cols]
            if not any(cells):
                continue
            out.append(f"| {course} | {case.label} | " + " | ".join(_show(c) for c in cells) + " |")
    out.append("")
    out.append("Each cell: reached / runs, mean time of those reached, major and minor")
    out.append("collisions, the payload's path against the straight line, seconds following a")
    out.append("boundary (or how near the goal the team came when it did not reach).")
    out.append("")
    for c in cols:
        s = summary["columns"][c]
        out.append(
            f"- {c}: clean runs reached {fmt(s['reached_rate'], pct=True)}, "
            f"{s['collisions_major']} major collisions"
            + (
                f"; fault cases reached {fmt(s['faults_reached_rate'], pct=True)}"
                if s["faults_reached_rate"] is not None
                else ""
            )
        )
    out += ["", f"{runs_note(summary['runs'], wall_s, rerun, kept)}.", ""]
    return "\n".join(out)


def _show(cell: dict[str, Any] | None) -> str:
    if cell is None:
        return ""
    head = f"{cell['reached']}/{cell['runs']}"
    col = f"{cell['collisions_major']}/{cell['collisions_minor']}"
    if cell["reached"]:
        return (
            f"{head}, {fmt(cell['completion_time_mean_s'])} s, {col}, "
            f"×{fmt(cell['detour_ratio'])}, {fmt(cell['escaping_s'])} s"
        )
    return f"{head}, {col}, {fmt(cell['closest_m'])} m short"


def plot(cols: list[Column], rows: list[dict[str, Any]], path: Path, robots: int) -> Path:
    """The payloads' paths on each course (teams of ``robots``, clean runs), one colour
    per column; on the last column's path, where the team began (▲) and stopped (■)
    following a boundary, and the stretches it followed (thick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    colours = ["tab:grey", "tab:orange", "tab:blue", "tab:green", "tab:purple"]
    for ax, course in zip(axes.flat, TRAPS, strict=False):
        arena = trap_arena(course)
        for o in arena.obstacles:
            ax.add_patch(plt.Circle((o.x_m, o.y_m), o.radius_m, color="black"))
        g = arena.goals[0]
        ax.add_patch(plt.Circle((g.x_m, g.y_m), arena.goal_radius_m, color="tab:green", alpha=0.3))
        ax.plot([arena.start.x_m], [arena.start.y_m], "ko", ms=4)
        for c, (label, config, scheme) in enumerate(cols):
            for r in rows:
                j = r["job"]
                if (j["arena"], j["robots"], j["condition"], j["config"], j["scheme"]) != (
                    f"trap-{course}",
                    robots,
                    str(robots),
                    config,
                    scheme,
                ) or not r.get("path"):
                    continue
                xs, ys, follow = zip(*r["path"], strict=True)
                ax.plot(xs, ys, color=colours[c % len(colours)], lw=1.2, label=label)
                if c == len(cols) - 1:
                    _follow_marks(ax, xs, ys, follow)
        ax.set_title(f"{course} ({robots} robots)")
        ax.set_aspect("equal")
        ax.set_xlim(0, arena.size_m[0])
        ax.set_ylim(0, arena.size_m[1])
    axes.flat[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _follow_marks(ax: Any, xs: tuple[float, ...], ys: tuple[float, ...], follow: tuple) -> None:
    for k in range(len(xs)):
        if follow[k] and (k == 0 or not follow[k - 1]):
            ax.plot(xs[k], ys[k], "^", color="tab:red", ms=7)
        if follow[k] and (k == len(xs) - 1 or not follow[k + 1]):
            ax.plot(xs[k], ys[k], "s", color="tab:red", ms=6)
        if follow[k] and k > 0 and follow[k - 1]:
            ax.plot(xs[k - 1 : k + 1], ys[k - 1 : k + 1], color="tab:red", lw=2.5)


def write_outputs(
    out_dir: Path,
    cols: list[Column],
    rows: list[dict[str, Any]],
    meta: dict[str, Any],
) -> dict[str, Any]:
    """results.json, summary.md, traps.png (3 robots) and traps-6.png in ``out_dir``;
    returns the JSON summary (rates rounded) with ``meta``."""
    summary = summarise(cols, rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(
        json.dumps({"meta": meta, "summary": summary, "runs": rows}, indent=1)
    )
    (out_dir / "summary.md").write_text(
        markdown(summary, meta["wall_time_s"], meta.get("rerun", 0), meta.get("kept", 0))
    )
    plot(cols, rows, out_dir / "traps.png", 3)
    plot(cols, rows, out_dir / "traps-6.png", 6)
    return {**round_rates(summary), "meta": meta}
