"""The ``--param`` syntax of ``coopnav-sim sweep`` and ``tune``: configuration fields
and their values, each checked against the controller's configuration model
before anything runs, the grid of a sweep, and how a setting is named."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from coopnav.core.config import ControllerConfig
from coopnav.core.model import ConfigError
from coopnav.core.overrides import field_value, with_overrides

MAX_POINTS = 10_000  # a grid larger than this is a typo, not a plan


class ParamError(ValueError):
    """A ``--param`` (or another sweep option) that cannot be used; the message names it."""


# -- --param ------------------------------------------------------------------------------


def split_values(text: str) -> list[str]:
    """``a,b,[1,2],"x,y"`` -> ``["a", "b", "[1,2]", '"x,y"']``: commas inside brackets or
    quotes do not split."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_value(token: str) -> Any:
    """A value as JSON (numbers, true/false, lists, quoted strings), else the text itself."""
    try:
        return json.loads(token)
    except json.JSONDecodeError:
        return token


def parse_number(token: str, what: str, spec: str) -> float:
    try:
        x = float(token)
    except ValueError:
        raise ParamError(f"--param {spec}: {what} {token!r} is not a number") from None
    if not math.isfinite(x):
        raise ParamError(f"--param {spec}: {what} must be finite, got {token!r}")
    return x


def split_spec(spec: str, base: ControllerConfig) -> tuple[str, str, Any]:
    """``PATH=VALUES`` -> (path, values text, the field's current value)."""
    path, eq, values = spec.partition("=")
    path = path.strip()
    if not eq or not values.strip():
        raise ParamError(
            f"--param {spec!r}: give FIELD=VALUES, e.g. negotiation.beta=0.02,0.05 or "
            "negotiation.gamma=0.1:0.5:5"
        )
    try:
        current = field_value(base, path)
    except ConfigError as exc:
        raise ParamError(f"--param {spec}: {exc}") from None
    return path, values.strip(), current


def is_int_field(current: Any) -> bool:
    return isinstance(current, int) and not isinstance(current, bool)


def _clean(x: float) -> float:
    """0.30000000000000004 -> 0.3: grid points as a person would write them."""
    return float(f"{x:.12g}")


@dataclass(frozen=True)
class GridParam:
    """One swept field and its values."""

    path: str
    values: tuple[Any, ...]


def parse_grid_param(spec: str, base: ControllerConfig) -> GridParam:
    """``PATH=V1,V2,...`` (values as JSON, else text) or ``PATH=LO:HI:N[:log]`` (N evenly
    or, with ``log``, geometrically spaced points from LO to HI; an integer field's
    points are rounded and repeats dropped). Each value is checked against the model."""
    path, text, current = split_spec(spec, base)
    parts = text.split(":")
    if len(parts) in (3, 4) and "," not in text and not text.startswith(("[", '"')):
        lo, hi = parse_number(parts[0], "LO", spec), parse_number(parts[1], "HI", spec)
        try:
            n = int(parts[2])
        except ValueError:
            raise ParamError(f"--param {spec}: N {parts[2]!r} is not a whole number") from None
        log = len(parts) == 4
        if log and parts[3] != "log":
            raise ParamError(f"--param {spec}: the 4th part may only be 'log', got {parts[3]!r}")
        if n < 2:
            raise ParamError(f"--param {spec}: LO:HI:N needs N >= 2 points, got {n}")
        if hi <= lo:
            raise ParamError(f"--param {spec}: HI ({hi:g}) must be greater than LO ({lo:g})")
        if log and lo <= 0:
            raise ParamError(f"--param {spec}: a log range needs LO > 0, got {lo:g}")
        if log:
            pts = [lo * (hi / lo) ** (k / (n - 1)) for k in range(n)]
        else:
            pts = [lo + (hi - lo) * k / (n - 1) for k in range(n)]
        values: list[Any] = (
            list(dict.fromkeys(round(p) for p in pts))
            if is_int_field(current)
            else [_clean(p) for p in pts]
        )
    else:
        values = [parse_value(t) for t in split_values(text)]
        if any(t == "" for t in split_values(text)):
            raise ParamError(f"--param {spec}: an empty value in the list")
        if len(set(map(json.dumps, values))) != len(values):
            raise ParamError(f"--param {spec}: a value given twice")
    for v in values:
        check_value(base, path, v, spec)
    return GridParam(path, tuple(values))


def check_value(base: ControllerConfig, path: str, value: Any, spec: str) -> None:
    """A value the field itself refuses (its type, its bounds) is an error of ``spec``;
    a rule between fields (d_safe_m below d_max_m) is for the whole setting to meet,
    with the other parameters' values (``grid``)."""
    try:
        with_overrides(base, {path: value}, source=f"--param {spec}")
    except ConfigError as exc:
        # The message's lines are "source: field.path: problem" (format_validation_error).
        mine = [ln for ln in str(exc).splitlines() if f": {path}: " in ln]
        if mine:
            raise ParamError("\n".join(mine)) from None


def _check(base: ControllerConfig, overrides: Mapping[str, Any], spec: str) -> ControllerConfig:
    try:
        return with_overrides(base, overrides, source=f"--param {spec}")
    except ConfigError as exc:
        raise ParamError(str(exc)) from None


def grid(params: Sequence[GridParam], base: ControllerConfig) -> list[dict[str, Any]]:
    """Every combination of the parameters' values (the first parameter varies slowest),
    each checked as a whole configuration (e.g. d_safe_m below d_max_m)."""
    paths = [p.path for p in params]
    if len(set(paths)) != len(paths):
        dup = next(p for p in paths if paths.count(p) > 1)
        raise ParamError(f"--param {dup} given twice: give all its values in one --param")
    size = math.prod(len(p.values) for p in params)
    if size > MAX_POINTS:
        raise ParamError(f"the grid has {size} settings; at most {MAX_POINTS}")
    points = [
        dict(zip(paths, vals, strict=True))
        for vals in itertools.product(*(p.values for p in params))
    ]
    for pt in points:
        _check(base, pt, label(pt))  # the rules between fields
    return points


def label(point: Mapping[str, Any]) -> str:
    """``negotiation.beta=0.05,negotiation.gamma=0.2``: a setting, in tables and files."""
    return ",".join(f"{k}={show(v)}" for k, v in point.items())


def show(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def cell(v: Any) -> str:
    """A value in a table: a tuner's float to 4 significant digits (files keep it whole)."""
    return f"{v:.4g}" if isinstance(v, float) else show(v)
