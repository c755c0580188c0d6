"""Real-time factor of full team runs against bare pybullet stepping of the same world.

For teams of 3, 15, 30 and 64 robots (``--sizes``) in one arena (scaled to the team
beyond 15 robots, as the scalability bench's courses are), in the same run:

- full: ``run_team`` — sensors, one agent per robot, negotiation over the
  in-memory bus, fuzzy control, collision classification, MCAP record and
  metrics;
- bare: the same world (same bodies, obstacles, solver settings) stepped with
  constant drive commands and no controllers and no sensors;
- replay: the full run's own physics — its record's commands replayed open
  loop into a fresh copy of the world (``sim_harness.episode.replay``), timing
  pybullet's stepping alone. The payload follows the recorded path exactly
  (checked), so this is what pybullet itself spent on that run: the limit of
  a full run. It differs from bare stepping because pybullet's cost per step
  depends on the motion: a team that drives at full speed, steers and passes
  obstacles is not the bare run's constant slow arc.

Then a fidelity check: the same course run with the default (fast) settings
and with a high-fidelity reference (50 solver iterations, range and light
sensors at the 60 Hz control rate, range rays cast by pybullet against the
collision shapes). The team's paths must stay within
``PATH_TOLERANCE_M`` of each other on average and the completion times within
``TIME_TOLERANCE``.

Last line: JSON with rtf_3, rtf_15, bare_rtf_3, bare_rtf_15, overhead_3 =
bare_rtf_3 / rtf_3, overhead_15, replay_rtf_3, replay_rtf_15,
replay_overhead_3 = replay_rtf_3 / rtf_3, replay_overhead_15 (and the same keys for
every size; target replay_overhead_N <= 1.5 at each),
step_us_3 and step_us_15 (µs per control step of the best full run, by part
of its result's ``wall_breakdown_s``, and of the replay's physics),
fidelity_path_mean_dev_m, fidelity_time_rel_diff, fidelity_ok, and targets
(each target's verdict: met, not_met, or out_of_reach_here when bare stepping
in the same run is itself below it; see targets.py).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import pybullet as pb
from targets import Target, report

from coopnav.hal.base import ActuatorCommand
from coopnav.hal.sim import SimSensorConfig
from sim_harness.episode.record import load_record
from sim_harness.episode.replay import replay
from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec
from sim_harness.experiments.jobs import SCALABILITY_TEAM, scaled_to_team
from sim_harness.world.arena import Arena, Goal, Obstacle, Pose, random_arena
from sim_harness.world.physics import PhysicsConfig, World

PATH_TOLERANCE_M = 0.5
# The real-time factor each team size must reach (on one core).
RTF_TARGETS = {3: 20.0, 15: 4.0}
SIZES = (3, 15, 30, 64)
# A full run against the replay of its own physics, at every size.
REPLAY_OVERHEAD_TARGET = 1.5
TIME_TOLERANCE = 0.15


def bench_arena(n: int) -> Arena:
    """A 30 m arena with obstacles on the way; wide gaps so a team of 15 fits. A larger
    team gets it scaled by its extent over the 15-robot team's, as the scalability
    bench's courses are (sim_harness.experiments.jobs.scaled_to_team)."""
    base = random_arena(11, size_range_m=(30.0, 30.0), min_gap_m=3.5 if n > 3 else 2.5)
    base = base.model_copy(
        update={"start": Pose(x_m=3.0, y_m=3.0, yaw_deg=45.0), "goals": (Goal(x_m=25.0, y_m=25.0),)}
    )
    return scaled_to_team(base, n, SCALABILITY_TEAM, f"sim-speed-{n}")


def bare_rtf(arena: Arena, n: int, sim_s: float) -> float:
    world = World(arena, 0, n)
    try:
        for i in range(n):
            world.io.actuate(i, ActuatorCommand(0.05, 15.0))
        steps = int(sim_s * world.physics.physics_hz)
        t0 = time.perf_counter()
        for _ in range(steps):
            pb.stepSimulation(physicsClientId=world.client)
        return sim_s / (time.perf_counter() - t0)
    finally:
        world.close()


def recorded_run(spec: RunSpec) -> tuple[dict, dict[str, list]]:
    """Run ``spec`` (no plot) and return its result and its record."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        spec.out_dir = Path(d)
        spec.plot = False
        result = run_team(spec)
        return result, load_record(Path(d) / "record.mcap")


def full_and_replay_rtf(arena: Arena, n: int, sim_s: float) -> tuple[float, float, dict]:
    """The full run's real-time factor, that of pybullet's stepping alone when the run's
    record is replayed (which must follow the recorded path), and where the full run's
    control steps went: µs per step for each part of ``wall_breakdown_s``, and the
    replay's physics."""
    r, rec = recorded_run(RunSpec(arena=arena, robots=n, max_time_s=sim_s))
    rep = replay(rec)
    if not rep.reproduced:
        raise RuntimeError(
            f"the replay of the {n}-robot run left its path at step {rep.first_deviation_step}"
        )
    # The replay compared every recorded control step: the full run's step count.
    per_step = {k: v / rep.steps * 1e6 for k, v in r["wall_breakdown_s"].items()}
    per_step["replay_physics"] = rep.physics_wall_s / rep.steps * 1e6
    return r["sim_time_s"] / r["wall_time_s"], rep.physics_rtf, per_step


def path_of(spec: RunSpec) -> tuple[dict, np.ndarray]:
    result, rec = recorded_run(spec)
    return result, np.array([[p["x_m"], p["y_m"]] for p in rec["/payload"]])


def mean_path_deviation(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance from each point of one path to the nearest point of the other (both ways)."""

    def one_way(p, q):
        return float(np.mean([np.min(np.hypot(*(q - x).T)) for x in p[::10]]))

    return 0.5 * (one_way(a, b) + one_way(b, a))


def fidelity() -> dict:
    arena = Arena(
        name="fidelity",
        size_m=(20.0, 12.0),
        obstacles=(
            Obstacle(x_m=9.0, y_m=6.2, radius_m=0.7),
            Obstacle(x_m=14.0, y_m=4.5, radius_m=0.5),
        ),
        start=Pose(x_m=2.0, y_m=6.0, yaw_deg=0.0),
        goals=(Goal(x_m=18.0, y_m=6.0),),
    )
    fast, p_fast = path_of(RunSpec(arena=arena))
    ref, p_ref = path_of(
        RunSpec(
            arena=arena,
            physics=PhysicsConfig(solver_iterations=50),
            sensors=SimSensorConfig(
                range_rate_hz=60.0, light_rate_hz=60.0, range_casting="pybullet"
            ),
        )
    )
    dev = mean_path_deviation(p_fast, p_ref)
    t_f, t_r = fast["completion_time_s"], ref["completion_time_s"]
    rel = abs(t_f - t_r) / t_r if (t_f is not None and t_r is not None) else math.inf
    return {
        "fast": fast,
        "ref": ref,
        "dev": dev,
        "rel": rel,
        "ok": dev <= PATH_TOLERANCE_M
        and rel <= TIME_TOLERANCE
        and fast["collisions"] == ref["collisions"],
    }


def seconds(t: float | None) -> str:
    return "not reached" if t is None else f"{t:.2f} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=40.0, help="simulated seconds per measurement")
    ap.add_argument(
        "--repeat", type=int, default=3, help="measurements of each, interleaved; the best counts"
    )
    ap.add_argument(
        "--sizes",
        default=",".join(map(str, SIZES)),
        help="team sizes, comma-separated (default %(default)s)",
    )
    args = ap.parse_args()
    sizes = [int(x) for x in args.sizes.split(",")]
    out: dict[str, object] = {}
    steps: dict[int, dict[str, float]] = {}
    targets: list[Target] = []
    print(
        f"{'team':>5s}{'full RTF':>10s}{'bare RTF':>10s}{'overhead':>10s}"
        f"{'replay RTF':>12s}{'overhead':>10s}"
    )
    for n in sizes:
        arena = bench_arena(n)
        # Interleaved repeats, best of each (as timeit does): this machine's speed drifts
        # by 10-20 % over seconds, and every side gets the same treatment.
        bare = full = physics = 0.0
        for _ in range(args.repeat):
            bare = max(bare, bare_rtf(arena, n, args.sim_s))
            f, p, parts = full_and_replay_rtf(arena, n, args.sim_s)
            if f > full:
                steps[n] = parts
            full, physics = max(full, f), max(physics, p)
        # A full run is never faster than bare stepping of its world: that bounds the rtf.
        if n in RTF_TARGETS:
            targets += [
                Target(f"rtf_{n}", ">=", RTF_TARGETS[n], full, bare, f"bare_rtf_{n}"),
                Target(f"overhead_{n}", "<=", 1.5, bare / full),
            ]
        targets.append(Target(f"replay_overhead_{n}", "<=", REPLAY_OVERHEAD_TARGET, physics / full))
        out[f"rtf_{n}"] = round(full, 2)
        out[f"bare_rtf_{n}"] = round(bare, 2)
        out[f"overhead_{n}"] = round(bare / full, 2)
        out[f"replay_rtf_{n}"] = round(physics, 2)
        out[f"replay_overhead_{n}"] = round(physics / full, 2)
        print(
            f"{n:5d}{full:10.2f}{bare:10.2f}{bare / full:9.2f}x"
            f"{physics:12.2f}{physics / full:9.2f}x"
        )
    print("replay: the same run's own physics, its record replayed open loop")
    out["targets"] = report("targets (on one core):", targets)
    # Where the best full run's control steps went (its result's wall_breakdown_s).
    cols = ("agents", "physics", "collisions", "record", "other", "replay_physics")
    print("µs per control step of the best full run (replay_physics: the same run replayed)")
    print(f"{'team':>5s}" + "".join(f"{c:>15s}" for c in cols) + f"{'agents/robot':>14s}")
    for n, parts in steps.items():
        print(
            f"{n:5d}" + "".join(f"{parts[c]:15.0f}" for c in cols) + f"{parts['agents'] / n:14.0f}"
        )
        out[f"step_us_{n}"] = {c: round(parts[c], 1) for c in cols}
    fid = fidelity()
    print(
        f"fidelity vs reference (50 iterations, 60 Hz sensors, pybullet rays): mean path "
        f"deviation "
        f"{fid['dev']:.3f} m (limit {PATH_TOLERANCE_M}), completion "
        f"{seconds(fid['fast']['completion_time_s'])} vs "
        f"{seconds(fid['ref']['completion_time_s'])} "
        f"(rel. diff {fid['rel']:.3f}, limit {TIME_TOLERANCE}), collisions "
        f"{fid['fast']['collisions']} vs {fid['ref']['collisions']}: "
        f"{'OK' if fid['ok'] else 'DIFFERENT'}"
    )
    out.update(
        {
            "fidelity_path_mean_dev_m": round(fid["dev"], 4),
            "fidelity_time_rel_diff": round(fid["rel"], 4),
            "fidelity_ok": fid["ok"],
        }
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
