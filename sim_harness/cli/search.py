"""``coopnav-sim sweep`` and ``coopnav-sim tune``: searching the controller's parameters.

    coopnav-sim sweep --param FIELD=V1,V2,... | FIELD=LO:HI:N[:log] [--param ...]
                      [--experiment success|scalability|robustness|convergence]
                      [--config FILE] [--quick] [--seed S] [--repeats R] [--sizes LIST]
                      [--metric NAME ...] [--objective score|max:METRIC|min:METRIC]
                      [--executor local|dask] [--scheduler ADDRESS] [--jobs N]
                      [--resume] [--out DIR] [--json]
    coopnav-sim tune  --param FIELD=LO:HI[:log] | FIELD=V1,V2,... [--param ...] --trials N
                      [--parallel-trials K] [--storage URL] [--study NAME] (and the rest
                      as sweep's but --metric and --resume: a study always resumes)

Every ``--param`` is checked against the configuration model before anything runs;
a bad one is an ``error:`` line naming it, exit status 2 (the CLI's UserError).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sim_harness.cli.options import (
    counting_bar,
    executor_errors,
    executor_options,
    json_option,
    kept_runs,
    print_outputs,
    run_jobs,
    runner,
    sizes,
)
from sim_harness.errors import UserError
from sim_harness.experiments.formatting import fmt


def add_commands(sub: Any) -> None:
    """Add ``sweep`` and ``tune`` to the ``coopnav-sim`` subcommands."""
    sw = sub.add_parser(
        "sweep",
        help="a grid over configuration fields, each setting run as an experiment; a table, "
        "a plot and the best setting as a config file",
    )
    _search_options(sw, grid=True)
    sw.add_argument(
        "--metric",
        action="append",
        help="a summary metric to tabulate and plot (again for more; default: the "
        "experiment's main ones)",
    )
    sw.add_argument(
        "--resume", action="store_true", help="keep the runs already in --out and do only the rest"
    )
    sw.set_defaults(func=cmd_sweep)
    tu = sub.add_parser(
        "tune",
        help="search configuration fields with Optuna; the study is stored and resumable",
    )
    _search_options(tu, grid=False)
    tu.add_argument(
        "--trials", type=int, required=True, help="finished trials the study should have"
    )
    tu.add_argument(
        "--parallel-trials",
        type=int,
        default=1,
        help="trials asked at once, their runs spread over the executor together",
    )
    tu.add_argument(
        "--storage",
        help="Optuna RDB storage URL (default: sqlite:///OUT/study.db)",
    )
    tu.add_argument("--study", help="the study's name (default: coopnav-EXPERIMENT)")
    tu.set_defaults(func=cmd_tune)


def _search_options(p: argparse.ArgumentParser, grid: bool) -> None:
    syntax = (
        "FIELD=V1,V2,... or FIELD=LO:HI:N[:log] (N points)"
        if grid
        else "FIELD=LO:HI[:log] (a range) or FIELD=V1,V2,... (choices)"
    )
    p.add_argument(
        "--param",
        action="append",
        required=True,
        metavar="FIELD=VALUES",
        help=f"a configuration field (e.g. negotiation.beta) and its values: {syntax}; "
        "again for more fields",
    )
    p.add_argument(
        "--experiment",
        default="success",
        choices=["success", "scalability", "robustness", "convergence"],
        help="the bench each setting runs (default success)",
    )
    p.add_argument("--config", type=Path, help="the base configuration (default: the defaults)")
    p.add_argument("--quick", action="store_true", help="the experiment's small version")
    p.add_argument("--seed", type=int, default=1, help="chooses arenas and noise")
    p.add_argument("--repeats", type=int, help="runs per course (default: the experiment's)")
    p.add_argument("--sizes", help="scalability: team sizes, comma-separated")
    p.add_argument(
        "--objective",
        default="score",
        help="what the best setting maximises: score (runs that reached the goal, less the "
        "penalties for collisions), max:METRIC or min:METRIC",
    )
    p.add_argument(
        "--penalty-major", type=float, default=1.0, help="score: off a run with a major collision"
    )
    p.add_argument(
        "--penalty-minor",
        type=float,
        default=0.25,
        help="score: off a run with only minor collisions",
    )
    executor_options(p)
    p.add_argument("--out", type=Path, default=Path("out/sweep" if grid else "out/tune"))
    json_option(p)


def _experiment(args: argparse.Namespace) -> Any:  # (Experiment, base config, Objective)
    from coopnav.config_files import load_config
    from sim_harness.experiments.params import ParamError
    from sim_harness.experiments.sweep import Experiment, Objective

    if args.repeats is not None and args.repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {args.repeats}")
    config = ""
    if args.config is not None:
        load_config(args.config)  # a bad file is named now, not in every worker
        config = str(args.config.resolve())
    try:
        exp = Experiment(
            args.experiment, args.seed, args.quick, config, args.repeats, sizes(args.sizes)
        )
        objective = Objective(args.objective, args.penalty_major, args.penalty_minor)
        objective.check(exp.bench)
    except ParamError as exc:
        raise UserError(str(exc)) from None
    return exp, exp.base(), objective


def cmd_sweep(args: argparse.Namespace) -> int:
    from sim_harness.experiments import params as pm
    from sim_harness.experiments import sweep as sw

    exp, base, objective = _experiment(args)
    try:
        params = [pm.parse_grid_param(spec, base) for spec in args.param]
        points = pm.grid(params, base)
    except pm.ParamError as exc:
        raise UserError(str(exc)) from None
    metrics = args.metric or list(sw.DEFAULT_METRICS[exp.bench])
    bad = [m for m in metrics if m not in sw.METRICS[exp.bench]]
    if bad:
        raise UserError(
            f"--metric {bad[0]!r}: not a metric of {exp.bench}; choose from "
            f"{', '.join(sw.METRICS[exp.bench])}"
        )
    jobs = [j for pt in points for j in exp.jobs(pt)]
    kept = kept_runs(args, jobs)
    rows, wall, rerun = run_jobs(args, jobs)
    meta = {"kept": kept, "wall_time_s": wall, "executor": args.executor, "jobs": args.jobs}
    summary = sw.write_outputs(
        args.out, exp, base, objective, params, points, rows, metrics, {**meta, "rerun": rerun}
    )
    out = args.out
    return print_outputs(
        args,
        summary,
        out / "sweep.md",
        f"table {out}/sweep.md, plot {out}/sweep.png, results {out}/sweep.json",
    )


def cmd_tune(args: argparse.Namespace) -> int:
    from sim_harness.experiments import tune as tn
    from sim_harness.experiments import tune_report
    from sim_harness.experiments.params import ParamError
    from sim_harness.experiments.runs import execute

    try:
        import optuna  # noqa: F401
    except ImportError:
        raise UserError("coopnav-sim tune needs Optuna: pip install 'coopnav[tune]'") from None
    exp, base, objective = _experiment(args)
    try:
        space = [tn.parse_space_param(spec, base) for spec in args.param]
        paths = [p.path for p in space]
        if len(set(paths)) != len(paths):
            dup = next(p for p in paths if paths.count(p) > 1)
            raise ParamError(f"--param {dup} given twice")
        tn.check_budget(args.trials, args.parallel_trials)
    except ParamError as exc:
        raise UserError(str(exc)) from None
    for note in tn.space_warnings(space, base):
        print(f"warning: {note}", file=sys.stderr)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    url = tn.storage_url(out, args.storage)
    name = args.study or f"coopnav-{exp.bench}"
    identity = {
        "experiment": exp.bench,
        "quick": exp.quick,
        "seed": exp.seed,
        "repeats": exp.repeats,
        "sizes": list(exp.sizes) if exp.sizes else None,
        "base": base.model_dump(mode="json"),
        "space": [p.as_text() for p in space],
        "objective": [objective.spec, objective.penalty_major, objective.penalty_minor],
    }
    try:
        study = tn.open_study(url, name, exp.seed, identity)
    except ParamError as exc:
        raise UserError(str(exc)) from None
    had = len(tn.complete_trials(study))
    args.resume = True  # every trial's runs are kept: an asked-again trial reruns none
    batch_runner = runner(args, exp.jobs({}) if had < args.trials else [])
    progress = _trial_progress(args, args.trials, had)
    with batch_runner, progress as (bar, task):

        def run_batch(jobs: list) -> list:
            with executor_errors():
                return execute(jobs, out, args.jobs, True, runner=batch_runner)

        def on_trial(t: Any) -> None:
            v = objective.shown(t.value) if t.value is not None else None
            bar.update(
                task,
                advance=1 if t.value is not None else 0,
                last=f"trial {t.number}: {fmt(v, digits=3)}",
            )

        try:
            tn.tune(
                study, space, exp, objective, args.trials, args.parallel_trials, run_batch, on_trial
            )
        except ParamError as exc:
            raise UserError(str(exc)) from None
    result = tune_report.write_outputs(out, study, space, exp, base, objective, url, name, had)
    return print_outputs(
        args,
        result,
        out / "tune.md",
        f"table {out}/tune.md, plot {out}/tune.png, best config {out}/best.toml",
    )


@contextlib.contextmanager
def _trial_progress(args: argparse.Namespace, total: int, done: int) -> Iterator[Any]:
    bar = counting_bar(args, "tune")
    with bar:
        yield bar, bar.add_task("tune", total=total, completed=min(done, total), last="")
