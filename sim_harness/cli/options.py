"""What the ``coopnav-sim`` commands share: the options of a team run and of where an
experiment's runs go, reading them into a run or a runner, the progress bars, and
printing a run's result. A command group's module (sim_harness.cli.team, serve,
bench, search) adds its own subcommands from these."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from coopnav.config_files import load_config
from coopnav.core.config import ControllerConfig
from coopnav.live import DEFAULT_ADDRESS
from sim_harness.errors import UserError


def team_options(
    *, goal: int = 0, robots: int | None = 3, out: Path | None = None
) -> argparse.ArgumentParser:
    """The options of a team run (``run``, ``world``, ``demo``, ``hil``): the arena, the
    goal, the team and its failures, the seed, the time limit, the output.
    ``robots=None``: the option is required."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("team run")
    g.add_argument("--arena", type=Path, help="arena JSON file")
    g.add_argument("--arena-seed", type=int, help="random arena from this seed (default 1)")
    g.add_argument(
        "--trap",
        metavar="COURSE",
        help="a trap course of bench traps (u-3, u-6, wall, lips, u-offset, two-cups), with "
        "its time limit unless --max-time-s",
    )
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
    g.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_ADDRESS,
        metavar="HOST:PORT",
        help=f"serve the run live to Foxglove over WebSocket (default {DEFAULT_ADDRESS}, "
        "loopback only: docs/viewing.md)",
    )
    g.add_argument(
        "--live-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="with --live: wait up to S seconds for a client before the first step",
    )
    return p


def live_address(args: argparse.Namespace) -> Any:  # -> LiveAddress | None
    """``--live``'s address, checked; None without ``--live``."""
    from coopnav.live import LiveError, parse_address, require_sdk

    if not 0.0 <= args.live_wait <= 3600.0:
        raise UserError(f"--live-wait must be between 0 and 3600 s, got {args.live_wait}")
    if args.live is None:
        if args.live_wait:
            raise UserError("--live-wait waits for a client of --live; give --live too")
        return None
    try:
        require_sdk()
        return parse_address(args.live)
    except LiveError as exc:
        raise UserError(str(exc)) from None


def controller_options(p: argparse.ArgumentParser) -> None:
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


def json_option(p: argparse.ArgumentParser, what: str = "the result") -> None:
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON line")


def executor_options(p: argparse.ArgumentParser) -> None:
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


# -- a team run -------------------------------------------------------------------------


def load_arena(args: argparse.Namespace) -> Any:  # -> Arena
    from sim_harness.world.arena import load_arena as load
    from sim_harness.world.arena import random_arena

    given = [
        o
        for o, v in (
            ("--arena", args.arena),
            ("--arena-seed", args.arena_seed),
            ("--trap", getattr(args, "trap", None)),
        )
        if v is not None
    ]
    if len(given) > 1:
        raise UserError(
            f"give one of --arena FILE, --arena-seed N or --trap COURSE, not {' and '.join(given)}"
        )
    if getattr(args, "trap", None) is not None:
        from sim_harness.world import traps

        try:
            return traps.trap_arena(args.trap)
        except ValueError as e:
            raise UserError(f"--trap: {e}") from None
    if args.arena is not None:
        return load(args.arena)
    return random_arena(args.arena_seed if args.arena_seed is not None else 1)


def team_spec(args: argparse.Namespace, **extra: Any) -> Any:  # -> RunSpec
    """The team run the options ask for (arena, goal, team, failures, seed, time limit)."""
    from sim_harness.episode.spec import RunSpec
    from sim_harness.world.team import LONE_ROBOT, MAX_TEAM, MIN_TEAM

    arena = load_arena(args)
    arena.goal(args.goal)  # validates the goal number
    if args.robots == 1:
        raise UserError(f"--robots 1: a team needs at least {MIN_TEAM} robots; {LONE_ROBOT}")
    if not MIN_TEAM <= args.robots <= MAX_TEAM:
        raise UserError(f"--robots must be between {MIN_TEAM} and {MAX_TEAM}, got {args.robots}")
    if args.max_time_s is not None and args.max_time_s <= 0:
        raise UserError(f"--max-time-s must be positive, got {args.max_time_s}")
    max_time_s = args.max_time_s
    if max_time_s is None and getattr(args, "trap", None) is not None:
        from sim_harness.world import traps

        max_time_s = traps.time_limit_s(args.trap)
    return RunSpec(
        arena=arena,
        goal_index=args.goal,
        robots=args.robots,
        fail=args.fail,
        seed=args.seed,
        max_time_s=max_time_s,
        live=live_address(args),
        live_wait_s=args.live_wait,
        **extra,
    )


def controller_config(args: argparse.Namespace) -> ControllerConfig:
    """``--config`` with the ``--negotiation`` and ``--neighbour-selection`` overrides."""
    update = {}
    if args.negotiation is not None:
        update["scheme"] = args.negotiation
    if args.neighbour_selection is not None:
        update["neighbour_selection"] = args.neighbour_selection
    return load_config(args.config).with_negotiation(**update)


def sizes(text: str | None) -> tuple[int, ...] | None:
    """``--sizes 3,6,20``: team sizes for the scalability and convergence benches."""
    from sim_harness.world.team import MAX_TEAM, MIN_TEAM

    if text is None:
        return None
    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(
            f"--sizes: give team sizes as comma-separated integers, got {text!r}"
        ) from None
    if not out or any(not MIN_TEAM <= n <= MAX_TEAM for n in out):
        raise UserError(
            f"--sizes: team sizes must be between {MIN_TEAM} and {MAX_TEAM}, got {text!r}"
        )
    return out


def with_progress(
    show: bool, distance_m: float, run: Callable[[Callable[[float, float, float], None]], Any]
) -> Any:
    """``run(progress)`` under a progress bar on stderr; a ValueError is a user error."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("[bold]sim {task.fields[t]:6.1f} s"),
        BarColumn(),
        TextColumn("goal {task.fields[d]:5.1f} m away"),
        TimeElapsedColumn(),
        transient=True,
        disable=not (show and sys.stderr.isatty()),
        console=Console(stderr=True),
    )
    with bar:
        task = bar.add_task("run", total=1.0, t=0.0, d=distance_m)

        def progress(t: float, t_max: float, d: float) -> None:
            bar.update(task, completed=t / t_max, t=t, d=d)

        try:
            return run(progress)
        except ValueError as exc:
            raise UserError(str(exc)) from exc


def print_result(args: argparse.Namespace, result: dict[str, Any]) -> int:
    """A team run's result as a paragraph (or a JSON line); exit 0 when it arrived."""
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


# -- an experiment's runs ---------------------------------------------------------------


@contextlib.contextmanager
def executor_errors() -> Iterator[None]:
    """An executor that cannot run (Dask missing, no scheduler) is a user error."""
    from sim_harness.experiments.executor import ExecutorError

    try:
        yield
    except ExecutorError as exc:
        raise UserError(str(exc)) from None


def runner(args: argparse.Namespace, jobs: list) -> Any:  # -> Runner
    """The command's executor (``--executor``, ``--jobs``, ``--scheduler``), its cluster
    already starting in the background when there are runs to do. A bad option is a
    user error."""
    from sim_harness.experiments.executor import Runner
    from sim_harness.experiments.runs import load_done

    if args.scheduler is not None and args.executor != "dask":
        raise UserError("--scheduler is for --executor dask")
    if args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    with executor_errors():
        r = Runner(args.executor, args.jobs, args.scheduler)
        done = load_done(args.out / "runs.jsonl") if args.resume else {}
        if any(j.key not in done for j in jobs):
            r.start()
    return r


def counting_bar(args: argparse.Namespace, label: str) -> Any:  # -> rich.progress.Progress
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


def kept_runs(args: argparse.Namespace, jobs: list) -> int:
    """How many of ``jobs`` an earlier command finished in ``--out`` (with ``--resume``)."""
    from sim_harness.experiments.runs import load_done

    if not args.resume:
        return 0
    return len(set(load_done(args.out / "runs.jsonl")) & {j.key for j in jobs})


def run_jobs(args: argparse.Namespace, jobs: list) -> tuple[list, float, int]:
    """The jobs run with the command's executor options, under a progress bar: the rows,
    the wall time and how many runs started again because their worker died. A bad
    executor option is a user error."""
    from rich.markup import escape

    from sim_harness.experiments.runs import execute

    t0 = time.perf_counter()
    with runner(args, jobs) as r:
        stats: dict[str, Any] = {}
        bar = counting_bar(args, "bench")
        task = bar.add_task("bench", total=len(jobs), last="")

        def done(row: dict[str, Any]) -> None:
            outcome = "reached" if row["result"]["reached"] else "NOT reached"
            # A sweep's key holds its setting in brackets, which rich would take for markup.
            bar.update(task, advance=1, last=f"{escape(row['key'])}: {outcome}")

        with executor_errors(), bar:
            rows = execute(jobs, args.out, args.jobs, args.resume, done, stats=stats, runner=r)
    return rows, time.perf_counter() - t0, stats.get("rerun", 0)


def print_outputs(args: argparse.Namespace, result: dict[str, Any], table: Path, more: str) -> int:
    """An experiment's JSON line (--json), or its table and where its outputs are."""
    if args.json:
        print(json.dumps(result))
    else:
        print(table.read_text())
        print(more)
    return 0
