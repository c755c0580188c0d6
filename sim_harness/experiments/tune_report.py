"""A tuning study's outputs (``coopnav-sim tune``): the table of its trials, the
objective's history and the best trial's setting as a ready configuration file."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coopnav.core.config import ControllerConfig
from coopnav.core.overrides import with_overrides
from sim_harness.experiments.formatting import fmt
from sim_harness.experiments.params import cell, label
from sim_harness.experiments.sweep import Experiment, Objective, describe, write_config
from sim_harness.experiments.tune import SpaceParam, complete_trials


def write_outputs(
    out: Path,
    study: Any,
    space: Sequence[SpaceParam],
    exp: Experiment,
    base: ControllerConfig,
    objective: Objective,
    url: str,
    name: str,
    had: int,
) -> dict[str, Any]:
    """A study's outputs in ``out``: tune.md (every finished trial, best first), tune.png
    (the objective by trial) and best.toml (the best trial's setting as a configuration);
    returns the result's summary. ``base``: the configuration the trials override;
    ``had``: the finished trials before this command."""
    done = complete_trials(study)
    best = study.best_trial
    cfg = with_overrides(base, best.params, source=label(best.params))
    what = describe(exp)
    write_config(
        cfg,
        out / "best.toml",
        [
            f"The best trial ({best.number}) of Optuna study {name!r} ({url}): "
            f"{label(best.params)}",
            f"{what}; objective {objective.spec} = "
            f"{fmt(objective.shown(best.value), digits=3)} over "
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
        cells = [str(t.number), *(cell(t.params[p]) for p in paths)]
        cells += [str(t.user_attrs.get("runs", "")), fmt(objective.shown(t.value), digits=3)]
        cells.append("★" if t.number == best.number else "")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Best: trial {best.number}, {label(best.params)}, written to {out / 'best.toml'}.",
        "",
    ]
    (out / "tune.md").write_text("\n".join(lines))
    _plot_history(done, objective, out / "tune.png", f"tune: {what}")
    return {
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
