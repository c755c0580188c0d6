"""The paper's four experiments as one rerunnable command (``coopnav-sim bench``): the
runs of each bench, the table of columns (configuration and scheme) they run
for, their summaries beside the paper's figures and where they are written.
Each run is a :class:`~sim_harness.experiments.jobs.Job`; the runs of all the
columns go to one executor together (sim_harness.experiments.runs)."""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from coopnav.config_files import PAPER_CONFIG, load_config
from sim_harness.episode.metrics import mean_or_none
from sim_harness.experiments.jobs import CONVERGENCE_TEAM, SCALABILITY_TEAM, Job

BENCHES = ("success", "scalability", "robustness", "convergence")
SCHEMES = ("paper", "ferrante", "average", "none")
PAPER_SIZES = (3, 6, 9, 12, 15)  # the scalability bench's team sizes, as in the paper

# The paper's published figures, by bench and summary metric (its Sections 5.1-5.4);
# the bench's summary table prints them beside each column.
PAPER = {
    "success": {"collision_free_rate": 0.88, "minor_or_better_rate": 0.96, "failed_rate": 0.04},
    "scalability": {"completed_rate": 1.0, "collisions_major": 0, "collisions_minor": 0},
    "robustness": {"completed_rate": 1.0, "max_failed_survived": 3, "collisions_major": 0},
    "convergence": {"cooperation": 0.93},
}


def plan(
    bench: str,
    scheme: str,
    seed: int,
    quick: bool,
    config: str = "",
    selection: str = "",
    repeats: int | None = None,
    sizes: tuple[int, ...] | None = None,
) -> list[Job]:
    """The runs of one bench for one negotiation scheme and configuration (``selection``
    overrides its neighbour selection; ``repeats``: runs per course instead of the
    bench's own number; ``sizes``: the scalability and convergence benches' team sizes)."""
    import dataclasses

    if repeats is not None and repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    if sizes is not None and (not sizes or any(not 2 <= n <= 64 for n in sizes)):
        raise ValueError(f"team sizes must be between 2 and 64, got {list(sizes or ())}")
    return [
        dataclasses.replace(j, config=config, selection=selection)
        for j in _plan(bench, scheme, seed, quick, repeats, sizes)
    ]


def _plan(
    bench: str,
    scheme: str,
    seed: int,
    quick: bool,
    repeats: int | None = None,
    sizes: tuple[int, ...] | None = None,
) -> list[Job]:
    jobs: list[Job] = []

    def runs_of(n: int) -> range:
        return range(repeats if repeats is not None else 1 if quick else n)

    if bench == "success":
        arenas = [seed * 100 + k for k in range(1, 2 if quick else 6)]
        goals = range(2 if quick else 5)
        runs = runs_of(3)
        kind = "quick" if quick else "random"
        jobs = [
            Job(bench, scheme, f"{kind}:{a}", g, 3, 0, seed * 1000 + r)
            for a in arenas
            for g in goals
            for r in runs
        ]
    elif bench == "scalability":
        team_sizes = sizes or ((3, 6) if quick else PAPER_SIZES)
        jobs = [
            Job(bench, scheme, _scalability_course(quick, n), 0, n, 0, seed * 1000 + r)
            for n in team_sizes
            for r in runs_of(3)
        ]
    elif bench == "robustness":
        failed = (0, 1) if quick else (0, 1, 2, 3, 4, 5)
        where = "quick-wide" if quick else "scalability"
        jobs = [
            Job(bench, scheme, where, 0, 6, f, seed * 1000 + r) for f in failed for r in runs_of(3)
        ]
    elif bench == "convergence":
        jobs = [
            Job(bench, scheme, _convergence_course(n), 0, n, 0, seed * 1000 + r, series=True)
            for n in sizes or (CONVERGENCE_TEAM,)
            for r in runs_of(5)
        ]
    else:
        raise ValueError(f"unknown bench {bench!r}; choose from {', '.join(BENCHES)}")
    return jobs


def _convergence_course(robots: int) -> str:
    """The convergence bench's course for a team of ``robots``: the paper's, made for 3
    robots, scaled to a larger team (sim_harness.experiments.jobs.convergence_arena)."""
    return "convergence" if robots <= CONVERGENCE_TEAM else f"convergence-{robots}"


def _scalability_course(quick: bool, robots: int) -> str:
    """The arena a team of ``robots`` runs the scalability bench on: the quick or the
    full course, scaled to the team beyond the 15 robots the full one was made for
    (sim_harness.experiments.jobs.scalability_arena)."""
    if quick:
        return "quick-wide"
    return "scalability" if robots <= SCALABILITY_TEAM else f"scalability-{robots}"


def _std(xs: Iterable[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return statistics.pstdev(vals) if len(vals) > 1 else (0.0 if vals else None)


def summarise(bench: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    res = [r["result"] for r in rows]
    n = len(res)
    if n == 0:
        return {"runs": 0}
    if bench == "success":
        clean = sum(
            1
            for r in res
            if r["reached"] and r["collisions"]["major"] == 0 and r["collisions"]["minor"] == 0
        )
        minor = sum(
            1
            for r in res
            if r["reached"] and r["collisions"]["major"] == 0 and r["collisions"]["minor"] > 0
        )
        return {
            "runs": n,
            "collision_free_rate": clean / n,
            "minor_only_rate": minor / n,
            "minor_or_better_rate": (clean + minor) / n,
            "failed_rate": (n - clean - minor) / n,
            "reached_rate": sum(r["reached"] for r in res) / n,
            "completion_time_mean_s": mean_or_none(r["completion_time_s"] for r in res),
            "collisions_major": sum(r["collisions"]["major"] for r in res),
            "collisions_minor": sum(r["collisions"]["minor"] for r in res),
        }
    if bench == "scalability":
        by = _group(rows, "robots")
        return {
            "runs": n,
            "completed_rate": sum(r["reached"] for r in res) / n,
            "collisions_major": sum(r["collisions"]["major"] for r in res),
            "collisions_minor": sum(r["collisions"]["minor"] for r in res),
            "by_team_size": {k: _group_stats(v) for k, v in by.items()},
        }
    if bench == "robustness":
        by = _group(rows, "fail")
        stats = {k: _group_stats(v) for k, v in by.items()}
        survived = [k for k, s in stats.items() if s["completed_rate"] == 1.0]
        upto = 0
        while upto + 1 in survived:
            upto += 1
        within3 = [r for r in rows if r["job"]["fail"] <= 3]
        return {
            "runs": n,
            "completed_rate": (
                sum(r["result"]["reached"] for r in within3) / len(within3) if within3 else None
            ),
            "max_failed_survived": upto if 0 in survived else None,
            "collisions_major": sum(r["collisions"]["major"] for r in res),
            "collisions_minor": sum(r["collisions"]["minor"] for r in res),
            "by_failed": stats,
        }
    if bench == "convergence":
        summary = _convergence_stats(rows)
        sizes = sorted({r["job"]["robots"] for r in rows})
        if sizes != [CONVERGENCE_TEAM]:
            summary["by_team_size"] = {
                k: _convergence_stats([r for r in rows if r["job"]["robots"] == k]) for k in sizes
            }
        return summary
    raise ValueError(bench)


def _convergence_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    res = [r["result"] for r in rows]
    av = [r["avoidance"] for r in rows]
    return {
        "runs": len(rows),
        "convergence_error_deg": mean_or_none(a["convergence_error_deg"] for a in av),
        "convergence_error_max_deg": max((a["convergence_error_max_deg"] or 0.0) for a in av),
        "cooperation": mean_or_none(a["cooperation"] for a in av),
        "cooperation_whole_run": mean_or_none(r["cooperation"] for r in res),
        "completed_rate": sum(r["reached"] for r in res) / len(rows),
        "collisions_major": sum(r["collisions"]["major"] for r in res),
    }


def _group(rows: list[dict[str, Any]], field: str) -> dict[int, list[dict[str, Any]]]:
    out: dict[int, list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: r["job"][field]):
        out.setdefault(r["job"][field], []).append(r["result"])
    return out


def _group_stats(res: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "runs": len(res),
        "completed_rate": sum(r["reached"] for r in res) / len(res),
        "completion_time_mean_s": mean_or_none(r["completion_time_s"] for r in res),
        "completion_time_std_s": _std(r["completion_time_s"] for r in res),
        "heading_error_mean_deg": mean_or_none(r["heading_error_deg"] for r in res),
        "heading_error_std_deg": _std(r["heading_error_deg"] for r in res),
        "convergence_error_mean_deg": mean_or_none(r["convergence_error_deg"] for r in res),
        "collisions_major": sum(r["collisions"]["major"] for r in res),
        "collisions_minor": sum(r["collisions"]["minor"] for r in res),
        # How near the runs that did not arrive got (runs recorded before this field: none).
        "missed_closest_mean_m": mean_or_none(
            r.get("closest_to_goal_m") for r in res if not r["reached"]
        ),
    }


class BenchError(ValueError):
    """A bench that cannot be planned: an unknown scheme, the same column twice, a
    configuration file that is missing or bad."""


Column = tuple[str, str, str]  # (label, configuration file or "" for the defaults, scheme)


def columns(configs: list[str] | None, schemes: list[str]) -> list[Column]:
    """The summary's columns: one per configuration (a file, or ``defaults``) and scheme.
    No configurations: configs/paper.toml (the paper's scheme only) beside the defaults."""
    bad = [s for s in schemes if s not in SCHEMES]
    if bad:
        raise BenchError(
            f"--negotiation: unknown scheme(s) {bad}; choose from {', '.join(SCHEMES)} or 'all'"
        )
    if configs is None:
        configs = [str(PAPER_CONFIG), "defaults"]
    out = []
    for c in configs:
        if c == "defaults":
            label, path = "defaults", ""
        else:
            p = Path(c)
            load_config(p)  # report a bad file now, not in every worker
            path = str(p.resolve())
            parts = p.resolve().parts
            inside = "configs" in parts
            tail = parts[len(parts) - parts[::-1].index("configs") :] if inside else ()
            label = "/".join(("configs", *tail)) if inside else str(p)
        for s in schemes:
            name = label if s == "paper" and len(schemes) == 1 else f"{label}, {s}"
            out.append((name, path, s))
    labels = [c[0] for c in out]
    if len(set(labels)) != len(labels):
        raise BenchError(f"--config: the same configuration twice ({labels})")
    return out


def jobs_of(
    cols: list[Column],
    benches: list[str],
    seed: int,
    quick: bool,
    selection: str = "",
    repeats: int | None = None,
    sizes: tuple[int, ...] | None = None,
) -> list[Job]:
    """Every run of the benches for every column, column by column."""
    return [
        j
        for _label, config, scheme in cols
        for b in benches
        for j in plan(b, scheme, seed, quick, config, selection, repeats, sizes)
    ]


def summaries_of(
    cols: list[Column], benches: list[str], rows: list[dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """Each column's summary of each bench, by column label."""
    return {
        label: {
            b: summarise(
                b,
                [
                    r
                    for r in rows
                    if r["job"]["scheme"] == scheme
                    and r["job"]["config"] == config
                    and r["job"]["bench"] == b
                ],
            )
            for b in benches
        }
        for label, config, scheme in cols
    }
