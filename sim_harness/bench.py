"""The paper's four experiments as one rerunnable command (``coopnav-sim bench``).

Every run is independent and deterministic given its parameters, so the runs
go to a process pool or a Dask cluster (sim_harness.executor) in any order and
the results do not depend on the executor or the job count. Each finished run
is appended to ``runs.jsonl`` in the output folder; ``--resume`` skips the runs
already there, so an interrupted bench loses nothing it finished.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from coopnav.core import ControllerConfig
from sim_harness.arena import Arena, Goal, Light, Obstacle, Pose, random_arena
from sim_harness.executor import Runner
from sim_harness.metrics import mean_or_none

BENCHES = ("success", "scalability", "robustness", "convergence")
SCHEMES = ("paper", "ferrante", "average", "none")
# The paper's scheme and nothing else: the bench's first column (beside the defaults).
PAPER_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
PAPER_SIZES = (3, 6, 9, 12, 15)  # the scalability bench's team sizes, as in the paper

PAPER = {
    "success": {"collision_free_rate": 0.88, "minor_or_better_rate": 0.96},
    "scalability": {"completed_rate": 1.0, "collisions_major": 0},
    "robustness": {"completed_rate": 1.0, "max_failed_survived": 3},
    "convergence": {"cooperation": 0.93},
}


@dataclass(frozen=True)
class Job:
    """One run of one bench. ``key`` names it uniquely (for --resume)."""

    bench: str
    scheme: str
    arena: str  # "random:<seed>" or a fixed arena's name
    goal: int
    robots: int
    fail: int
    seed: int
    series: bool = False  # keep the per-step convergence/cooperation series
    config: str = ""  # controller configuration file ("" = defaults)
    selection: str = ""  # overrides the configuration's neighbour selection ("" = its own)
    # Faults (``coopnav-sim bench faults``): the in-memory bus's loss, latency and jitter,
    # a sensor fault preset of robot 0 (sim_harness.faults_bench.SENSOR_FAULTS), and the
    # name of the condition these make.
    loss: float = 0.0
    latency_ticks: int = 1
    jitter_ticks: int = 0
    sensor: str = ""
    condition: str = ""
    # Configuration fields replaced for this run (``coopnav-sim sweep`` and ``tune``): a
    # JSON object of dotted field names and values, keys sorted ("" = none).
    overrides: str = ""

    @property
    def key(self) -> str:
        variant = f"+{Path(self.config).stem}" if self.config else ""
        if self.selection:
            variant += f"+{self.selection}"
        if self.condition:
            variant += f"+{self.condition}"
        if self.overrides:
            fields = json.loads(self.overrides)
            variant += "+[" + ",".join(f"{k}={json.dumps(v)}" for k, v in fields.items()) + "]"
        return (
            f"{self.bench}/{self.scheme}{variant}/{self.arena}/g{self.goal}/n{self.robots}"
            f"/f{self.fail}/s{self.seed}"
        )


def scalability_arena() -> Arena:
    """The fixed arena of the scalability and robustness benches (the paper's Fig. 11b):
    30 x 30 m, gaps of at least 3.5 m so a 15-robot team (2.8 m across) fits."""
    base = random_arena(1011, size_range_m=(30.0, 30.0), min_gap_m=3.5, density=0.045)
    return base.model_copy(
        update={
            "name": "scalability",
            "start": Pose(x_m=3.0, y_m=3.0, yaw_deg=45.0),
            "goals": (Goal(x_m=26.0, y_m=25.0),),
        }
    )


def convergence_arena() -> Arena:
    """A 3-robot team meets one obstacle slightly off the straight line to the goal.

    The light is mounted 3 m high, so the team keeps it in view over the obstacle
    and avoids with the goal known (Eq. 2), as in the paper's Fig. 17-18; with a
    low light the obstacle hides the goal and the team turns away from it instead
    (step 13).
    """
    return Arena(
        name="convergence",
        size_m=(20.0, 10.0),
        obstacles=(Obstacle(x_m=8.0, y_m=5.25, radius_m=0.6),),
        start=Pose(x_m=2.0, y_m=5.0, yaw_deg=0.0),
        goals=(Goal(x_m=16.0, y_m=5.0, light=Light(x_m=16.0, y_m=5.0, z_m=3.0)),),
    )


def quick_arena(seed: int) -> Arena:
    """A small random arena for --quick runs (tests and CI)."""
    return random_arena(seed, size_range_m=(14.0, 15.0), n_goals=2)


def quick_wide_arena() -> Arena:
    """A small arena with wide gaps for --quick scalability and robustness runs."""
    base = random_arena(2022, size_range_m=(14.0, 14.0), min_gap_m=3.5, density=0.04, n_goals=1)
    return base.model_copy(
        update={
            "name": "quick-wide",
            "start": Pose(x_m=2.5, y_m=2.5, yaw_deg=45.0),
            "goals": (Goal(x_m=10.5, y_m=10.5),),
        }
    )


def arena_for(name: str) -> Arena:
    if name.startswith("quick:"):
        return quick_arena(int(name.split(":", 1)[1]))
    if name == "quick-wide":
        return quick_wide_arena()
    if name.startswith("random:"):
        return random_arena(int(name.split(":", 1)[1]))
    if name == "scalability":
        return scalability_arena()
    if name == "convergence":
        return convergence_arena()
    raise ValueError(f"unknown bench arena {name!r}")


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
    bench's own number; ``sizes``: the scalability bench's team sizes)."""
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
        where = "quick-wide" if quick else "scalability"
        jobs = [
            Job(bench, scheme, where, 0, n, 0, seed * 1000 + r)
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
            Job(bench, scheme, "convergence", 0, 3, 0, seed * 1000 + r, series=True)
            for r in runs_of(5)
        ]
    else:
        raise ValueError(f"unknown bench {bench!r}; choose from {', '.join(BENCHES)}")
    return jobs


def run_job(job: Job, config: ControllerConfig | None = None) -> dict[str, Any]:
    """Run one job in this process; returns a JSON-able result row. ``config`` is
    ``job.config`` loaded already (where the command runs: a Dask worker on another
    machine need not have the file)."""
    import tempfile

    from coopnav.core.config import load_config, with_overrides
    from sim_harness.metrics import step_series
    from sim_harness.record import load_record
    from sim_harness.run import RunSpec, run_team

    if config is not None:
        cfg = config
    else:
        cfg = load_config(job.config) if job.config else ControllerConfig()
    negotiation = {"scheme": job.scheme}
    if job.selection:
        negotiation["neighbour_selection"] = job.selection
    cfg = cfg.with_negotiation(**negotiation)
    if job.overrides:
        cfg = with_overrides(cfg, json.loads(job.overrides), source=f"run {job.key}")
    arena = arena_for(job.arena)
    row: dict[str, Any] = {"key": job.key, "job": asdict(job)}
    faults = {}
    if job.sensor:
        from coopnav.hal.faults import SensorFaults
        from sim_harness.faults_bench import SENSOR_FAULTS

        faults = {"sensor_faults": SensorFaults(**SENSOR_FAULTS[job.sensor])}
    with tempfile.TemporaryDirectory(prefix="coopnav-bench-") as d:
        result = run_team(
            RunSpec(
                arena=arena,
                goal_index=job.goal,
                robots=job.robots,
                fail=job.fail,
                seed=job.seed,
                config=cfg,
                out_dir=Path(d),
                plot=False,
                loss=job.loss,
                latency_ticks=job.latency_ticks,
                jitter_ticks=job.jitter_ticks,
                **faults,
            )
        )
        if job.series:
            rec = load_record(Path(d) / "record.mcap")
            s = step_series(rec)
            seen = [any(r["d_obs_m"] is not None for r in m["robots"]) for m in rec["/robots"]]
            row["series"] = {
                "t_s": s["t_s"][::6],
                "convergence_error_deg": s["convergence_error_deg"][::6],
                "cooperation": s["cooperation"][::6],
                "avoiding": seen[::6],
            }
            avoid_conv = [
                c
                for c, a in zip(s["convergence_error_deg"], seen, strict=True)
                if a and c is not None
            ]
            avoid_coop = [
                c for c, a in zip(s["cooperation"], seen, strict=True) if a and c is not None
            ]
            row["avoidance"] = {
                "convergence_error_deg": mean_or_none(avoid_conv),
                "convergence_error_max_deg": max(avoid_conv) if avoid_conv else None,
                "cooperation": mean_or_none(avoid_coop),
                "steps": len(avoid_conv),
            }
    row["result"] = {k: v for k, v in result.items() if k != "faults"}
    row["result"]["faults"] = len(result["faults"])
    return row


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
        av = [r["avoidance"] for r in rows]
        return {
            "runs": n,
            "convergence_error_deg": mean_or_none(a["convergence_error_deg"] for a in av),
            "convergence_error_max_deg": max((a["convergence_error_max_deg"] or 0.0) for a in av),
            "cooperation": mean_or_none(a["cooperation"] for a in av),
            "cooperation_whole_run": mean_or_none(r["cooperation"] for r in res),
            "completed_rate": sum(r["reached"] for r in res) / n,
            "collisions_major": sum(r["collisions"]["major"] for r in res),
        }
    raise ValueError(bench)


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


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """Finished runs in ``runs.jsonl`` (a torn last line from an interrupt is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[row["key"]] = row
    return done


def execute(
    jobs: list[Job],
    out_dir: Path,
    n_jobs: int,
    resume: bool,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    stats: dict[str, Any] | None = None,
    runner: Runner | None = None,
) -> list[dict[str, Any]]:
    """Run the jobs (skipping finished ones with ``resume``); rows in plan order.

    The runs go to ``runner`` if given (kept open by the caller for several batches),
    else to a runner of ``executor`` (``local`` or ``dask``, sim_harness.executor) with
    ``n_jobs`` workers and the Dask ``scheduler``, closed at the end. Each row is
    appended to ``runs.jsonl`` as it finishes, whichever ran it. ``stats`` (if given)
    gets ``rerun``: the runs started again because the worker running them died."""
    own = runner is None
    if runner is None:
        runner = Runner(executor, n_jobs, scheduler)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "runs.jsonl"
    done = load_done(log) if resume else {}
    if not resume and log.exists():
        log.unlink()
    todo = [j for j in jobs if j.key not in done]
    rerun_before = runner.rerun
    try:
        with log.open("a") as f:

            def keep(row: dict[str, Any]) -> None:
                done[row["key"]] = row
                f.write(json.dumps(row) + "\n")
                f.flush()
                if on_done is not None:
                    on_done(row)

            for j in jobs:
                if j.key in done and on_done is not None:
                    on_done(done[j.key])
            runner.run(todo, keep)
    finally:
        if own:
            runner.close()
    if stats is not None:
        stats["rerun"] = stats.get("rerun", 0) + runner.rerun - rerun_before
    return [done[j.key] for j in jobs]


def fmt(x: Any, pct: bool = False, digits: int = 1) -> str:
    if x is None:
        return "–"
    if isinstance(x, float) and math.isnan(x):
        return "–"
    if pct:
        return f"{100 * x:.0f}%"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def rerun_note(rerun: int) -> str:
    """`` (2 runs started again: their worker died)``, or nothing."""
    if not rerun:
        return ""
    return f" ({rerun} run{'s' if rerun != 1 else ''} started again: their worker died)"
