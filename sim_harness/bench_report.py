"""Bench outputs: results.json, summary.md (beside the paper's numbers), Fig. 13-18 analogues."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sim_harness.bench import PAPER, fmt, rerun_note


def markdown(summaries: dict[str, dict[str, Any]], wall_s: float, rerun: int = 0) -> str:
    schemes = list(summaries)
    head = "| figure | paper (published) | " + " | ".join(schemes) + " |"
    sep = "| --- | --- | " + " | ".join("---" for _ in schemes) + " |"
    rows: list[str] = []

    def row(label: str, paper: str, bench: str, key: str, pct: bool = False) -> None:
        if not any(bench in summaries[s] for s in schemes):
            return
        vals = [fmt(summaries[s].get(bench, {}).get(key), pct=pct) for s in schemes]
        rows.append(f"| {label} | {paper} | " + " | ".join(vals) + " |")

    row("success: runs without collision", "88%", "success", "collision_free_rate", True)
    row("success: runs without major collision", "96%", "success", "minor_or_better_rate", True)
    row(
        "success: failed runs (not reached or major collision)",
        "4%",
        "success",
        "failed_rate",
        True,
    )
    row("success: mean completion time (s)", "–", "success", "completion_time_mean_s")
    row("scalability: teams 3-15 completed", "all", "scalability", "completed_rate", True)
    row("scalability: major collisions", "0", "scalability", "collisions_major")
    row("scalability: minor collisions", "0", "scalability", "collisions_minor")
    row("robustness: completed with 0-3 failed", "100%", "robustness", "completed_rate", True)
    row(
        "robustness: most failed robots survived (all runs reached)",
        "3",
        "robustness",
        "max_failed_survived",
    )
    row("robustness: major collisions", "0", "robustness", "collisions_major")
    row(
        "convergence: degree of cooperation while avoiding",
        "93%",
        "convergence",
        "cooperation",
        True,
    )
    row(
        "convergence: convergence error while avoiding (deg)",
        "–",
        "convergence",
        "convergence_error_deg",
    )
    out = [head, sep, *rows, ""]
    for s in schemes:
        sc = summaries[s].get("scalability", {}).get("by_team_size")
        if sc:
            out += [
                f"Scalability ({s}): by team size",
                "",
                "| robots | completed | completion time (s) | heading error (deg) | "
                "convergence error (deg) | collisions major/minor |",
                "| --- | --- | --- | --- | --- | --- |",
            ]
            for n, g in sc.items():
                out.append(
                    f"| {n} | {fmt(g['completed_rate'], True)} | "
                    f"{fmt(g['completion_time_mean_s'])} ± {fmt(g['completion_time_std_s'])}"
                    f" | {fmt(g['heading_error_mean_deg'])} ± "
                    f"{fmt(g['heading_error_std_deg'])} | "
                    f"{fmt(g['convergence_error_mean_deg'], digits=2)} | "
                    f"{g['collisions_major']}/{g['collisions_minor']} |"
                )
            out.append("")
        rb = summaries[s].get("robustness", {}).get("by_failed")
        if rb:
            out += [
                f"Robustness ({s}): 6 robots, by number failed",
                "",
                "| failed | completed | completion time (s) | collisions major/minor "
                "| not arrived: closest to goal (m) |",
                "| --- | --- | --- | --- | --- |",
            ]
            for f, g in rb.items():
                out.append(
                    f"| {f} | {fmt(g['completed_rate'], True)} | "
                    f"{fmt(g['completion_time_mean_s'])} ± {fmt(g['completion_time_std_s'])}"
                    f" | {g['collisions_major']}/{g['collisions_minor']}"
                    f" | {fmt(g.get('missed_closest_mean_m'))} |"
                )
            out.append("")
    out.append(f"Wall time of this bench: {wall_s:.0f} s{rerun_note(rerun)}.")
    return "\n".join(out) + "\n"


def plots(
    summaries: dict[str, dict[str, Any]], rows: list[dict[str, Any]], out_dir: Path
) -> list[Path]:
    made: list[Path] = []

    def save(fig, name):
        p = out_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)

    def by(s, bench, group):
        return summaries[s].get(bench, {}).get(group)

    schemes = list(summaries)
    for fig_name, bench, group, key, ylabel, xlabel in (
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
    ):
        if not any(by(s, bench, group) for s in schemes):
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for s in schemes:
            g = by(s, bench, group)
            if not g:
                continue
            xs = [int(k) for k in g]
            unit = "_s" if key == "completion_time" else "_deg"
            ys = [v[f"{key}_mean{unit}"] for v in g.values()]
            es = [v[f"{key}_std{unit}"] for v in g.values()]
            ys = [np.nan if y is None else y for y in ys]
            es = [0.0 if e is None else e for e in es]
            ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=s)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend()
        save(fig, fig_name)
    if any(by(s, "robustness", "by_failed") for s in schemes):
        fig, ax = plt.subplots(figsize=(6, 4))
        width = 0.8 / len(schemes)
        for i, s in enumerate(schemes):
            g = by(s, "robustness", "by_failed")
            if not g:
                continue
            xs = np.array([int(k) for k in g], dtype=float) + i * width
            ax.bar(
                xs,
                [v["collisions_minor"] / v["runs"] for v in g.values()],
                width,
                label=f"{s}: minor",
            )
            ax.bar(
                xs,
                [v["collisions_major"] / v["runs"] for v in g.values()],
                width,
                bottom=[v["collisions_minor"] / v["runs"] for v in g.values()],
                label=f"{s}: major",
                hatch="//",
            )
        ax.set_xlabel("failed robots (of 6)")
        ax.set_ylabel("collisions per run")
        ax.legend(fontsize=8)
        save(fig, "fig16_collisions_vs_failed.png")
    conv = [r for r in rows if r["job"]["bench"] == "convergence" and "series" in r]
    for fig_name, key, ylabel in (
        ("fig17_convergence_error.png", "convergence_error_deg", "convergence error (deg)"),
        ("fig18_cooperation.png", "cooperation", "degree of cooperation"),
    ):
        if not conv:
            continue
        fig, ax = plt.subplots(figsize=(7, 3.5))
        for s in schemes:
            runs = [r["series"] for r in conv if r["job"]["scheme"] == s]
            if not runs:
                continue
            n = min(len(r["t_s"]) for r in runs)
            t = runs[0]["t_s"][:n]
            vals = np.array([[np.nan if v is None else v for v in r[key][:n]] for r in runs])
            with np.errstate(all="ignore"):
                mean = np.nanmean(vals, axis=0)
            ax.plot(t, mean, label=s, lw=1.2)
        avoiding = conv[0]["series"]["avoiding"]
        t0 = conv[0]["series"]["t_s"]
        spans = [t0[i] for i, a in enumerate(avoiding) if a]
        if spans:
            ax.axvspan(min(spans), max(spans), color="0.9", label="obstacle in sight")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
        save(fig, fig_name)
    return made


def write_outputs(
    out_dir: Path,
    summaries: dict[str, dict[str, Any]],
    rows: list[dict[str, Any]],
    wall_s: float,
    meta: dict[str, Any],
) -> list[Path]:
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
    (out_dir / "summary.md").write_text(markdown(summaries, wall_s, meta.get("rerun", 0)))
    return plots(summaries, rows, out_dir)
