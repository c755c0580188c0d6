"""The team under faults (``coopnav-sim bench faults``): message loss, latency and jitter,
sensor faults and failed robots, each condition run on a documented subset of the
success protocol.

- **Message loss** 0, 10, 30 and 50 % (each message to each receiver), **added
  latency** 50 and 200 ms, and 100 ms with up to 100 ms of jitter (messages overtaken
  by newer ones are never delivered), on the in-memory bus (``InMemoryNetwork``).
- **Sensor faults** of robot 0 (``coopnav.hal.faults``): half the range beams return
  nothing, half read NaN, a third of the scans read all infinite, a range sensor that
  sticks after 2 s, light bearing noise of 45° with 30 % of readings lost.
  The stuck sensor also on robot 0 of six, whom a teammate covers.
- **Failed robots**, 0 up to all but one, for teams of 3, 6 and 9 on the wide arena of
  the robustness bench.
- **A flooding peer** (``coopnav-sim flood``) at 15,000 and 50,000 payloads a second,
  malformed and well-formed, against the team as processes (a lock-step world server
  and three agents over Zenoh on loopback), with the team key the world makes and
  without one: one run each on arena ``seed*100+1``, goal 0 (``--quick``: 15,000
  malformed, no key, on the quick arena). Its rows carry the flood's figures
  (deadline misses, the agents' control-loop period, drops by reason).

The runs of the first three groups are the success protocol's random arenas
``seed*100+1..3``, goals 0 and 1, one run each (``--quick``: one quick arena, goal 0);
the failed-robot runs are two seeds each (``--quick``: one, team of 3 only). Every run
is deterministic given its parameters; rows go to ``runs.jsonl`` as in every bench, so
``--resume`` works the same.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav.core import ControllerConfig
from sim_harness.episode.metrics import mean_or_none
from sim_harness.experiments.formatting import fmt, runs_note
from sim_harness.experiments.jobs import SENSOR_FAULTS, Job

CONTROL_HZ = 60  # ticks per second of the default physics (latency is given in ticks)


@dataclass(frozen=True)
class Condition:
    name: str
    group: str  # loss, latency, sensor, failed
    label: str
    loss: float = 0.0
    latency_ticks: int = 1
    jitter_ticks: int = 0
    sensor: str = ""
    robots: int = 3
    fail: int = 0
    flood: str = ""  # "RATE:KIND:keyed|unkeyed": a flooding peer against processes


SENSOR_LABELS = {
    "dropout": "robot 0: half the range beams return nothing",
    "nan": "robot 0: half the range beams read NaN",
    "blink": "robot 0: a third of its scans read all infinite",
    "stuck": "robot 0: range sensor stuck after 2 s",
    "light": "robot 0: light bearing noise 45°, 30% of readings lost",
}
TEAMS = (3, 6, 9)
STUCK_6_LABEL = "6 robots, robot 0: range sensor stuck after 2 s (a teammate beside it)"
# Flooding peers (sim_harness.serve.flood), each against the team as processes.
FLOODS = [
    (rate, kind, keying)
    for keying in ("unkeyed", "keyed")
    for rate in (15000, 50000)
    for kind in ("malformed", "well-formed")
]


def conditions(quick: bool = False) -> list[Condition]:
    """Every condition of the bench (``quick``: a few of each group)."""
    out = [
        Condition(f"loss-{p}", "loss", f"message loss {p}%", loss=p / 100)
        for p in ((0, 30, 50) if quick else (0, 10, 30, 50))
    ]
    delays = ((12, 0),) if quick else ((3, 0), (6, 6), (12, 0))
    for ticks, jitter in delays:
        ms, jms = round(1000 * ticks / CONTROL_HZ), round(1000 * jitter / CONTROL_HZ)
        name = f"delay-{ms}" + (f"-jitter-{jms}" if jitter else "")
        label = f"latency {ms} ms" + (f" + jitter 0-{jms} ms" if jitter else "")
        out.append(Condition(name, "latency", label, latency_ticks=ticks, jitter_ticks=jitter))
    for s in ("stuck", "nan") if quick else tuple(SENSOR_FAULTS):
        out.append(Condition(f"sensor-{s}", "sensor", SENSOR_LABELS[s], sensor=s))
    # A blind robot that a teammate covers (robot 0 of six, at a front corner beside
    # robot 1), where the team of three's front robot is covered by none.
    if not quick:
        out.append(Condition("sensor-stuck-6", "sensor", STUCK_6_LABEL, sensor="stuck", robots=6))
    for rate, kind, keying in FLOODS[:1] if quick else FLOODS:
        out.append(
            Condition(
                f"flood-{rate}-{kind}-{keying}",
                "flood",
                f"flood {rate}/s, {kind}, {'team key' if keying == 'keyed' else 'no key'}",
                flood=f"{rate}:{kind}:{keying}",
            )
        )
    for n in (3,) if quick else TEAMS:
        for f in range(n):
            out.append(
                Condition(
                    f"team-{n}-failed-{f}", "failed", f"{n} robots, {f} failed", robots=n, fail=f
                )
            )
    return out


def select(conds: list[Condition], names: str | None) -> list[Condition]:
    """The conditions named in ``names`` (comma-separated; None: all). Unknown names raise
    ValueError listing the known ones."""
    if names is None:
        return conds
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    known = {c.name for c in conds}
    bad = [n for n in wanted if n not in known]
    if bad or not wanted:
        raise ValueError(
            f"unknown condition(s) {bad or names!r}; choose from {', '.join(c.name for c in conds)}"
        )
    return [c for c in conds if c.name in wanted]


def plan(conds: list[Condition], seed: int, quick: bool) -> list[Job]:
    jobs = []
    for c in conds:
        if c.group == "flood":  # one run: processes on loopback, not a batch run
            where = [f"quick:{seed * 100 + 1}" if quick else f"random:{seed * 100 + 1}"]
            goals = [0]
            seeds = [seed * 1000]
        elif c.group == "failed":
            where = ["quick-wide" if quick else "scalability"]
            goals = [0]
            seeds = [seed * 1000 + r for r in range(1 if quick else 2)]
        else:
            where = (
                [f"quick:{seed * 100 + 1}"]
                if quick
                else [f"random:{seed * 100 + k}" for k in (1, 2, 3)]
            )
            goals = [0] if quick else [0, 1]
            seeds = [seed * 1000]
        jobs += [
            Job(
                "faults",
                ControllerConfig().negotiation.scheme,
                a,
                g,
                c.robots,
                c.fail,
                s,
                loss=c.loss,
                latency_ticks=c.latency_ticks,
                jitter_ticks=c.jitter_ticks,
                sensor=c.sensor,
                condition=c.name,
                flood=c.flood,
            )
            for a in where
            for g in goals
            for s in seeds
        ]
    return jobs


def _stats(res: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(res)
    unfinished = [r for r in res if not r["reached"]]
    return {
        "runs": n,
        "completed_rate": sum(r["reached"] for r in res) / n if n else None,
        "collisions_major": sum(r["collisions"]["major"] for r in res),
        "collisions_minor": sum(r["collisions"]["minor"] for r in res),
        "completion_time_mean_s": mean_or_none(r["completion_time_s"] for r in res),
        # A team that cannot finish must stop safely rather than push into an obstacle.
        "unfinished_with_major_collision": sum(r["collisions"]["major"] > 0 for r in unfinished),
    }


def summarise(conds: Iterable[Condition], rows: list[dict[str, Any]]) -> dict[str, Any]:
    by_cond: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_cond.setdefault(r["job"]["condition"], []).append(r["result"])
    out: dict[str, Any] = {"conditions": {}}
    for c in conds:
        res = by_cond.get(c.name, [])
        out["conditions"][c.name] = {"group": c.group, "label": c.label, **_stats(res)}
    cs = out["conditions"]
    for p in (30, 50):
        if f"loss-{p}" in cs:
            out[f"loss_{p}_completed_rate"] = cs[f"loss-{p}"]["completed_rate"]
    teams: dict[str, Any] = {}
    for n in TEAMS:
        levels = [(c.fail, cs[c.name]) for c in conds if c.group == "failed" and c.robots == n]
        if not levels:
            continue
        levels.sort()
        finished_up_to = None
        for f, s in levels:
            if s["completed_rate"] != 1.0:
                break
            finished_up_to = f
        cannot = next((f for f, s in levels if s["completed_rate"] == 0.0), None)
        teams[str(n)] = {
            "all_finished_up_to_failed": finished_up_to,
            "none_finished_from_failed": cannot,
        }
    if teams:
        out["failed_robots"] = teams
    floods = {n: s for n, s in cs.items() if s["group"] == "flood"}
    for r in rows:
        name = r["job"]["condition"]
        if name in floods and "flood" in r["result"]:
            f = r["result"]["flood"]
            floods[name].update(
                late_ticks=f["late_ticks"],
                loop_p99_ms=f["loop_p99_ms"],
                loop_max_ms=f["loop_max_ms"],
                dropped=f["dropped"],
                flood_rate_hz=(f["flood"] or {}).get("rate_hz"),
            )
    sensor = [s for s in cs.values() if s["group"] == "sensor"]
    if sensor:
        out["sensor_collisions_major"] = sum(s["collisions_major"] for s in sensor)
    out["unfinished_with_major_collision"] = sum(
        s["unfinished_with_major_collision"] for s in cs.values()
    )
    out["runs"] = len(rows)
    return out


def markdown(summary: dict[str, Any], wall_s: float, rerun: int = 0, kept: int = 0) -> str:
    lines = [
        "# coopnav under faults",
        "",
        "| condition | runs | completed | major collisions | minor collisions "
        "| mean completion (s) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for s in summary["conditions"].values():
        lines.append(
            f"| {s['label']} | {s['runs']} | {fmt(s['completed_rate'], pct=True)} | "
            f"{s['collisions_major']} | {s['collisions_minor']} | "
            f"{fmt(s['completion_time_mean_s'])} |"
        )
    lines.append("")
    floods = [s for s in summary["conditions"].values() if s["group"] == "flood" and s["runs"]]
    if floods:
        lines += [
            "| flood | sent (/s) | late ticks | loop p99 (ms) | loop max (ms) | dropped |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for s in floods:
            drops = ", ".join(f"{k} {v}" for k, v in (s.get("dropped") or {}).items())
            lines.append(
                f"| {s['label']} | {fmt(s.get('flood_rate_hz'))} | {s.get('late_ticks')} | "
                f"{fmt(s.get('loop_p99_ms'))} | {fmt(s.get('loop_max_ms'))} | {drops} |"
            )
        lines.append("")
    for n, t in summary.get("failed_robots", {}).items():
        lines.append(
            f"- team of {n}: every run finished with up to {fmt(t['all_finished_up_to_failed'])} "
            f"failed robots; none finished from {fmt(t['none_finished_from_failed'])} failed"
        )
    lines.append(
        f"- runs that did not finish and ended in a major collision: "
        f"{summary['unfinished_with_major_collision']}"
    )
    lines += ["", f"{runs_note(summary['runs'], wall_s, rerun, kept)}.", ""]
    return "\n".join(lines)


def plot(summary: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cs = summary["conditions"]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))

    def bars(ax, group: str, title: str) -> None:
        items = [s for s in cs.values() if s["group"] == group]
        names = [s["label"].replace("robot 0: ", "").replace("message ", "") for s in items]
        rates = [100 * (s["completed_rate"] or 0.0) for s in items]
        ax.barh(range(len(items)), rates, color="tab:blue")
        for k, s in enumerate(items):
            if s["collisions_major"]:
                ax.text(
                    2, k, f"{s['collisions_major']} major", va="center", color="white", fontsize=7
                )
        ax.set_yticks(range(len(items)), names, fontsize=7)
        ax.set_xlim(0, 100)
        ax.set_xlabel("runs completed (%)")
        ax.set_title(title)
        ax.invert_yaxis()

    bars(axes[0], "loss", "message loss")
    bars(axes[1], "latency", "latency and jitter")
    bars(axes[2], "sensor", "sensor faults (robot 0)")
    ax = axes[3]
    for n in TEAMS:
        pts = sorted(
            (int(name.rsplit("-", 1)[1]), s["completed_rate"])
            for name, s in cs.items()
            if s["group"] == "failed" and name.startswith(f"team-{n}-")
        )
        if pts:
            ax.plot(
                [f for f, _ in pts], [100 * (r or 0.0) for _, r in pts], "o-", label=f"{n} robots"
            )
    ax.set_xlabel("failed robots")
    ax.set_ylabel("runs completed (%)")
    ax.set_ylim(-5, 105)
    ax.set_title("failed robots")
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def round_rates(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with rates rounded for the JSON line (3 decimals)."""

    def r(x: Any) -> Any:
        if isinstance(x, float) and math.isfinite(x):
            return round(x, 3)
        if isinstance(x, dict):
            return {k: r(v) for k, v in x.items()}
        return x

    return r(summary)


def write_outputs(
    out_dir: Path, summary: dict[str, Any], rows: list[dict[str, Any]], meta: dict[str, Any]
) -> dict[str, Any]:
    """results.json, summary.md and faults.png in ``out_dir``; returns the JSON summary
    (its rates rounded) with ``meta``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(
        json.dumps({"meta": meta, "summary": summary, "runs": rows}, indent=1)
    )
    (out_dir / "summary.md").write_text(
        markdown(summary, meta["wall_time_s"], meta.get("rerun", 0), meta.get("kept", 0))
    )
    plot(summary, out_dir / "faults.png")
    return {**round_rates(summary), "meta": meta}
