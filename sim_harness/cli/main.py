"""``coopnav-sim``: run teams in the pybullet world.

    coopnav-sim run [--arena FILE | --arena-seed N] [--goal K] [--robots N] [--fail K]
                    [--seed S] [--max-time-s T] [--config FILE] [--out DIR] [--json]
    coopnav-sim arena --seed N --out FILE
    coopnav-sim demo [--out DIR]
    coopnav-sim world --robots N --team T [--arena FILE | --arena-seed N] [--goal K]
                      [--lockstep | --realtime] [--late wait|last] [--gone-after-s S]
                      [--team-key FILE | --insecure] [--zenoh-config FILE] [--out DIR] [--json]
    coopnav-sim hil [--robots N] [--serial [--baud B]] [--signing-key FILE]
                    [--profile contract|ardupilot] [--config FILE] [--out DIR] [--json]
    coopnav-sim flood --team T [--rate HZ] [--kind malformed|well-formed] [--seconds S]
    coopnav-sim replay RECORD [--tolerance-m X] [--json]
    coopnav-sim bench {success,scalability,robustness,convergence,all,faults} [--jobs N]
                      [--executor local|dask] [--scheduler ADDRESS] [--seed S] [--quick]
                      [--negotiation LIST] [--resume] [--out DIR] [--json]
    coopnav-sim compare BEFORE AFTER [--json]
    coopnav-sim sweep --param FIELD=VALUES ... [--experiment E] [--executor ...] --out DIR
    coopnav-sim tune --param FIELD=RANGE ... --trials N [--storage URL] [--executor ...]

Each command group's module adds its own subcommands (sim_harness.cli.team: run,
arena, demo, replay; serve: world, hil, flood; bench: bench, compare; search: sweep,
tune); this one assembles them. User errors (a malformed arena or config file, an impossible
option) are reported as ``error: ...`` naming the file, the field and the
problem, with exit status 2. SIGTERM stops every command as Ctrl-C does, keeping
what it finished (exit status 130).
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import NoReturn

from coopnav.core.model import ConfigError
from coopnav.process import end_now, stop_on_sigterm
from sim_harness.cli import bench, search, serve, team, view
from sim_harness.errors import UserError

# The exit status of a command stopped by SIGINT or SIGTERM (128 + SIGINT, as a shell's).
INTERRUPTED = 130
# What ``pip install 'coopnav[sim]'`` adds to the base install.
SIM_EXTRA = frozenset(
    {"pybullet", "matplotlib", "mcap", "rich", "tomli_w", "foxglove", "mcap_protobuf", "websockets"}
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="coopnav-sim", description="Run robot teams in pybullet.")
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    sub = ap.add_subparsers(dest="command", required=True)
    for group in (team, serve, bench, search, view):
        group.add_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    stop_on_sigterm()
    try:
        return args.func(args)
    except (ConfigError, UserError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # bad numbers in options that reach the models
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; what finished is kept (records, runs.jsonl)", file=sys.stderr)
        return INTERRUPTED
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] not in SIM_EXTRA:
            raise
        print(
            f"error: coopnav-sim needs {exc.name}, which comes with the simulation extra: "
            "pip install 'coopnav[sim]'",
            file=sys.stderr,
        )
        return 2


def console() -> NoReturn:
    """The ``coopnav-sim`` command: ``main``, and when it was interrupted, the process
    ends as soon as ``main`` has kept what it finished (``coopnav.process.end_now``): a
    command told to stop does not then wait on a native library's teardown."""
    code = main()
    if code == INTERRUPTED:
        end_now(code)
    raise SystemExit(code)


if __name__ == "__main__":
    console()
