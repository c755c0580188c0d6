"""``coopnav-sim run``, ``demo``, ``arena`` and ``replay``: one team in one process, an
arena to edit, and a record's physics re-simulated."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from sim_harness.cli.options import (
    controller_config,
    controller_options,
    json_option,
    print_result,
    summary_paragraph,
    team_options,
    team_spec,
    with_progress,
)
from sim_harness.errors import UserError


def add_commands(sub: Any) -> None:
    run = sub.add_parser("run", help="run one team to one goal", parents=[team_options()])
    controller_options(run)
    json_option(run)
    run.set_defaults(func=cmd_run)
    arena = sub.add_parser("arena", help="write a random arena file to edit")
    arena.add_argument("--seed", type=int, required=True)
    arena.add_argument("--out", type=Path, required=True)
    arena.set_defaults(func=cmd_arena)
    demo = sub.add_parser(
        "demo",
        help="the main job: a 3-robot team through a random arena",
        parents=[team_options(goal=1, out=Path("out/demo"))],
    )
    controller_options(demo)
    demo.set_defaults(func=cmd_demo)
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
    json_option(rp)
    rp.set_defaults(func=cmd_replay)


def _run(args: argparse.Namespace, quiet: bool) -> dict[str, Any]:
    from sim_harness.episode.run import run_team

    spec = team_spec(args, config=controller_config(args), out_dir=args.out, gui=args.gui)
    distance = spec.arena.distance_to_goal(args.goal)
    return with_progress(not quiet, distance, lambda p: run_team(spec, progress=p))


def cmd_run(args: argparse.Namespace) -> int:
    return print_result(args, _run(args, quiet=args.json))


def cmd_arena(args: argparse.Namespace) -> int:
    from sim_harness.world.arena import random_arena

    arena = random_arena(args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(arena.to_json() + "\n")
    print(
        f"wrote {args.out}: {arena.size_m[0]:.1f} x {arena.size_m[1]:.1f} m, "
        f"{len(arena.obstacles)} obstacles, {len(arena.goals)} goals"
    )
    return 0


def _arena_name(args: argparse.Namespace) -> str:
    if args.trap is not None:
        return f"trap course {args.trap}"
    return str(args.arena or f"random arena {args.arena_seed or 1}")


def cmd_demo(args: argparse.Namespace) -> int:
    print(
        f"coopnav demo: {args.robots} robots carry a payload through "
        f"{_arena_name(args)} to goal {args.goal} "
        "(pybullet, one agent per robot)...",
        flush=True,
    )
    result = _run(args, quiet=False)
    print(summary_paragraph(result, args.out))
    if args.out is not None:
        # An animation takes about a third of a second per simulated second: longer than
        # the demo should wait, so it says how.
        print(
            f"To see it move: coopnav-sim animate {args.out / 'record.mcap'} --out "
            f"{args.out / 'run.gif'}; or open the record in Foxglove with the layout "
            "docs/foxglove-layout.json, or watch a run as it goes with --live "
            "(docs/viewing.md)."
        )
    return 0 if result["reached"] else 1


def cmd_replay(args: argparse.Namespace) -> int:
    from sim_harness.episode.record import load_record
    from sim_harness.episode.replay import ReplayError, replay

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
