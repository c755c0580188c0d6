"""``coopnav-sim``: run teams in the pybullet world.

    coopnav-sim run [--arena FILE | --arena-seed N] [--goal K] [--robots N] [--fail K]
                    [--seed S] [--max-time-s T] [--config FILE] [--out DIR] [--json]
    coopnav-sim arena --seed N --out FILE
    coopnav-sim demo [--out DIR]
    coopnav-sim world --robots N --team T [--arena FILE | --arena-seed N] [--goal K]
                      [--lockstep | --realtime] [--zenoh-config FILE] [--out DIR] [--json]
    coopnav-sim replay RECORD [--tolerance-m X] [--json]
    coopnav-sim bench {success,scalability,robustness,convergence,all,faults} [--jobs N]
                      [--executor local|dask] [--scheduler ADDRESS] [--seed S] [--quick]
                      [--negotiation LIST] [--resume] [--out DIR] [--json]
    coopnav-sim sweep --param FIELD=VALUES ... [--experiment E] [--executor ...] --out DIR
    coopnav-sim tune --param FIELD=RANGE ... --trials N [--storage URL] [--executor ...]

User errors (a malformed arena or config file, an impossible option) are
reported as ``error: ...`` naming the file, the field and the problem, with
exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coopnav.core.config import ConfigError, ControllerConfig, load_config
from coopnav.transport.zenoh_session import add_zenoh_options
from sim_harness.errors import UserError

# What ``pip install 'coopnav[sim]'`` adds to the base install.
SIM_EXTRA = frozenset({"pybullet", "matplotlib", "mcap", "rich", "tomli_w"})


def _progress_bar(enabled: bool):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("[bold]sim {task.fields[t]:6.1f} s"),
        BarColumn(),
        TextColumn("goal {task.fields[d]:5.1f} m away"),
        TimeElapsedColumn(),
        transient=True,
        disable=not enabled,
        console=__import__("rich.console").console.Console(stderr=True),
    )


def _load_arena(args: argparse.Namespace):
    from sim_harness.arena import load_arena, random_arena

    if args.arena is not None and args.arena_seed is not None:
        raise UserError("give --arena FILE or --arena-seed N, not both")
    if args.arena is not None:
        return load_arena(args.arena)
    return random_arena(args.arena_seed if args.arena_seed is not None else 1)


def _team_spec(args: argparse.Namespace, **extra: Any):  # -> RunSpec (imported lazily)
    """The team run the options ask for (arena, goal, team, failures, seed, time limit)."""
    from sim_harness.run import RunSpec

    arena = _load_arena(args)
    arena.goal(args.goal)  # validates the goal number
    from sim_harness.team import LONE_ROBOT, MIN_TEAM

    if args.robots == 1:
        raise UserError(f"--robots 1: a team needs at least {MIN_TEAM} robots; {LONE_ROBOT}")
    if not MIN_TEAM <= args.robots <= 64:
        raise UserError(f"--robots must be between {MIN_TEAM} and 64, got {args.robots}")
    if args.max_time_s is not None and args.max_time_s <= 0:
        raise UserError(f"--max-time-s must be positive, got {args.max_time_s}")
    return RunSpec(
        arena=arena,
        goal_index=args.goal,
        robots=args.robots,
        fail=args.fail,
        seed=args.seed,
        max_time_s=args.max_time_s,
        **extra,
    )


def _with_progress(
    show: bool, distance_m: float, run: Callable[[Callable[[float, float, float], None]], Any]
) -> Any:
    """``run(progress)`` under a progress bar on stderr; a ValueError is a user error."""
    with _progress_bar(show and sys.stderr.isatty()) as bar:
        task = bar.add_task("run", total=1.0, t=0.0, d=distance_m)

        def progress(t: float, t_max: float, d: float) -> None:
            bar.update(task, completed=t / t_max, t=t, d=d)

        try:
            return run(progress)
        except ValueError as exc:
            raise UserError(str(exc)) from exc


def _controller_config(args: argparse.Namespace) -> ControllerConfig:
    """``--config`` with the ``--negotiation`` and ``--neighbour-selection`` overrides."""
    update = {}
    if args.negotiation is not None:
        update["scheme"] = args.negotiation
    if args.neighbour_selection is not None:
        update["neighbour_selection"] = args.neighbour_selection
    return load_config(args.config).with_negotiation(**update)


def _run(args: argparse.Namespace, quiet: bool) -> dict[str, Any]:
    from sim_harness.run import run_team

    spec = _team_spec(args, config=_controller_config(args), out_dir=args.out, gui=args.gui)
    distance = spec.arena.distance_to_goal(args.goal)
    return _with_progress(not quiet, distance, lambda p: run_team(spec, progress=p))


def _print_result(args: argparse.Namespace, result: dict[str, Any]) -> int:
    if args.json:
        print(json.dumps(result))
    else:
        print(summary_paragraph(result, args.out))
    return 0 if result["reached"] else 1


def _wall_shares(r: dict[str, Any]) -> str:
    """Where the wall time went, as shares: physics, the robots (their ticks, or on the
    world server waiting for their agents) and the record."""
    parts, wall = r.get("wall_breakdown_s"), r["wall_time_s"]
    if not parts or wall <= 0.0:
        return ""
    return "; " + ", ".join(
        f"{name} {100 * parts[key] / wall:.0f}%"
        for name, key in (("physics", "physics"), ("robots", "agents"), ("record", "record"))
    )


def summary_paragraph(r: dict[str, Any], out: Path | None) -> str:
    col = r["collisions"]
    if r["reached"]:
        outcome = (
            f"reached the goal {r['distance_m']:.1f} m away in "
            f"{r['completion_time_s']:.1f} s of simulated time"
        )
    else:
        outcome = (
            f"did not reach the goal {r['distance_m']:.1f} m away within {r['sim_time_s']:.0f} s"
        )
    failed = f" ({r['failed']} failed)" if r["failed"] else ""
    text = (
        f"A team of {r['robots']} robots{failed} carrying one payload through arena "
        f"{r['arena']!r} {outcome}, with {col['major']} major and {col['minor']} minor "
        f"collisions. Heading error (direction of travel vs negotiated heading) averaged "
        f"{r['heading_error_deg']:.1f} deg; the robots' negotiated headings differed by "
        f"{r['convergence_error_deg']:.2f} deg on average (convergence error); each robot "
        f"moved in its required direction {100 * r['cooperation']:.0f}% of the time. "
        f"The run took {r['wall_time_s']:.1f} s of wall time (real-time factor "
        f"{r['rtf']:.1f}{_wall_shares(r)})."
    )
    if out is not None:
        text += f" Picture: {out / 'trajectory.png'}; record (MCAP): {out / 'record.mcap'}."
    return text


def cmd_run(args: argparse.Namespace) -> int:
    return _print_result(args, _run(args, quiet=args.json))


def cmd_arena(args: argparse.Namespace) -> int:
    from sim_harness.arena import random_arena

    arena = random_arena(args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(arena.to_json() + "\n")
    print(
        f"wrote {args.out}: {arena.size_m[0]:.1f} x {arena.size_m[1]:.1f} m, "
        f"{len(arena.obstacles)} obstacles, {len(arena.goals)} goals"
    )
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    print(
        f"coopnav demo: {args.robots} robots carry a payload through "
        f"{args.arena or f'random arena {args.arena_seed or 1}'} to goal {args.goal} "
        "(pybullet, one agent per robot)...",
        flush=True,
    )
    result = _run(args, quiet=False)
    print(summary_paragraph(result, args.out))
    return 0 if result["reached"] else 1


def cmd_replay(args: argparse.Namespace) -> int:
    from sim_harness.record import load_record
    from sim_harness.replay import ReplayError, replay

    if args.tolerance_m <= 0:
        raise UserError(f"--tolerance-m must be positive, got {args.tolerance_m}")
    try:
        record = load_record(args.record)
    except OSError as exc:
        raise UserError(f"{args.record}: {exc.strerror or exc}") from exc
    except Exception as exc:  # the mcap reader's errors for a file that is not MCAP
        raise UserError(f"{args.record}: not a readable MCAP record: {exc}") from exc
    try:
        res = replay(record, args.tolerance_m)
    except ReplayError as exc:
        raise UserError(f"{args.record}: {exc}") from exc
    if args.json:
        print(json.dumps(res.as_dict()))
    elif res.reproduced:
        print(
            f"{args.record}: the physics reproduced the recorded path over {res.steps} steps "
            f"({res.sim_time_s:.1f} s simulated; largest deviation {res.max_deviation_m:.2e} m); "
            f"pybullet stepping alone ran at {res.physics_rtf:.1f}x real time"
        )
    else:
        print(
            f"{args.record}: the replay left the recorded path at step "
            f"{res.first_deviation_step} (t = {res.first_deviation_t_s:.2f} s); largest "
            f"deviation {res.max_deviation_m:.3g} m (tolerance {res.tolerance_m:g} m)"
        )
    return 0 if res.reproduced else 1


def cmd_bench(args: argparse.Namespace) -> int:

    from sim_harness.bench import BENCHES, SCHEMES, plan, rerun_note, summarise
    from sim_harness.bench_report import write_outputs

    if args.bench == "faults":
        return _bench_faults(args)
    if args.conditions is not None:
        raise UserError("--conditions is for `bench faults`")
    benches = list(BENCHES) if args.bench == "all" else [args.bench]
    schemes = list(SCHEMES) if args.negotiation == "all" else args.negotiation.split(",")
    bad = [s for s in schemes if s not in SCHEMES]
    if bad:
        raise UserError(
            f"--negotiation: unknown scheme(s) {bad}; choose from {', '.join(SCHEMES)} or 'all'"
        )
    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    if args.repeats is not None and args.repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {args.repeats}")
    sizes = _sizes(args.sizes)
    columns = _bench_columns(args.config or None, schemes)
    selection = args.neighbour_selection or ""
    jobs = [
        j
        for _label, config, scheme in columns
        for b in benches
        for j in plan(b, scheme, args.seed, args.quick, config, selection, args.repeats, sizes)
    ]
    rows, wall, rerun = _run_jobs(args, jobs)
    summaries = {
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
        for label, config, scheme in columns
    }
    meta = {
        "benches": benches,
        "schemes": schemes,
        "columns": {label: {"config": c or None, "scheme": s} for label, c, s in columns},
        "seed": args.seed,
        "quick": args.quick,
        "repeats": args.repeats,
        "sizes": list(sizes) if sizes else None,
        "neighbour_selection": args.neighbour_selection,
        "jobs": args.jobs,
        "executor": args.executor,
        "rerun": rerun,
        "wall_time_s": wall,
        "runs": len(rows),
    }
    figures = write_outputs(args.out, summaries, rows, wall, meta)
    # The JSON line's top level is the defaults' column (else the last one).
    labels = [label for label, _, _ in columns]
    primary = summaries["defaults"] if "defaults" in summaries else summaries[labels[-1]]
    if args.json:
        print(json.dumps({**primary, "by_column": summaries, "meta": meta}))
    else:
        print((args.out / "summary.md").read_text())
        print(
            f"{len(rows)} runs in {wall:.0f} s{rerun_note(rerun)}; results in "
            f"{args.out}/results.json, "
            f"{len(figures)} figures in {args.out}/"
        )
    return 0


def _run_jobs(args: argparse.Namespace, jobs: list) -> tuple[list, float, int]:
    """The jobs run with the command's executor options, under a progress bar: the rows,
    the wall time and how many runs started again because their worker died. A bad
    executor option is a user error."""
    from sim_harness.bench import execute

    t0 = time.perf_counter()
    with _runner(args, jobs) as runner:
        stats: dict[str, Any] = {}
        bar, done = _bench_progress(args, len(jobs))
        with _executor_errors(), bar:
            rows = execute(jobs, args.out, args.jobs, args.resume, done, stats=stats, runner=runner)
    return rows, time.perf_counter() - t0, stats.get("rerun", 0)


def _runner(args: argparse.Namespace, jobs: list):  # -> sim_harness.executor.Runner
    """The command's executor (``--executor``, ``--jobs``, ``--scheduler``), its cluster
    already starting in the background when there are runs to do. A bad option is a
    user error."""
    from sim_harness.bench import load_done
    from sim_harness.executor import Runner

    if args.scheduler is not None and args.executor != "dask":
        raise UserError("--scheduler is for --executor dask")
    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    with _executor_errors():
        runner = Runner(args.executor, args.jobs, args.scheduler)
        done = load_done(args.out / "runs.jsonl") if args.resume else {}
        if any(j.key not in done for j in jobs):
            runner.start()
    return runner


@contextlib.contextmanager
def _executor_errors():
    """An executor that cannot run (Dask missing, no scheduler) is a user error."""
    from sim_harness.executor import ExecutorError

    try:
        yield
    except ExecutorError as exc:
        raise UserError(str(exc)) from None


def counting_bar(args: argparse.Namespace, label: str):  # -> rich.progress.Progress
    """A progress bar on stderr counting finished items, with a ``last`` field for the
    latest; off with --json when stderr is not a terminal."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    return Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[last]}"),
        TimeElapsedColumn(),
        console=console,
        disable=args.json and not console.is_terminal,
    )


def _bench_progress(args: argparse.Namespace, total: int):
    """A progress bar on stderr (off with --json when stderr is not a terminal) and the
    callback that advances it with each finished run."""
    from rich.markup import escape

    bar = counting_bar(args, "bench")
    task = bar.add_task("bench", total=total, last="")

    def done(row: dict[str, Any]) -> None:
        r = row["result"]
        outcome = "reached" if r["reached"] else "NOT reached"
        # A sweep's key holds its setting in brackets, which rich would take for markup.
        bar.update(task, advance=1, last=f"{escape(row['key'])}: {outcome}")

    return bar, done


def _bench_faults(args: argparse.Namespace) -> int:
    """``bench faults``: the team under message loss, latency, sensor faults and failed
    robots (sim_harness.faults_bench)."""

    from sim_harness import faults_bench as fb

    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    for opt in ("negotiation", "config", "neighbour_selection", "sizes", "repeats"):
        default = "paper" if opt == "negotiation" else None
        if getattr(args, opt) != default:
            raise UserError(
                f"--{opt.replace('_', '-')} is not an option of `bench faults` "
                "(it runs the default controller)"
            )
    try:
        conds = fb.select(fb.conditions(args.quick), args.conditions)
    except ValueError as exc:
        raise UserError(f"--conditions: {exc}") from None
    jobs = fb.plan(conds, args.seed, args.quick)
    rows, wall, rerun = _run_jobs(args, jobs)
    summary = fb.summarise(conds, rows)
    meta = {
        "bench": "faults",
        "seed": args.seed,
        "quick": args.quick,
        "jobs": args.jobs,
        "executor": args.executor,
        "rerun": rerun,
        "wall_time_s": wall,
        "runs": len(rows),
    }
    (args.out / "results.json").write_text(
        json.dumps({"meta": meta, "summary": summary, "runs": rows}, indent=1)
    )
    (args.out / "summary.md").write_text(fb.markdown(summary, wall, rerun))
    fb.plot(summary, args.out / "faults.png")
    if args.json:
        print(json.dumps({**fb.round_rates(summary), "meta": meta}))
    else:
        print((args.out / "summary.md").read_text())
        print(f"{len(rows)} runs in {wall:.0f} s; {args.out}/results.json, {args.out}/faults.png")
    return 0


def _sizes(text: str | None) -> tuple[int, ...] | None:
    """``--sizes 3,6,20``: team sizes for the scalability bench."""
    if text is None:
        return None
    try:
        sizes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(
            f"--sizes: give team sizes as comma-separated integers, got {text!r}"
        ) from None
    from sim_harness.team import MIN_TEAM

    bad = [n for n in sizes if not MIN_TEAM <= n <= 64]
    if not sizes or bad:
        raise UserError(f"--sizes: team sizes must be between {MIN_TEAM} and 64, got {text!r}")
    return sizes


def _bench_columns(configs: list[str] | None, schemes: list[str]) -> list[tuple[str, str, str]]:
    """(column label, configuration file or "" for the defaults, scheme) per column.
    No --config: configs/paper.toml (the paper's scheme only) beside the defaults."""
    from sim_harness.bench import PAPER_CONFIG

    if configs is None:
        if not PAPER_CONFIG.exists():
            raise UserError(
                f"{PAPER_CONFIG} is missing (it comes with the source tree); name the "
                "configurations to bench with --config FILE or --config defaults"
            )
        configs = [str(PAPER_CONFIG), "defaults"]
    columns = []
    for c in configs:
        if c == "defaults":
            label, path = "defaults", ""
        else:
            p = Path(c)
            load_config(p)  # report a bad file now, not in every worker
            path = str(p.resolve())
            label = f"configs/{p.name}" if p.resolve().parent.name == "configs" else str(p)
        for s in schemes:
            name = label if s == "paper" and len(schemes) == 1 else f"{label}, {s}"
            columns.append((name, path, s))
    labels = [c[0] for c in columns]
    if len(set(labels)) != len(labels):
        raise UserError(f"--config: the same configuration twice ({labels})")
    return columns


def cmd_world(args: argparse.Namespace) -> int:
    from coopnav.transport.auth import TeamKey, TeamKeyError
    from coopnav.transport.zenoh_session import (
        ZenohConfigError,
        close_session,
        session_from_options,
    )
    from sim_harness.world_server import WorldServer

    spec = _team_spec(args)
    try:
        key = TeamKey.from_file(args.team_key) if args.team_key else None
    except TeamKeyError as exc:
        raise UserError(str(exc)) from None
    try:
        session = session_from_options(args)
    except ZenohConfigError as exc:
        raise UserError(str(exc)) from None
    try:
        server = WorldServer(
            spec,
            args.team,
            session,
            mode="realtime" if args.realtime else "lockstep",
            key=key,
            deadline_s=args.deadline_ms / 1000.0,
            join_timeout_s=args.join_timeout_s,
            rate=args.rate,
        )
        distance = spec.arena.distance_to_goal(args.goal)
        result = _with_progress(not args.json, distance, lambda p: server.run(args.out, p))
        code = _print_result(args, result)  # before the session's close, which may wait
    finally:
        close_session(session, logging.getLogger("coopnav.world"))
    return code


def cmd_hil(args: argparse.Namespace) -> int:
    from sim_harness.hil import HilSpec, run_hil

    spec = _team_spec(args)  # the team run's options are checked before anything starts
    if not 0.0 <= args.agent_gap_s <= 30.0:
        raise UserError(f"--agent-gap-s must be between 0 and 30, got {args.agent_gap_s}")
    if args.signing_key is not None:
        from coopnav.hal.mavlink.contract import SigningKeyError, read_signing_key

        try:
            read_signing_key(args.signing_key)
        except SigningKeyError as exc:
            raise UserError(str(exc)) from None
    if args.config is not None and not args.config.is_file():
        raise UserError(f"--config {args.config}: no such file")
    world_args = ["--goal", str(args.goal), "--fail", str(args.fail), "--seed", str(args.seed)]
    if args.arena is not None:
        world_args += ["--arena", str(args.arena)]
    elif args.arena_seed is not None:
        world_args += ["--arena-seed", str(args.arena_seed)]
    if args.max_time_s is not None:
        world_args += ["--max-time-s", str(args.max_time_s)]
    hil = HilSpec(
        team=args.team,
        robots=spec.robots,
        world_args=world_args,
        agent_args=["--config", str(args.config)] if args.config is not None else [],
        serial=args.serial,
        baud=args.baud,
        signing_key=args.signing_key,
        out=args.out,
        join_timeout_s=args.join_timeout_s,
        agent_gap_s=args.agent_gap_s,
        profile=args.profile,
    )
    show = not args.json and sys.stderr.isatty()
    t0 = time.monotonic()

    def tick(h: Any) -> None:
        if show:
            up = h.running()
            n = spec.robots
            b = sum(up.get(f"bridge{k}", False) for k in range(n))
            a = sum(up.get(f"agent{k}", False) for k in range(n))
            print(
                f"\rhil: {time.monotonic() - t0:5.0f} s; bridges {b}/{n}, agents {a}/{n} running",
                end="",
                file=sys.stderr,
                flush=True,
            )

    result = run_hil(hil, tick)
    if show:
        print(file=sys.stderr)
    if result["hil"].get("interrupted"):
        print(
            f"hil: interrupted; every process stopped: {result['hil']['exit_status']}",
            file=sys.stderr,
        )
        if args.json:
            print(json.dumps(result))
        return 130
    if "reached" not in result:
        print(f"error: the world server gave no result: {result['hil']}", file=sys.stderr)
        if args.json:
            print(json.dumps(result))
        return 1
    code = _print_result(args, result)
    if not args.json:
        h = result["hil"]
        print(f"processes: {h['exit_status']}")
        for k, link in h["links"].items():
            b, a = link["bridge"], link["agent"]
            print(
                f"robot {k}: bridge sent {b.get('packets_sent', 0)} packets "
                f"(max link use {100 * b.get('max_tx_utilisation', 0):.0f}% of {args.baud} baud), "
                f"commands {(b.get('events') or {}).get('commands', 0)}, dropped "
                f"{b.get('dropped', {})}; agent frames {a.get('frames', 0)}, dropped "
                f"{a.get('dropped', {})}"
            )
    return code if all(v == 0 for v in result["hil"]["exit_status"].values()) else 1


def _team_options(
    *, goal: int = 0, robots: int | None = 3, out: Path | None = None
) -> argparse.ArgumentParser:
    """The options of a team run (``run``, ``world``, ``demo``): the arena, the goal, the
    team and its failures, the seed, the time limit, the output. ``robots=None``: the
    option is required."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("team run")
    g.add_argument("--arena", type=Path, help="arena JSON file")
    g.add_argument("--arena-seed", type=int, help="random arena from this seed (default 1)")
    g.add_argument("--goal", type=int, default=goal, help="goal number in the arena")
    if robots is None:
        g.add_argument("--robots", type=int, required=True, help="robots in the team")
    else:
        g.add_argument("--robots", type=int, default=robots, help="robots in the team")
    g.add_argument("--fail", type=int, default=0, help="number of failed robots")
    g.add_argument("--seed", type=int, default=0, help="noise, loss and failure seed")
    g.add_argument(
        "--max-time-s",
        type=float,
        default=None,
        help="time limit (default grows with the distance to the goal)",
    )
    g.add_argument(
        "--out", type=Path, default=out, help="write result.json, record.mcap, trajectory.png"
    )
    return p


def _controller_options(p: argparse.ArgumentParser) -> None:
    """The in-process controller's options (``run``, ``demo``)."""
    p.add_argument("--config", type=Path, help="controller configuration (TOML or JSON)")
    p.add_argument(
        "--negotiation",
        choices=["paper", "ferrante", "average", "none"],
        help="override the configuration's negotiation scheme",
    )
    p.add_argument(
        "--neighbour-selection",
        choices=["nearest", "ring"],
        default=None,
        help="override the configuration's negotiation.neighbour_selection (who each robot "
        "negotiates with)",
    )
    p.add_argument("--gui", action="store_true", help="pybullet GUI (needs a display)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="coopnav-sim", description="Run robot teams in pybullet.")
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one team to one goal", parents=[_team_options()])
    _controller_options(run)
    run.add_argument("--json", action="store_true", help="print the result as one JSON line")
    run.set_defaults(func=cmd_run)
    arena = sub.add_parser("arena", help="write a random arena file to edit")
    arena.add_argument("--seed", type=int, required=True)
    arena.add_argument("--out", type=Path, required=True)
    arena.set_defaults(func=cmd_arena)
    demo = sub.add_parser(
        "demo",
        help="the main job: a 3-robot team through a random arena",
        parents=[_team_options(goal=1, out=Path("out/demo"))],
    )
    _controller_options(demo)
    demo.set_defaults(func=cmd_demo)
    world = sub.add_parser(
        "world",
        help="serve one team's world to agent processes (coopnav-agent --hal sim)",
        parents=[_team_options(robots=None)],
    )
    world.add_argument("--team", required=True, help="the agents' team name")
    mode = world.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        action="store_true",
        help="step when every live agent has answered (default)",
    )
    mode.add_argument("--realtime", action="store_true", help="step on the wall clock")
    world.add_argument(
        "--rate", type=float, default=1.0, help="real-time mode: simulated seconds per second"
    )
    world.add_argument(
        "--deadline-ms",
        type=float,
        default=500.0,
        help="lock-step: an agent silent this long for a tick is a failed robot",
    )
    world.add_argument(
        "--join-timeout-s", type=float, default=30.0, help="wait this long for agents at start"
    )
    add_zenoh_options(world)
    world.add_argument("--json", action="store_true", help="print the result as one JSON line")
    world.set_defaults(func=cmd_world)
    hil = sub.add_parser(
        "hil",
        help="hardware-in-the-loop: the world, and per robot firmware-bridge --hal sim and "
        "coopnav-agent --hal mavlink, as separate processes",
        parents=[_team_options()],
    )
    hil.add_argument("--team", default="hil", help="the team's name on Zenoh")
    hil.add_argument("--config", type=Path, help="the agents' controller configuration")
    hil.add_argument(
        "--serial",
        action="store_true",
        help="MAVLink over pseudo-terminal serial lines at --baud (default: UDP on loopback)",
    )
    hil.add_argument("--baud", type=int, default=57600, help="the serial lines' baud rate")
    hil.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file for every link")
    hil.add_argument(
        "--profile",
        choices=["contract", "ardupilot"],
        default="contract",
        help="the robots' firmware: coopnav's contract (default), or stock ArduPilot Rover "
        "with the coopnav script (the agents take their ArduPilot path)",
    )
    hil.add_argument(
        "--join-timeout-s", type=float, default=60.0, help="wait this long for the stack to start"
    )
    hil.add_argument(
        "--agent-gap-s",
        type=float,
        default=0.0,
        help="start each agent this long after the one before (robots that boot apart)",
    )
    hil.add_argument("--json", action="store_true", help="print the result as one JSON line")
    hil.set_defaults(func=cmd_hil)
    rp = sub.add_parser(
        "replay",
        help="re-simulate a record's physics from its commands and check it follows the path",
    )
    rp.add_argument("record", type=Path, help="record.mcap written by run, demo or world")
    rp.add_argument(
        "--tolerance-m",
        type=float,
        default=1e-6,
        help="largest payload deviation from the recorded path that still counts as the same",
    )
    rp.add_argument("--json", action="store_true", help="print the result as one JSON line")
    rp.set_defaults(func=cmd_replay)
    bench = sub.add_parser(
        "bench", help="the paper's experiments, and the team under faults (bench faults)"
    )
    bench.add_argument(
        "bench",
        choices=["success", "scalability", "robustness", "convergence", "all", "faults"],
        help="all: the paper's four; faults: message loss, latency and jitter, sensor "
        "faults and failed robots (docs/reliability.md)",
    )
    bench.add_argument(
        "--conditions",
        help="bench faults: only these conditions, comma-separated (e.g. loss-30,sensor-stuck)",
    )
    add_executor_options(bench)
    bench.add_argument("--seed", type=int, default=1, help="chooses arenas and noise")
    bench.add_argument("--quick", action="store_true", help="a small version (tests, CI)")
    bench.add_argument(
        "--negotiation",
        default="paper",
        help="scheme(s) to run, comma-separated, or 'all' (paper, ferrante, average, none)",
    )
    bench.add_argument(
        "--config",
        action="append",
        help="a controller configuration (TOML or JSON) to bench, one column of the "
        "summary each; 'defaults' for the defaults. Give it again for more columns. "
        "Default: configs/paper.toml (the paper's scheme only) and the defaults",
    )
    bench.add_argument(
        "--neighbour-selection",
        choices=["nearest", "ring"],
        default=None,
        help="override every configuration's negotiation.neighbour_selection",
    )
    bench.add_argument(
        "--sizes",
        help="scalability: team sizes, comma-separated (default the paper's 3,6,9,12,15)",
    )
    bench.add_argument(
        "--repeats",
        type=int,
        help="runs per course (default: 3; convergence 5; --quick 1)",
    )
    bench.add_argument(
        "--resume", action="store_true", help="keep the runs already in --out and do only the rest"
    )
    bench.add_argument("--out", type=Path, default=Path("out/bench"))
    bench.add_argument("--json", action="store_true", help="print the summaries as one JSON line")
    bench.set_defaults(func=cmd_bench)
    from sim_harness.search_cli import add_commands

    add_commands(sub)
    return ap


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """Where the runs of bench, sweep and tune go: --jobs, --executor, --scheduler."""
    p.add_argument("--jobs", type=int, default=1, help="parallel processes (or local workers)")
    p.add_argument(
        "--executor",
        choices=["local", "dask"],
        default="local",
        help="local: --jobs processes on this machine; dask: tasks on a Dask cluster "
        "(--scheduler, or a local cluster of --jobs workers); docs/experiments.md",
    )
    p.add_argument(
        "--scheduler", help="the Dask scheduler's address, e.g. tcp://host:8786 (--executor dask)"
    )


def _terminate(signum: int, _frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM ends a run like Ctrl-C: the record is finished


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except (ConfigError, UserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # bad numbers in options that reach the models
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; the record written so far is complete", file=sys.stderr)
        return 130
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] not in SIM_EXTRA:
            raise
        print(
            f"error: coopnav-sim needs {exc.name}, which comes with the simulation extra: "
            "pip install 'coopnav[sim]'",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
