"""``coopnav-sim bench``: the paper's four experiments (sim_harness.experiments.bench)
and the team under faults (sim_harness.experiments.faults); ``coopnav-sim compare``: two
batches of the same runs (sim_harness.experiments.compare)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from sim_harness.cli.options import (
    executor_options,
    json_option,
    kept_runs,
    print_outputs,
    run_jobs,
    sizes,
)
from sim_harness.errors import UserError
from sim_harness.experiments.formatting import runs_note


def add_commands(sub: Any) -> None:
    bench = sub.add_parser(
        "bench", help="the paper's experiments, and the team under faults (bench faults)"
    )
    bench.add_argument(
        "bench",
        choices=["success", "scalability", "robustness", "convergence", "all", "faults", "traps"],
        help="all: the paper's four; faults: message loss, latency and jitter, sensor "
        "faults and failed robots (docs/reliability.md); traps: dead ends that heading "
        "straight at the light leads into (docs/experiments.md)",
    )
    bench.add_argument(
        "--conditions",
        help="bench faults: only these conditions, comma-separated (e.g. loss-30,sensor-stuck)",
    )
    executor_options(bench)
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
        "Default: configs/paper.toml (the paper's scheme only) and the defaults (bench "
        "traps: also configs/ablation/no_escape.toml between them)",
    )
    bench.add_argument(
        "--neighbour-selection",
        choices=["nearest", "ring"],
        default=None,
        help="override every configuration's negotiation.neighbour_selection",
    )
    bench.add_argument(
        "--sizes",
        help="scalability and convergence: team sizes, comma-separated (default the paper's "
        "3,6,9,12,15 and 3; a team larger than its course was made for gets it scaled)",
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
    json_option(bench, "the summaries")
    bench.set_defaults(func=cmd_bench)

    cmp = sub.add_parser(
        "compare",
        help="two batches of the same runs (runs.jsonl): every run's outcome the same? "
        "and where their time went (exit status 1 if any run differs)",
    )
    cmp.add_argument("before", type=Path, help="a batch's runs.jsonl, or its --out directory")
    cmp.add_argument("after", type=Path, help="the other batch, the same way")
    json_option(cmp, "the comparison")
    cmp.set_defaults(func=cmd_compare)


def cmd_compare(args: argparse.Namespace) -> int:
    """``compare``: run by run, every result field but the times (0: all identical)."""
    import json

    from sim_harness.experiments.compare import compare, report

    cmp = compare(args.before, args.after)
    if args.json:
        print(json.dumps(cmp.to_json()))
    else:
        print(report(cmp, str(args.before), str(args.after)))
    return 0 if cmp.identical else 1


def _run(args: argparse.Namespace, jobs: list) -> tuple[list, dict[str, Any]]:
    """The jobs run (``run_jobs``), and the meta every bench's results carry."""
    kept = kept_runs(args, jobs)
    rows, wall, rerun = run_jobs(args, jobs)
    return rows, {
        "seed": args.seed,
        "quick": args.quick,
        "jobs": args.jobs,
        "executor": args.executor,
        "rerun": rerun,
        "kept": kept,
        "wall_time_s": wall,
    }


def _more(rows: list, meta: dict[str, Any], outputs: str) -> str:
    """The line after a bench's table: its runs, their time, and where its outputs are."""
    note = runs_note(len(rows), meta["wall_time_s"], meta["rerun"], meta["kept"])
    return f"{note}; {outputs}"


def cmd_bench(args: argparse.Namespace) -> int:
    from sim_harness.experiments import bench as bn
    from sim_harness.experiments.bench_report import write_outputs

    if args.bench == "faults":
        return _bench_faults(args)
    if args.bench == "traps":
        return _bench_traps(args)
    if args.conditions is not None:
        raise UserError("--conditions is for `bench faults`")
    if args.repeats is not None and args.repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {args.repeats}")
    benches = list(bn.BENCHES) if args.bench == "all" else [args.bench]
    schemes = list(bn.SCHEMES) if args.negotiation == "all" else args.negotiation.split(",")
    team_sizes = sizes(args.sizes)
    try:
        cols = bn.columns(args.config or None, schemes)
    except bn.BenchError as exc:
        raise UserError(str(exc)) from None
    selection = args.neighbour_selection or ""
    jobs = bn.jobs_of(cols, benches, args.seed, args.quick, selection, args.repeats, team_sizes)
    rows, meta = _run(args, jobs)
    meta = {
        **meta,
        "schemes": schemes,
        "repeats": args.repeats,
        "sizes": list(team_sizes) if team_sizes else None,
        "neighbour_selection": args.neighbour_selection,
    }
    result = write_outputs(args.out, cols, benches, rows, meta)
    figures = result.pop("figures")
    more = _more(
        rows, meta, f"results in {args.out}/results.json, {len(figures)} figures in {args.out}/"
    )
    return print_outputs(args, result, args.out / "summary.md", more)


def _bench_faults(args: argparse.Namespace) -> int:
    """``bench faults``: the team under message loss, latency, sensor faults and failed
    robots (sim_harness.experiments.faults)."""
    from sim_harness.experiments import faults

    for opt in ("negotiation", "config", "neighbour_selection", "sizes", "repeats"):
        default = "paper" if opt == "negotiation" else None
        if getattr(args, opt) != default:
            raise UserError(
                f"--{opt.replace('_', '-')} is not an option of `bench faults` "
                "(it runs the default controller)"
            )
    try:
        conds = faults.select(faults.conditions(args.quick), args.conditions)
    except ValueError as exc:
        raise UserError(f"--conditions: {exc}") from None
    rows, meta = _run(args, faults.plan(conds, args.seed, args.quick))
    meta = {"bench": "faults", **meta, "runs": len(rows)}
    result = faults.write_outputs(args.out, faults.summarise(conds, rows), rows, meta)
    more = _more(rows, meta, f"{args.out}/results.json, {args.out}/faults.png")
    return print_outputs(args, result, args.out / "summary.md", more)


def _bench_traps(args: argparse.Namespace) -> int:
    """``bench traps``: the trap courses for teams of 3 and 6, one column per
    configuration, the fault cases on the last (sim_harness.experiments.traps)."""
    from sim_harness.experiments import bench as bn
    from sim_harness.experiments import traps

    for opt in ("conditions", "sizes", "repeats", "neighbour_selection"):
        if getattr(args, opt) is not None:
            raise UserError(f"--{opt.replace('_', '-')} is not an option of `bench traps`")
    schemes = list(bn.SCHEMES) if args.negotiation == "all" else args.negotiation.split(",")
    try:
        cols = bn.columns(args.config or traps.DEFAULT_CONFIGS, schemes)
    except bn.BenchError as exc:
        raise UserError(str(exc)) from None
    rows, meta = _run(args, traps.plan(cols, args.seed, args.quick))
    meta = {"bench": "traps", **meta, "runs": len(rows)}
    result = traps.write_outputs(args.out, cols, rows, meta)
    more = _more(
        rows, meta, f"{args.out}/results.json, {args.out}/traps.png, {args.out}/traps-6.png"
    )
    return print_outputs(args, result, args.out / "summary.md", more)
