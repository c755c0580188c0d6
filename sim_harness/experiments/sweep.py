"""Parameter sweeps (``coopnav-sim sweep``) and what they share with tuning
(``coopnav-sim tune``, sim_harness.experiments.tune): the runs of one setting of
the parameters (an experiment's bench, its configuration overridden), the
objective, the outputs. The ``--param`` syntax is sim_harness.experiments.params.

A sweep is a grid: every combination of the parameters' values, each run as the
chosen experiment's bench. All the grid's runs go to the executor at once, are
kept in ``runs.jsonl`` as they finish (``--resume`` skips those already there),
and are summarised per setting: a Markdown table, a heat map (two parameters) or
line plots (one; for more, each parameter's mean over the others), and the best
setting written as a ready configuration file.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav.config_files import load_config
from coopnav.core.config import ControllerConfig
from coopnav.core.overrides import with_overrides
from sim_harness.episode.metrics import mean_or_none
from sim_harness.experiments.bench import BENCHES, plan, summarise
from sim_harness.experiments.formatting import fmt, rerun_note
from sim_harness.experiments.jobs import Job
from sim_harness.experiments.params import GridParam, ParamError, label, show

# The metrics of each experiment's summary a sweep can show or optimise.
METRICS: dict[str, tuple[str, ...]] = {
    "success": (
        "collision_free_rate",
        "minor_or_better_rate",
        "minor_only_rate",
        "failed_rate",
        "reached_rate",
        "completion_time_mean_s",
        "collisions_major",
        "collisions_minor",
    ),
    "scalability": ("completed_rate", "collisions_major", "collisions_minor"),
    "robustness": (
        "completed_rate",
        "max_failed_survived",
        "collisions_major",
        "collisions_minor",
    ),
    "convergence": (
        "cooperation",
        "convergence_error_deg",
        "convergence_error_max_deg",
        "cooperation_whole_run",
        "completed_rate",
        "collisions_major",
    ),
}
# What the table and the figure show by default, besides the objective.
DEFAULT_METRICS: dict[str, tuple[str, ...]] = {
    "success": ("collision_free_rate", "minor_or_better_rate", "completion_time_mean_s"),
    "scalability": ("completed_rate", "collisions_major"),
    "robustness": ("completed_rate", "collisions_major"),
    "convergence": ("cooperation", "convergence_error_deg"),
}
RATES = {m for ms in METRICS.values() for m in ms if m.endswith("_rate") or m == "cooperation"}


@dataclass(frozen=True)
class Experiment:
    """What each setting runs: one bench of the paper's protocol on a base configuration."""

    bench: str = "success"
    seed: int = 1
    quick: bool = False
    config: str = ""  # the base configuration file ("" = the defaults)
    repeats: int | None = None
    sizes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.bench not in BENCHES:
            raise ParamError(f"--experiment {self.bench!r}: choose from {', '.join(BENCHES)}")

    def base(self) -> ControllerConfig:
        """The base configuration: its file is read once, not for every setting."""
        return self._base

    @functools.cached_property
    def _base(self) -> ControllerConfig:
        return load_config(self.config) if self.config else ControllerConfig()

    def jobs(self, point: Mapping[str, Any]) -> list[Job]:
        """The bench's runs with the configuration overridden by ``point``."""
        cfg = with_overrides(self.base(), point, source=label(point))
        overrides = json.dumps(dict(point), sort_keys=True) if point else ""
        return [
            dataclasses.replace(j, overrides=overrides)
            for j in plan(
                self.bench,
                cfg.negotiation.scheme,
                self.seed,
                self.quick,
                self.config,
                repeats=self.repeats,
                sizes=self.sizes,
            )
        ]


# -- the objective ------------------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """What the best setting maximises. ``score``: per run, 1 if the team reached the
    goal, less ``penalty_major`` if it collided hard (a major collision) or else less
    ``penalty_minor`` if it only grazed (minor collisions), averaged over the runs; or
    ``max:METRIC`` / ``min:METRIC``, one of the experiment's summary metrics."""

    spec: str = "score"
    penalty_major: float = 1.0
    penalty_minor: float = 0.25

    def check(self, bench: str) -> None:
        if not (math.isfinite(self.penalty_major) and self.penalty_major >= 0):
            raise ParamError(f"--penalty-major must be >= 0, got {self.penalty_major}")
        if not (math.isfinite(self.penalty_minor) and self.penalty_minor >= 0):
            raise ParamError(f"--penalty-minor must be >= 0, got {self.penalty_minor}")
        if self.spec == "score":
            return
        sense, _, metric = self.spec.partition(":")
        if sense not in ("max", "min") or metric not in METRICS[bench]:
            raise ParamError(
                f"--objective {self.spec!r}: give 'score', or max:METRIC or min:METRIC with "
                f"a metric of {bench}: {', '.join(METRICS[bench])}"
            )

    @property
    def name(self) -> str:
        return self.spec.partition(":")[2] if ":" in self.spec else "score"

    def value(self, bench: str, rows: Sequence[dict[str, Any]]) -> float | None:
        """The objective to maximise (a minimised metric with its sign turned), or None
        when the metric is undefined (e.g. no run reached the goal to time)."""
        if self.spec == "score":
            return score(rows, self.penalty_major, self.penalty_minor)
        sense, _, metric = self.spec.partition(":")
        v = summarise(bench, list(rows)).get(metric)
        if v is None:
            return None
        return float(v) if sense == "max" else -float(v)

    def shown(self, value: float | None) -> float | None:
        """The objective as the metric reads (the sign of a minimised one turned back)."""
        if value is None or not self.spec.startswith("min:"):
            return value
        return -value


def score(rows: Sequence[dict[str, Any]], penalty_major: float, penalty_minor: float) -> float:
    total = 0.0
    for r in rows:
        res = r["result"]
        total += 1.0 if res["reached"] else 0.0
        if res["collisions"]["major"] > 0:
            total -= penalty_major
        elif res["collisions"]["minor"] > 0:
            total -= penalty_minor
    return total / len(rows) if rows else float("nan")


# -- outputs ------------------------------------------------------------------------------


def evaluate(
    experiment: Experiment,
    objective: Objective,
    points: Sequence[Mapping[str, Any]],
    rows: Sequence[dict[str, Any]],
) -> list[dict[str, Any]]:
    """Per setting: its overrides, runs, objective, summary and the mean completion time
    of its runs that reached the goal (rows matched by key)."""
    by_key = {r["key"]: r for r in rows}
    out = []
    for pt in points:
        mine = [by_key[j.key] for j in experiment.jobs(pt)]
        out.append(
            {
                "overrides": dict(pt),
                "runs": len(mine),
                "objective": objective.value(experiment.bench, mine),
                "completion_time_mean_s": mean_or_none(
                    r["result"]["completion_time_s"] for r in mine if r["result"]["reached"]
                ),
                "summary": summarise(experiment.bench, mine),
            }
        )
    return out


def best_of(results: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The setting with the highest objective; on a tie (a score that saturates: every
    run arrived without collision) the one whose runs arrived soonest on average, then
    the first in grid order."""
    scored = [r for r in results if r["objective"] is not None and not math.isnan(r["objective"])]
    if not scored:
        return None
    top = max(r["objective"] for r in scored)
    tied = [r for r in scored if r["objective"] >= top - 1e-12]
    return min(
        tied,
        key=lambda r: (
            math.inf if r.get("completion_time_mean_s") is None else r["completion_time_mean_s"]
        ),
    )


def write_config(config: ControllerConfig, path: Path, header: Sequence[str] = ()) -> None:
    """A configuration as a TOML file that ``--config`` reads back as the same
    configuration (unset optional fields are left out: TOML has no null)."""
    import tomli_w

    text = tomli_w.dumps(config.model_dump(mode="json", exclude_none=True))
    lines = [f"# {h}" for h in header]
    path.write_text("\n".join([*lines, text]) if lines else text)
    if load_config(path) != config:  # the file must say exactly this configuration
        raise RuntimeError(f"{path}: the written configuration does not read back the same")


def table(
    params: Sequence[str],
    results: Sequence[dict[str, Any]],
    objective: Objective,
    metrics: Sequence[str],
    best: dict[str, Any] | None,
) -> str:
    """One Markdown row per setting: the parameters, runs, objective, metrics."""
    obj = f"objective ({objective.spec})"
    head = [*params, "runs", obj, *metrics, "best"]
    out = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in results:
        cells = [show(r["overrides"][p]) for p in params]
        cells += [str(r["runs"]), fmt(objective.shown(r["objective"]), digits=3)]
        cells += [fmt(r["summary"].get(m), pct=m in RATES) for m in metrics]
        cells.append("★" if r is best else "")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def plot(
    params: Sequence[GridParam],
    results: Sequence[dict[str, Any]],
    objective: Objective,
    metrics: Sequence[str],
    path: Path,
    title: str,
) -> None:
    """A heat map per metric (two parameters) or line plots (one; for more, each
    parameter's mean over the others' values)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [f"objective ({objective.name})", *metrics]

    def value(r: dict[str, Any], k: int) -> float:
        v = objective.shown(r["objective"]) if k == 0 else r["summary"].get(names[k])
        return float("nan") if v is None else float(v)

    if len(params) == 2:
        a, b = params
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.8), squeeze=False)
        for k, ax in enumerate(axes[0]):
            z = np.full((len(b.values), len(a.values)), np.nan)
            for r in results:
                i = a.values.index(r["overrides"][a.path])
                j = b.values.index(r["overrides"][b.path])
                z[j, i] = value(r, k)
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(a.values)), [show(v) for v in a.values], rotation=45)
            ax.set_yticks(range(len(b.values)), [show(v) for v in b.values])
            ax.set_xlabel(a.path)
            ax.set_ylabel(b.path)
            ax.set_title(names[k], fontsize=9)
            for (j, i), v in np.ndenumerate(z):
                if not np.isnan(v):
                    shade = "k" if im.norm(v) > 0.6 else "w"  # readable on the cell's colour
                    ax.text(i, j, f"{v:.2g}", ha="center", va="center", color=shade, fontsize=7)
            fig.colorbar(im, ax=ax, shrink=0.8)
    else:
        fig, axes = plt.subplots(
            len(names),
            len(params),
            figsize=(max(6.0, 4.2 * len(params)), 2.4 * len(names)),
            squeeze=False,
            sharex="col",
        )
        for c, p in enumerate(params):
            for k in range(len(names)):
                ys = []
                for v in p.values:
                    vals = [value(r, k) for r in results if r["overrides"][p.path] == v]
                    vals = [x for x in vals if not math.isnan(x)]
                    ys.append(sum(vals) / len(vals) if vals else float("nan"))
                ax = axes[k][c]
                numeric = all(isinstance(v, int | float) for v in p.values)
                xs = list(p.values) if numeric else list(range(len(p.values)))
                ax.plot(xs, ys, "o-")
                if not numeric:
                    ax.set_xticks(xs, [show(v) for v in p.values])
                ax.set_ylabel(names[k], fontsize=8)
                ax.grid(alpha=0.3)
            axes[-1][c].set_xlabel(p.path + (" (mean over the others)" if len(params) > 1 else ""))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def describe(exp: Experiment, runs_per_setting: int | None = None) -> str:
    """What each setting ran, in words (the outputs' headers and titles)."""
    per = (
        f"{runs_per_setting} run{'s' if runs_per_setting != 1 else ''} per setting, "
        if runs_per_setting is not None
        else ""
    )
    return (
        f"{exp.bench}{' (quick)' if exp.quick else ''}, seed {exp.seed}, {per}base "
        f"{Path(exp.config).name if exp.config else 'the defaults'}"
    )


def write_outputs(
    out: Path,
    exp: Experiment,
    base: ControllerConfig,
    objective: Objective,
    params: Sequence[GridParam],
    points: Sequence[Mapping[str, Any]],
    rows: Sequence[dict[str, Any]],
    metrics: Sequence[str],
    meta: dict[str, Any],
) -> dict[str, Any]:
    """A sweep's outputs in ``out``: sweep.md (the table), sweep.png, best.toml (the best
    setting as a configuration, when one has a defined objective) and sweep.json, whose
    contents this returns. ``base``: the configuration the settings override (the
    experiment's, read once by the caller). ``meta``: the run's facts (``kept``,
    ``wall_time_s``, ``executor``, ``rerun`` are shown in the table's header)."""
    results = evaluate(exp, objective, points, rows)
    best = best_of(results)
    paths = [p.path for p in params]
    what = describe(exp, len(rows) // max(1, len(points)))
    kept = meta.get("kept", 0)
    penalties = (
        f" (penalties: major {objective.penalty_major:g}, minor {objective.penalty_minor:g})"
        if objective.spec == "score"
        else ""
    )
    text = [
        f"# Sweep of {' x '.join(paths)}",
        "",
        f"{what}; objective {objective.spec}{penalties}. {len(rows)} runs"
        + (f" ({kept} kept from an earlier command)" if kept else "")
        + f"; {len(rows) - kept} in {meta['wall_time_s']:.0f} s ({meta['executor']} executor)"
        + f"{rerun_note(meta.get('rerun', 0))}.",
        "",
        table(paths, results, objective, metrics, best),
    ]
    if best is not None:
        cfg = with_overrides(base, best["overrides"], source=label(best["overrides"]))
        write_config(
            cfg,
            out / "best.toml",
            [
                f"The best setting of a sweep of {' x '.join(paths)}: {label(best['overrides'])}",
                f"{what}; objective {objective.spec} = "
                f"{fmt(objective.shown(best['objective']), digits=3)}",
                "coopnav-sim run --config best.toml ... (or bench, agents)",
            ],
        )
        text.append(f"Best: {label(best['overrides'])}, written to {out / 'best.toml'}.\n")
    else:
        text.append("No setting has a defined objective: no best config written.\n")
    (out / "sweep.md").write_text("\n".join(text))
    plot(params, results, objective, metrics, out / "sweep.png", f"sweep: {what}")
    summary = {
        "params": {p.path: list(p.values) for p in params},
        "experiment": exp.bench,
        "objective": objective.spec,
        "metrics": list(metrics),
        "results": results,
        "best": best,
        "meta": {"seed": exp.seed, "quick": exp.quick, "runs": len(rows), **meta},
    }
    (out / "sweep.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
