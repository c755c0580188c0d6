"""One run of an experiment: its description (:class:`Job`), its arena and running it.

Every run is independent and deterministic given its job, so the runs go to a
process pool or a Dask cluster (sim_harness.experiments.executor) in any order
and the results do not depend on the executor or the job count.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from coopnav.core import ControllerConfig
from sim_harness.world.arena import Arena, Goal, Light, Obstacle, Pose, random_arena

# Sensor fault presets of robot 0 (``Job.sensor``), by name (``coopnav.hal.faults.SensorFaults``
# fields); ``coopnav-sim bench faults`` runs each.
SENSOR_FAULTS: dict[str, dict[str, Any]] = {
    "dropout": {"range_dropout": 0.5},
    "nan": {"range_nan": 0.5},
    "blink": {"scan_inf": 0.33},
    "stuck": {"range_stuck_after_s": 2.0},
    "light": {"light_bearing_std_deg": 45.0, "light_lost": 0.3},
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
    # a sensor fault preset of robot 0 (SENSOR_FAULTS), and the
    # name of the condition these make.
    loss: float = 0.0
    latency_ticks: int = 1
    jitter_ticks: int = 0
    sensor: str = ""
    condition: str = ""
    # A flooding peer against a team of processes (``bench faults``' flood conditions):
    # "RATE:KIND:keyed" or "RATE:KIND:unkeyed" ("" = an in-process batch run).
    flood: str = ""
    # Configuration fields replaced for this run (``coopnav-sim sweep`` and ``tune``): a
    # JSON object of dotted field names and values, keys sorted ("" = none).
    overrides: str = ""
    max_time_s: float | None = None  # the run's time limit (None: the default for its distance)
    path: bool = False  # keep the payload's path, and where a boundary was followed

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


# The scalability arena was made for this team: larger teams get it scaled to their size.
SCALABILITY_TEAM = 15


def scalability_arena(robots: int = SCALABILITY_TEAM) -> Arena:
    """The fixed arena of the scalability and robustness benches (the paper's Fig. 11b):
    30 x 30 m, gaps of at least 3.5 m so a 15-robot team (2.8 m across) fits with 25%
    to spare. A larger team gets the same arena scaled by its extent over the 15-robot
    team's (``scaled_arena``): every position, radius and gap, and the goal's radius, so
    the narrowest gap keeps the same margin over the team's extent, and a size's course
    is as hard for it as the 15-robot course is for 15 robots. Teams up to 15 run the
    arena as it is."""
    base = random_arena(1011, size_range_m=(30.0, 30.0), min_gap_m=3.5, density=0.045)
    base = base.model_copy(
        update={
            "name": "scalability",
            "start": Pose(x_m=3.0, y_m=3.0, yaw_deg=45.0),
            "goals": (Goal(x_m=26.0, y_m=25.0),),
        }
    )
    return scaled_to_team(base, robots, SCALABILITY_TEAM, f"scalability-{robots}")


def scaled_to_team(arena: Arena, robots: int, made_for: int, name: str) -> Arena:
    """``arena``, made for a team of ``made_for`` robots, for a team of ``robots``: as it
    is for a team no larger, else scaled by the team's extent over that team's
    (``scaled_arena``) and named ``name``."""
    if robots <= made_for:
        return arena
    from sim_harness.world.team import team_layout

    factor = team_layout(robots).extent_m() / team_layout(made_for).extent_m()
    return scaled_arena(arena, factor, name)


def scaled_arena(arena: Arena, factor: float, name: str) -> Arena:
    """``arena`` with every length multiplied by ``factor`` (the light's height and the
    goal's radius too)."""

    def xy(x: float, y: float) -> dict[str, float]:
        return {"x_m": round(x * factor, 3), "y_m": round(y * factor, 3)}

    return Arena(
        name=name,
        size_m=(round(arena.size_m[0] * factor, 3), round(arena.size_m[1] * factor, 3)),
        obstacles=tuple(
            Obstacle(**xy(o.x_m, o.y_m), radius_m=round(o.radius_m * factor, 3))
            for o in arena.obstacles
        ),
        start=Pose(**xy(arena.start.x_m, arena.start.y_m), yaw_deg=arena.start.yaw_deg),
        goals=tuple(
            Goal(
                **xy(g.x_m, g.y_m),
                light=None
                if g.light is None
                else Light(**xy(g.light.x_m, g.light.y_m), z_m=g.light.z_m * factor),
            )
            for g in arena.goals
        ),
        # The goal is reached when the payload centre is within this radius: a payload
        # twice as large, as far from it for its size (held to 1 m, a 64-robot payload
        # orbits the goal for minutes, its turning circle wider than the radius).
        goal_radius_m=round(arena.goal_radius_m * factor, 3),
        light_height_m=arena.light_height_m * factor,
    )


# The convergence course was made for this team: larger teams get it scaled to their size.
CONVERGENCE_TEAM = 3


def convergence_arena(robots: int = CONVERGENCE_TEAM) -> Arena:
    """A 3-robot team meets one obstacle slightly off the straight line to the goal.

    The light is mounted 3 m high, so the team keeps it in view over the obstacle
    and avoids with the goal known (Eq. 2), as in the paper's Fig. 17-18; with a
    low light the obstacle hides the goal and the team turns away from it instead
    (step 13). A larger team gets the course scaled by its extent over the 3-robot
    team's (``scaled_arena``: the obstacle, the distances, the light's height and the
    goal's radius), so it meets the obstacle as the 3-robot team does.
    """
    base = Arena(
        name="convergence",
        size_m=(20.0, 10.0),
        obstacles=(Obstacle(x_m=8.0, y_m=5.25, radius_m=0.6),),
        start=Pose(x_m=2.0, y_m=5.0, yaw_deg=0.0),
        goals=(Goal(x_m=16.0, y_m=5.0, light=Light(x_m=16.0, y_m=5.0, z_m=3.0)),),
    )
    return scaled_to_team(base, robots, CONVERGENCE_TEAM, f"convergence-{robots}")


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
    if name.startswith("scalability-"):
        return scalability_arena(int(name.removeprefix("scalability-")))
    if name == "convergence":
        return convergence_arena()
    if name.startswith("convergence-"):
        return convergence_arena(int(name.removeprefix("convergence-")))
    if name.startswith("trap-"):
        from sim_harness.world.traps import trap_arena

        return trap_arena(name.removeprefix("trap-"))
    raise ValueError(f"unknown bench arena {name!r}")


def run_job(job: Job, config: ControllerConfig | None = None) -> dict[str, Any]:
    """Run one job in this process; returns a JSON-able result row. ``config`` is
    ``job.config`` loaded already (where the command runs: a Dask worker on another
    machine need not have the file)."""
    import tempfile

    from coopnav.config_files import load_config
    from coopnav.core.overrides import with_overrides
    from sim_harness.episode.metrics import avoidance_series, payload_path
    from sim_harness.episode.record import load_record
    from sim_harness.episode.run import run_team
    from sim_harness.episode.spec import RunSpec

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
    if job.flood:
        from sim_harness.experiments.flooded import run_flooded

        row["result"] = run_flooded(job.flood, arena, job.goal, job.seed, job.robots)
        return row
    faults = {}
    if job.sensor:
        from coopnav.hal.faults import SensorFaults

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
                scene=False,
                loss=job.loss,
                latency_ticks=job.latency_ticks,
                jitter_ticks=job.jitter_ticks,
                max_time_s=job.max_time_s,
                **faults,
            )
        )
        if job.series or job.path:
            record = load_record(Path(d) / "record.mcap")
            if job.series:
                row.update(avoidance_series(record))
            if job.path:
                row["path"] = payload_path(record)
    row["result"] = {k: v for k, v in result.items() if k != "faults"}
    row["result"]["faults"] = len(result["faults"])
    return row
