"""Bench outputs: results.json, summary.md (beside the paper's numbers), Fig. 13-18 analogues."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim_harness.experiments.bench import PAPER, Column, summaries_of
from sim_harness.experiments.formatting import fmt, rerun_note

# The summary table's rows: (label, bench, summary metric, shown as a percentage).
ROWS = (
    ("success: runs without collision", "success", "collision_free_rate", True),
    ("success: runs without major collision", "success", "minor_or_better_rate", True),
    ("success: failed runs (not reached or major collision)", "success", "failed_rate", True),
    ("success: mean completion time (s)", "success", "completion_time_mean_s", False),
    ("scalability: teams completed", "scalability", "completed_rate", True),
    ("scalability: major collisions", "scalability", "collisions_major", False),
    ("scalability: minor collisions", "scalability", "collisions_minor", False),
    ("robustness: completed with 0-3 failed", "robustness", "completed_rate", True),
    (
        "robustness: most failed robots survived (all runs reached)",
        "robustness",
        "max_failed_survived",
        False,
    ),
    ("robustness: major collisions", "robustness", "collisions_major", False),
    ("convergence: degree of cooperation while avoiding", "convergence", "cooperation", True),
    (
        "convergence: convergence error while avoiding (deg)",
        "convergence",
        "convergence_error_deg",
        False,
    ),
)


def markdown(
    summaries: dict[str, dict[str, Any]], wall_s: float, rerun: int = 0, kept: int = 0
) -> str:
    """summary.md: each figure of the paper beside each column's, then the per-team-size
    and per-failures tables of each column."""
    columns = list(summaries)
    out = [
        "| figure | paper (published) | " + " | ".join(columns) + " |",
        "| --- | --- | " + " | ".join("---" for _ in columns) + " |",
    ]
    for label, bench, key, pct in ROWS:
        if not any(bench in summaries[c] for c in columns):
            continue
        vals = [fmt(summaries[c].get(bench, {}).get(key), pct=pct) for c in columns]
        paper = fmt(PAPER.get(bench, {}).get(key), pct=pct)
        out.append(f"| {label} | {paper} | " + " | ".join(vals) + " |")
    out.append("")
    for c in columns:
        out += _by_team_size(c, summaries[c].get("scalability", {}).get("by_team_size"))
        out += _convergence_by_team_size(c, summaries[c].get("convergence", {}).get("by_team_size"))
        out += _by_failed(c, summaries[c].get("robustness", {}).get("by_failed"))
    kept_note = f" ({kept} runs kept from an earlier command)" if kept else ""
    out.append(f"Wall time of this bench: {wall_s:.0f} s{rerun_note(rerun)}{kept_note}.")
    return "\n".join(out) + "\n"


def _table(title: str, head: list[str], rows: list[list[str]]) -> list[str]:
    """A titled markdown table (none without rows), followed by an empty line."""
    if not rows:
        return []
    lines = [title, "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    return [*lines, *("| " + " | ".join(r) + " |" for r in rows), ""]


def _by_team_size(column: str, groups: dict[Any, dict[str, Any]] | None) -> list[str]:
    head = ["robots", "completed", "completion time (s)", "heading error (deg)"]
    head += ["convergence error (deg)", "collisions major/minor"]
    rows = [
        [
            str(n),
            fmt(g["completed_rate"], True),
            f"{fmt(g['completion_time_mean_s'])} ± {fmt(g['completion_time_std_s'])}",
            f"{fmt(g['heading_error_mean_deg'])} ± {fmt(g['heading_error_std_deg'])}",
            fmt(g["convergence_error_mean_deg"], digits=2),
            f"{g['collisions_major']}/{g['collisions_minor']}",
        ]
        for n, g in (groups or {}).items()
    ]
    return _table(f"Scalability ({column}): by team size", head, rows)


def _convergence_by_team_size(column: str, groups: dict[Any, dict[str, Any]] | None) -> list[str]:
    head = ["robots", "completed", "convergence error while avoiding (deg)"]
    head += ["its maximum (deg)", "cooperation while avoiding", "major collisions"]
    rows = [
        [
            str(n),
            fmt(g["completed_rate"], True),
            fmt(g["convergence_error_deg"], digits=2),
            fmt(g["convergence_error_max_deg"], digits=2),
            fmt(g["cooperation"], True),
            str(g["collisions_major"]),
        ]
        for n, g in (groups or {}).items()
    ]
    title = f"Convergence ({column}): by team size, on the course scaled to the team"
    return _table(title, head, rows)


def _by_failed(column: str, groups: dict[Any, dict[str, Any]] | None) -> list[str]:
    head = ["failed", "completed", "completion time (s)", "collisions major/minor"]
    head += ["not arrived: closest to goal (m)"]
    rows = [
        [
            str(f),
            fmt(g["completed_rate"], True),
            f"{fmt(g['completion_time_mean_s'])} ± {fmt(g['completion_time_std_s'])}",
            f"{g['collisions_major']}/{g['collisions_minor']}",
            fmt(g.get("missed_closest_mean_m")),
        ]
        for f, g in (groups or {}).items()
    ]
    return _table(f"Robustness ({column}): 6 robots, by number failed", head, rows)


# The paper's Fig. 13-15 analogues: (file, bench, group, metric, y label, x label).
LINE_FIGURES = (
    (
        "fig13_completion_vs_team_size.png",
        "scalability",
        "by_team_size",
        "completion_time",
        "completion time (s)",
        "team size",
    ),
    (
        "fig14_heading_error_vs_team_size.png",
        "scalability",
        "by_team_size",
        "heading_error",
        "heading error (deg)",
        "team size",
    ),
    (
        "fig15_completion_vs_failed.png",
        "robustness",
        "by_failed",
        "completion_time",
        "completion time (s)",
        "failed robots (of 6)",
    ),
)


def _save(fig: Any, path: Path, made: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    made.append(path)


def plots(
    summaries: dict[str, dict[str, Any]],
    rows: list[dict[str, Any]],
    out_dir: Path,
    columns: dict[str, dict[str, Any]] | None = None,
) -> list[Path]:
    """The paper's Fig. 13-18 analogues, one line (or bar) per column. ``columns``: each
    column's configuration and scheme (the bench's meta), to find its convergence runs."""
    made: list[Path] = []
    for name, bench, group, key, ylabel, xlabel in LINE_FIGURES:
        groups = {c: s.get(bench, {}).get(group) for c, s in summaries.items()}
        if any(groups.values()):
            _save(_lines(groups, key, ylabel, xlabel), out_dir / name, made)
    failed = {c: s.get("robustness", {}).get("by_failed") for c, s in summaries.items()}
    if any(failed.values()):
        _save(_collision_bars(failed), out_dir / "fig16_collisions_vs_failed.png", made)
    conv = [r for r in rows if r["job"]["bench"] == "convergence" and "series" in r]
    if conv:
        for name, key, ylabel in (
            ("fig17_convergence_error.png", "convergence_error_deg", "convergence error (deg)"),
            ("fig18_cooperation.png", "cooperation", "degree of cooperation"),
        ):
            _save(
                series_figure(conv, list(summaries), columns or {}, key, ylabel),
                out_dir / name,
                made,
            )
    return made


def _lines(groups: dict[str, Any], key: str, ylabel: str, xlabel: str) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4))
    unit = "_s" if key == "completion_time" else "_deg"
    for column, g in groups.items():
        if not g:
            continue
        ys = [v[f"{key}_mean{unit}"] for v in g.values()]
        es = [v[f"{key}_std{unit}"] for v in g.values()]
        ax.errorbar(
            [int(k) for k in g],
            [np.nan if y is None else y for y in ys],
            yerr=[0.0 if e is None else e for e in es],
            marker="o",
            capsize=3,
            label=column,
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend()
    return fig


def _collision_bars(groups: dict[str, Any]) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4))
    width = 0.8 / len(groups)
    for i, (column, g) in enumerate(groups.items()):
        if not g:
            continue
        xs = np.array([int(k) for k in g], dtype=float) + i * width
        minor = [v["collisions_minor"] / v["runs"] for v in g.values()]
        major = [v["collisions_major"] / v["runs"] for v in g.values()]
        ax.bar(xs, minor, width, label=f"{column}: minor")
        ax.bar(xs, major, width, bottom=minor, label=f"{column}: major", hatch="//")
    ax.set_xlabel("failed robots (of 6)")
    ax.set_ylabel("collisions per run")
    ax.legend(fontsize=8)
    return fig


def _of_column(row: dict[str, Any], column: str, columns: dict[str, dict[str, Any]]) -> bool:
    """Whether a run belongs to a column (its configuration and scheme; without the
    columns, a column is named by its scheme)."""
    c = columns.get(column)
    if c is None:
        return row["job"]["scheme"] == column
    return row["job"]["scheme"] == c["scheme"] and (row["job"]["config"] or None) == c["config"]


def series_figure(
    conv: list[dict[str, Any]],
    labels: list[str],
    columns: dict[str, dict[str, Any]],
    key: str,
    ylabel: str,
) -> Any:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for column in labels:
        runs = [r["series"] for r in conv if _of_column(r, column, columns)]
        if not runs:
            continue
        n = min(len(r["t_s"]) for r in runs)
        vals = np.array([[np.nan if v is None else v for v in r[key][:n]] for r in runs])
        # A step where no run has a value (None in every run) is a gap in the line:
        # numpy says so with a RuntimeWarning, which is not the user's to read.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(vals, axis=0)
        ax.plot(runs[0]["t_s"][:n], mean, label=column, lw=1.2)
    avoiding = conv[0]["series"]["avoiding"]
    t0 = conv[0]["series"]["t_s"]
    spans = [t0[i] for i, a in enumerate(avoiding) if a]
    if spans:
        ax.axvspan(min(spans), max(spans), color="0.9", label="obstacle in sight")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    return fig


def write_outputs(
    out_dir: Path,
    cols: list[Column],
    benches: list[str],
    rows: list[dict[str, Any]],
    meta: dict[str, Any],
) -> dict[str, Any]:
    """Write the bench's outputs in ``out_dir`` (results.json, summary.md, the figures) and
    return its summary: the defaults' column (else the last one) at the top level, every
    column under ``by_column``, and ``meta`` (with ``figures``, the files drawn)."""
    summaries = summaries_of(cols, benches, rows)
    meta = {
        **meta,
        "benches": benches,
        "columns": {label: {"config": c or None, "scheme": s} for label, c, s in cols},
        "runs": len(rows),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(
        json.dumps(
            {
                "meta": meta,
                "summaries": summaries,
                "paper": PAPER,
                "runs": [{k: v for k, v in r.items() if k != "series"} for r in rows],
            },
            indent=1,
        )
    )
    (out_dir / "summary.md").write_text(
        markdown(summaries, meta["wall_time_s"], meta["rerun"], meta.get("kept", 0))
    )
    figures = plots(summaries, rows, out_dir, meta["columns"])
    primary = summaries["defaults"] if "defaults" in summaries else summaries[cols[-1][0]]
    return {**primary, "by_column": summaries, "meta": meta, "figures": [str(f) for f in figures]}
