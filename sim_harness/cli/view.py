"""``coopnav-sim animate``, ``watch`` and ``layout``: a record as a moving picture, a
headless look at a live view, and the Foxglove layout."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from sim_harness.cli.options import json_option
from sim_harness.errors import UserError


def add_commands(sub: Any) -> None:
    an = sub.add_parser(
        "animate",
        help="a record as an animation (.gif, .mp4) or one frame (.png)",
        description="Each robot with its wheels' steering, the payload, failed robots, the "
        "path so far and the time; --rays adds the range rays (docs/viewing.md).",
    )
    an.add_argument("record", type=Path, help="record.mcap written by run, demo or world")
    an.add_argument("--out", type=Path, required=True, help="run.gif, run.mp4 or frame.png")
    an.add_argument("--fps", type=float, default=10.0, help="frames per second of video")
    an.add_argument(
        "--speed", type=float, default=4.0, help="simulated seconds per second of video"
    )
    an.add_argument("--rays", action="store_true", help="draw the range rays that hit")
    an.add_argument(
        "--follow", type=float, metavar="M", help="a window M metres wide that follows the team"
    )
    an.add_argument("--at", type=float, metavar="T", help="a .png's moment (s; default: the end)")
    an.add_argument("--dpi", type=int, default=90)
    json_option(an, "what was written")
    an.set_defaults(func=cmd_animate)
    w = sub.add_parser(
        "watch",
        help="connect to a live view (--live) and count what it serves, per channel",
    )
    w.add_argument("address", nargs="?", default="127.0.0.1:8765", help="HOST:PORT")
    w.add_argument(
        "--seconds", type=float, default=5.0, help="how long to watch (0: until the run ends)"
    )
    w.set_defaults(func=cmd_watch)
    lay = sub.add_parser(
        "layout", help="write the Foxglove layout for coopnav runs (docs/foxglove-layout.json)"
    )
    lay.add_argument("--out", type=Path, required=True, help="the layout's JSON file")
    lay.set_defaults(func=cmd_layout)


def cmd_animate(args: argparse.Namespace) -> int:
    from sim_harness.view.animate import AnimateError, AnimateOptions, animate

    if not args.record.is_file():
        raise UserError(f"{args.record}: no such record")
    opts = AnimateOptions(
        fps=args.fps,
        speed=args.speed,
        rays=args.rays,
        follow_m=args.follow,
        dpi=args.dpi,
        at_s=args.at,
    )

    def progress(k: int, n: int) -> None:
        if sys.stderr.isatty() and (k == n or k % 20 == 0):
            print(f"\rframe {k}/{n}", end="\n" if k == n else "", file=sys.stderr, flush=True)

    try:
        done = animate(args.record, args.out, opts, progress)
    except AnimateError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(done))
    else:
        print(f"wrote {done['out']}: {done['frames']} frame(s)")
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    from coopnav.live import LiveError, parse_address
    from sim_harness.view.watch import watch

    try:
        addr = parse_address(args.address)
    except LiveError as exc:
        raise UserError(str(exc)) from None
    try:
        seen = watch(f"ws://{addr}", args.seconds or None)
    except OSError as exc:
        raise UserError(f"{addr}: no live view answers there ({exc})") from None
    print(json.dumps(seen.as_dict()))
    return 0


def cmd_layout(args: argparse.Namespace) -> int:
    from sim_harness.view.layout import layout_json

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(layout_json())
    print(f"wrote {args.out}: import it in Foxglove (Layouts -> Import from file)")
    return 0
