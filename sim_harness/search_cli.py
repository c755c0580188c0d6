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
import json
import sys
from pathlib import Path
from typing import Any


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
    from sim_harness.cli import add_executor_options

    add_executor_options(p)
    p.add_argument("--out", type=Path, default=Path("out/sweep" if grid else "out/tune"))
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")


def _experiment(args: argparse.Namespace) -> Any:  # (Experiment, base config, Objective)
    from coopnav.core.config import load_config
    from sim_harness.errors import UserError
    from sim_harness.sweep import Experiment, Objective, ParamError

    if args.repeats is not None and args.repeats < 1:
        raise UserError(f"--repeats must be at least 1, got {args.repeats}")
    sizes = None
    if args.sizes is not None:
        from sim_harness.cli import _sizes

        sizes = _sizes(args.sizes)
    config = ""
    if args.config is not None:
        load_config(args.config)  # a bad file is named now, not in every worker
        config = str(args.config.resolve())
    try:
        exp = Experiment(args.experiment, args.seed, args.quick, config, args.repeats, sizes)
        objective = Objective(args.objective, args.penalty_major, args.penalty_minor)
        objective.check(exp.bench)
    except ParamError as exc:
        raise UserError(str(exc)) from None
    return exp, exp.base(), objective


def cmd_sweep(args: argparse.Namespace) -> int:
    from sim_harness import sweep as sw
    from sim_harness.bench import load_done, rerun_note
    from sim_harness.cli import _run_jobs
    from sim_harness.errors import UserError

    exp, base, objective = _experiment(args)
    try:
        params = [sw.parse_grid_param(spec, base) for spec in args.param]
        points = sw.grid(params, base)
    except sw.ParamError as exc:
        raise UserError(str(exc)) from None
    metrics = args.metric or list(sw.DEFAULT_METRICS[exp.bench])
    bad = [m for m in metrics if m not in sw.METRICS[exp.bench]]
    if bad:
        raise UserError(
            f"--metric {bad[0]!r}: not a metric of {exp.bench}; choose from "
            f"{', '.join(sw.METRICS[exp.bench])}"
        )
    jobs = [j for pt in points for j in exp.jobs(pt)]
    kept = (
        len(set(load_done(args.out / "runs.jsonl")) & {j.key for j in jobs}) if args.resume else 0
    )
    rows, wall, rerun = _run_jobs(args, jobs)
    results = sw.evaluate(exp, objective, points, rows)
    best = sw.best_of(results)
    out: Path = args.out
    paths = [p.path for p in params]
    per = len(jobs) // len(points)
    what = (
        f"{exp.bench}{' (quick)' if exp.quick else ''}, seed {exp.seed}, "
        f"{per} run{'s' if per != 1 else ''} per setting, base "
        f"{Path(exp.config).name if exp.config else 'the defaults'}"
    )
    text = [
        f"# Sweep of {' x '.join(paths)}",
        "",
        f"{what}; objective {objective.spec}"
        + (
            f" (penalties: major {objective.penalty_major:g}, minor {objective.penalty_minor:g})"
            if objective.spec == "score"
            else ""
        )
        + f". {len(rows)} runs"
        + (f" ({kept} kept from an earlier command)" if kept else "")
        + f"; {len(rows) - kept} in {wall:.0f} s ({args.executor} executor)"
        + f"{rerun_note(rerun)}.",
        "",
        sw.table(paths, results, objective, metrics, best),
    ]
    if best is not None:
        cfg = sw.with_overrides(base, best["overrides"], source=sw.label(best["overrides"]))
        sw.write_config(
            cfg,
            out / "best.toml",
            [
                f"The best setting of a sweep of {' x '.join(paths)}: "
                f"{sw.label(best['overrides'])}",
                f"{what}; objective {objective.spec} = "
                f"{sw.fmt(objective.shown(best['objective']), digits=3)}",
                "coopnav-sim run --config best.toml ... (or bench, agents)",
            ],
        )
        text.append(f"Best: {sw.label(best['overrides'])}, written to {out / 'best.toml'}.\n")
    else:
        text.append("No setting has a defined objective: no best config written.\n")
    (out / "sweep.md").write_text("\n".join(text))
    sw.plot(params, results, objective, metrics, out / "sweep.png", f"sweep: {what}")
    summary = {
        "params": {p.path: list(p.values) for p in params},
        "experiment": exp.bench,
        "objective": objective.spec,
        "metrics": metrics,
        "results": results,
        "best": best,
        "meta": {
            "seed": exp.seed,
            "quick": exp.quick,
            "runs": len(rows),
            "kept": kept,
            "wall_time_s": wall,
            "executor": args.executor,
            "jobs": args.jobs,
            "rerun": rerun,
        },
    }
    (out / "sweep.json").write_text(json.dumps(summary, indent=1) + "\n")
    return _print(args, summary, out / "sweep.md", f"results {out}/sweep.json")


def _print(args: argparse.Namespace, result: dict[str, Any], table: Path, more: str) -> int:
    """The JSON line (--json), or the table and where the outputs are."""
    if args.json:
        print(json.dumps(result))
    else:
        print(table.read_text())
        plot = table.with_suffix(".png")
        print(f"table {table}, plot {plot}, {more}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from sim_harness import sweep as sw
    from sim_harness import tune as tn
    from sim_harness.bench import execute
    from sim_harness.cli import _executor_errors, _runner
    from sim_harness.errors import UserError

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
            raise sw.ParamError(f"--param {dup} given twice")
        if not 1 <= args.trials <= tn.MAX_TRIALS:
            raise sw.ParamError(
                f"--trials must be between 1 and {tn.MAX_TRIALS}, got {args.trials}"
            )
        if args.parallel_trials < 1:
            raise sw.ParamError(f"--parallel-trials must be at least 1, got {args.parallel_trials}")
    except sw.ParamError as exc:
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
    except sw.ParamError as exc:
        raise UserError(str(exc)) from None
    had = len(tn.complete_trials(study))
    args.resume = True  # every trial's runs are kept: an asked-again trial reruns none
    runner = _runner(args, exp.jobs({}) if had < args.trials else [])
    progress = _trial_progress(args, args.trials, had)
    with runner, progress as (bar, task):

        def run_batch(jobs: list) -> list:
            with _executor_errors():
                return execute(jobs, out, args.jobs, True, runner=runner)

        def on_trial(t: Any) -> None:
            v = objective.shown(t.value) if t.value is not None else None
            bar.update(
                task,
                advance=1 if t.value is not None else 0,
                last=f"trial {t.number}: {sw.fmt(v, digits=3)}",
            )

        try:
            tn.tune(
                study, space, exp, objective, args.trials, args.parallel_trials, run_batch, on_trial
            )
        except sw.ParamError as exc:
            raise UserError(str(exc)) from None
    return _tune_report(args, study, space, exp, objective, base, url, name, had)


def _trial_progress(args: argparse.Namespace, total: int, done: int) -> Any:
    import contextlib

    from sim_harness.cli import counting_bar

    bar = counting_bar(args, "tune")

    @contextlib.contextmanager
    def cm():
        with bar:
            yield bar, bar.add_task("tune", total=total, completed=min(done, total), last="")

    return cm()


def _tune_report(
    args: argparse.Namespace,
    study: Any,
    space: list,
    exp: Any,
    objective: Any,
    base: Any,
    url: str,
    name: str,
    had: int,
) -> int:
    from sim_harness import sweep as sw
    from sim_harness import tune as tn

    out: Path = args.out
    done = tn.complete_trials(study)
    best = study.best_trial
    cfg = sw.with_overrides(base, best.params, source=sw.label(best.params))
    what = (
        f"{exp.bench}{' (quick)' if exp.quick else ''}, seed {exp.seed}, base "
        f"{Path(exp.config).name if exp.config else 'the defaults'}"
    )
    sw.write_config(
        cfg,
        out / "best.toml",
        [
            f"The best trial ({best.number}) of Optuna study {name!r} ({url}): "
            f"{sw.label(best.params)}",
            f"{what}; objective {objective.spec} = "
            f"{sw.fmt(objective.shown(best.value), digits=3)} over "
            f"{best.user_attrs.get('runs')} runs",
        ],
    )
    paths = [p.path for p in space]
    head = ["trial", *paths, "runs", f"objective ({objective.spec})", "best"]
    lines = [
        f"# Tuning {', '.join(p.as_text() for p in space)}",
        "",
        f"{what}; Optuna study {name!r} in {url}: {len(done)} finished trials "
        f"({len(done) - had} in this command).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    for t in sorted(done, key=lambda t: -t.value):
        cells = [str(t.number), *(sw.cell(t.params[p]) for p in paths)]
        cells += [str(t.user_attrs.get("runs", "")), sw.fmt(objective.shown(t.value), digits=3)]
        cells.append("★" if t.number == best.number else "")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Best: trial {best.number}, {sw.label(best.params)}, written to {out / 'best.toml'}.",
        "",
    ]
    (out / "tune.md").write_text("\n".join(lines))
    _plot_history(done, objective, out / "tune.png", f"tune: {what}")
    result = {
        "study": name,
        "storage": url,
        "trials": len(done),
        "new_trials": len(done) - had,
        "best": {
            "trial": best.number,
            "params": best.params,
            "objective": objective.shown(best.value),
            "summary": best.user_attrs.get("summary"),
        },
    }
    return _print(args, result, out / "tune.md", f"best config {out}/best.toml")


def _plot_history(trials: list, objective: Any, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = sorted(trials, key=lambda t: t.number)
    xs = [t.number for t in trials]
    ys = [objective.shown(t.value) for t in trials]
    best, run = [], None
    for t in trials:
        run = t.value if run is None else max(run, t.value)
        best.append(objective.shown(run))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(xs, ys, "o", label="trial")
    ax.step(xs, best, where="post", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"objective ({objective.name})")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
