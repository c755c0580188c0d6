"""Two batches of the same runs, compared: whether every run's outcome is the same, and
where their time went.

A change meant only to make runs cheaper must leave every run's result as it was. Each
row of ``runs.jsonl`` (sim_harness.experiments.runs) carries its run's ``key`` and
``result``; two batches are compared run by run, by key, over every result field but
those that measure the machine rather than the run (``TIMING_FIELDS``). The time each
batch's runs took is summed by bench and by part of their ``wall_breakdown_s``.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_harness.errors import UserError
from sim_harness.experiments.runs import load_done

# The fields of a run's result that the machine's speed sets, not the run.
TIMING_FIELDS = frozenset({"wall_time_s", "rtf", "wall_breakdown_s"})
# How many differing runs the text names, field by field.
SHOWN = 20


@dataclass
class Comparison:
    """Runs in both batches (``same`` or ``differ``, with each differing field's two
    values) and those in one only; each batch's run time by bench over the common
    runs: {bench: {"runs", "run_s", and each part of wall_breakdown_s}}."""

    same: list[str] = field(default_factory=list)
    differ: dict[str, dict[str, tuple[Any, Any]]] = field(default_factory=dict)
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)
    time_a: dict[str, dict[str, float]] = field(default_factory=dict)
    time_b: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def identical(self) -> bool:
        return not (self.differ or self.only_a or self.only_b)

    def to_json(self) -> dict[str, Any]:
        return {
            "identical": self.identical,
            "same": len(self.same),
            "differ": {k: {f: list(v) for f, v in d.items()} for k, d in self.differ.items()},
            "only_a": self.only_a,
            "only_b": self.only_b,
            "time_a": self.time_a,
            "time_b": self.time_b,
        }


def load_rows(path: Path) -> dict[str, dict[str, Any]]:
    """A batch's runs by key: ``runs.jsonl``, or a directory holding one, read as
    ``--resume`` reads it (``load_done``: a torn last line is ignored, any other line
    that is not a run is a UserError naming it). Raises UserError for a missing file or
    one with no runs."""
    if path.is_dir():
        path = path / "runs.jsonl"
    if not path.is_file():
        raise UserError(f"{path}: no such file (a batch's runs.jsonl, or its directory)")
    rows = load_done(path)
    if not rows:
        raise UserError(f"{path}: no runs in it")
    return rows


def outcome(result: dict[str, Any]) -> dict[str, Any]:
    """A run's result without what the machine's speed sets."""
    return {k: v for k, v in result.items() if k not in TIMING_FIELDS}


def times(rows: dict[str, dict[str, Any]], keys: list[str]) -> dict[str, dict[str, float]]:
    """The runs' time summed by bench (the job's ``bench``, else "runs") and in "all"."""
    out: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for k in keys:
        row = rows[k]
        res = row["result"]
        bench = str(row.get("job", {}).get("bench") or "runs")
        for group in (bench, "all"):
            t = out[group]
            t["runs"] += 1
            t["run_s"] += float(res.get("wall_time_s") or 0.0)
            for part, s in (res.get("wall_breakdown_s") or {}).items():
                t[part] += float(s)
    return {g: dict(t) for g, t in out.items()}


def compare(a: Path, b: Path) -> Comparison:
    """Batch ``a`` (before) against batch ``b`` (after), run by run."""
    ra, rb = load_rows(a), load_rows(b)
    cmp = Comparison(only_a=sorted(set(ra) - set(rb)), only_b=sorted(set(rb) - set(ra)))
    common = sorted(set(ra) & set(rb))
    for k in common:
        oa, ob = outcome(ra[k]["result"]), outcome(rb[k]["result"])
        if oa == ob:
            cmp.same.append(k)
        else:
            fields = sorted(set(oa) | set(ob))
            cmp.differ[k] = {f: (oa.get(f), ob.get(f)) for f in fields if oa.get(f) != ob.get(f)}
    cmp.time_a, cmp.time_b = times(ra, common), times(rb, common)
    return cmp


def report(cmp: Comparison, a: str, b: str) -> str:
    """The comparison as text: the verdict, the runs that differ and how, and a table of
    where the runs' time went, before → after."""
    n = len(cmp.same) + len(cmp.differ)
    lines = [
        f"{n} runs in both: {len(cmp.same)} identical but for their times, "
        f"{len(cmp.differ)} differ; {len(cmp.only_a)} only in {a}, {len(cmp.only_b)} only in {b}"
    ]
    for k, d in list(cmp.differ.items())[:SHOWN]:
        lines.append(f"  {k}: " + "; ".join(f"{f} {va!r} -> {vb!r}" for f, (va, vb) in d.items()))
    if len(cmp.differ) > SHOWN:
        lines.append(f"  ... and {len(cmp.differ) - SHOWN} more (--json has them all)")
    for side, keys in ((a, cmp.only_a), (b, cmp.only_b)):
        if keys:
            more = f" ... ({len(keys)})" if len(keys) > 3 else ""
            lines.append(f"  only in {side}: {', '.join(keys[:3])}{more}")
    seen = {p for t in (cmp.time_a, cmp.time_b) for g in t.values() for p in g}
    parts = ["run_s", *sorted(seen - {"runs", "run_s"})]
    lines += ["", f"the runs' time, summed (s): {a} -> {b}"]
    lines.append("| bench | runs | " + " | ".join(parts) + " |")
    lines.append("| --- " * (len(parts) + 2) + "|")
    for g in sorted(cmp.time_a, key=lambda g: (g == "all", g)):
        ta, tb = cmp.time_a[g], cmp.time_b.get(g, {})
        cells = []
        for p in parts:
            va, vb = ta.get(p, 0.0), tb.get(p, 0.0)
            ratio = f" ({vb / va:.3f})" if va > 0 else ""
            cells.append(f"{va:.0f} -> {vb:.0f}{ratio}")
        lines.append(f"| {g} | {ta['runs']:.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
