"""The controller's configuration: every parameter of the algorithm, with its unit.

Defaults are the best configuration the project measured in simulation: the
paper's scheme with the project's additions switched on (docs/algorithm.md
lists every addition, its switch and its measured effect, and which numbers
are the paper's and which are reconstructed). ``configs/paper.toml`` switches
every addition off: the paper's scheme and nothing else. A file is TOML or
JSON; ``load_config`` reports errors with the file, the field and the problem.
"""

from __future__ import annotations

import json
import logging
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

M = TypeVar("M", bound=BaseModel)
log = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A configuration file or value is invalid. The message names file, field and problem."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SensingConfig(_Model):
    """Range sensing thresholds."""

    d_max_m: float = Field(
        1.5, gt=0.0, description="range sensor reach; obstacles beyond are unseen"
    )
    d_safe_m: float = Field(0.3, gt=0.0, description="closer than this: too close, backtrack")
    footprint_clearance: bool = Field(
        True,
        description="too close is judged by the obstacle's distance from the whole team "
        "(the payload rectangle plus footprint_margin_m) instead of from the sensor, so a "
        "robot that sees an obstacle beside another part of the team (a failed robot's blind "
        "side) backs off; acts only when the mounting gives the payload's half width (and "
        "see failure_tolerant_when)",
    )
    footprint_margin_m: float = Field(
        0.15, ge=0.0, le=2.0, description="how far the robots stick out of the payload"
    )
    range_stuck_after_s: float = Field(
        1.0,
        ge=0.0,
        description="a range scan that has not changed (or no new scan) for this long while "
        "the robot turned or moved is a stuck sensor: the robot then ignores it and follows "
        "its neighbours instead of proposing a heading of its own (0: never)",
    )

    @model_validator(mode="after")
    def _safe_inside_max(self) -> SensingConfig:
        if self.d_safe_m >= self.d_max_m:
            raise ValueError(
                f"d_safe_m ({self.d_safe_m}) must be smaller than d_max_m ({self.d_max_m})"
            )
        return self


class InfluenceTable(_Model):
    """Degree of influence λ given to a participant by the rule table (Fig. 5, reconstructed)."""

    ignore: float = Field(0.0, ge=0.0, description="neighbour sees nothing while I avoid")
    low: float = Field(0.25, ge=0.0, description="neighbour much farther from obstacles than me")
    peer: float = Field(1.0, gt=0.0, description="about as close as me (also my own influence)")
    high: float = Field(4.0, ge=0.0, description="neighbour much closer to an obstacle than me")

    @model_validator(mode="after")
    def _ordered(self) -> InfluenceTable:
        if not (self.ignore <= self.low <= self.peer <= self.high):
            raise ValueError("influence must satisfy ignore <= low <= peer <= high")
        return self


NegotiationScheme = Literal["paper", "ferrante", "average", "none"]
NeighbourSelection = Literal["nearest", "ring"]


class NegotiationConfig(_Model):
    """Social mediation: how a robot combines its heading with its neighbours'."""

    scheme: NegotiationScheme = Field(
        "paper",
        description="paper: influence-weighted (Singh et al.); ferrante: stubborn/social; "
        "average: unweighted mean; none: no negotiation",
    )
    beta: float = Field(
        0.05,
        ge=0.0,
        le=1.0,
        description="proximity weight below which a neighbour's angle is not used while I avoid",
    )
    gamma: float = Field(
        0.2,
        ge=0.0,
        le=1.0,
        description="weight difference that gives a neighbour more (or less) influence than a peer",
    )
    influence: InfluenceTable = InfluenceTable()
    max_neighbours: int = Field(2, ge=0, le=16, description="neighbours used per round")
    neighbour_selection: NeighbourSelection = Field(
        "ring",
        description="which robots a robot negotiates with (its bus picks them): nearest: "
        "the nearest within communication range (the paper names none); ring: the nearest "
        "on each side around the team's centre first, which keeps a rigid team's "
        "communication graph connected with two neighbours",
    )
    avoid_horizon_hops: int = Field(
        8,
        ge=0,
        le=64,
        description="how far (in hops) the news that a robot is avoiding an obstacle spreads; "
        "within it, robots suspend misalignment correction",
    )


class CooperativeConfig(_Model):
    """Cooperative transport behaviour (Fig. 6). The file section is ``[cooperative]``
    (``[transport]``, its former name, is still read and reported as deprecated)."""

    alpha: float = Field(
        0.25,
        ge=0.0,
        le=1.0,
        description="weight of the new heading in the "
        "update theta_social <- blend(theta_social, theta_new, alpha)",
    )
    repulsion: Literal["opposite", "tangent"] = Field(
        "tangent",
        description="opposite: the paper's theta_obs + pi; tangent: theta_obs + pi turned toward "
        "the goal's side, which avoids the dead-lock of an obstacle straight ahead",
    )
    goal_memory_s: float = Field(
        10.0,
        ge=0.0,
        le=600.0,
        description="while the light is occluded, its last seen world bearing stands in for "
        "it this long",
    )
    goal_fix: bool = Field(
        True,
        description="locate the light from the bearings seen at different places (needs a "
        "position estimate); while it is out of sight, steer toward that fix instead of "
        "the last bearing, for up to goal_fix_memory_s",
    )
    goal_fix_memory_s: float = Field(120.0, ge=0.0, le=3600.0)
    goal_fix_max_std_m: float = Field(
        0.5, gt=0.0, le=100.0, description="a fix less certain than this is not used"
    )
    goal_fix_after_m: float = Field(
        1.0,
        ge=0.0,
        le=100.0,
        description="the fix replaces the last seen bearing once the robot is this far from "
        "where it last saw the light (before that, the bearing is the better estimate)",
    )
    tangent_deg: float = Field(
        35.0,
        ge=0.0,
        le=90.0,
        description="with repulsion=tangent, how far theta_obs + pi is turned toward the goal side",
    )
    away_update_weighted: bool = Field(
        True,
        description="obstacle seen, goal not (Fig. 6 step 13): the update toward the "
        "repulsion direction is weighted by the proximity weight (alpha * w), so a barely "
        "seen obstacle turns the team slowly; false: the paper's update by alpha",
    )


class BacktrackConfig(_Model):
    """Backtracking after a too-close reading, or when the robot is stuck."""

    duration_s: float = Field(1.0, gt=0.0, le=30.0, description="length of one episode")
    direction: Literal["away_from_obstacle", "reverse"] = Field(
        "away_from_obstacle",
        description="which way a too-close episode drives: away_from_obstacle: reverse when "
        "the obstacle is ahead of the payload centre, forward when behind; reverse: always "
        "reverse (the paper's 'backtrack')",
    )
    force_fraction: float = Field(
        0.7,
        gt=0.0,
        le=1.0,
        description="drive force while backtracking, as a fraction of the maximum",
    )
    stall_window_s: float = Field(
        3.0,
        ge=0.0,
        le=60.0,
        description="a robot that drives but moves less than stall_distance_m in this long is "
        "stuck and backtracks (0 disables; needs a position estimate)",
    )
    stall_distance_m: float = Field(0.05, gt=0.0, le=5.0)
    give_up_after_stalls: int = Field(
        6,
        ge=0,
        le=1000,
        description="a robot stuck this many times within give_up_window_s (each time "
        "driving but not moving, stall_window_s) is pressed against what the team cannot "
        "get past: it stops driving for good (drive 0, steering straight) rather than push "
        "into it again; 0 never gives up",
    )
    give_up_window_s: float = Field(60.0, gt=0.0, le=3600.0)
    turn_stall_window_s: float = Field(
        4.0,
        ge=0.0,
        le=60.0,
        description="a robot driving forward whose heading error stays above "
        "turn_stall_error_deg and shrinks by less than turn_stall_progress_deg in this long "
        "reverses for turn_reverse_s (a team that cannot turn forward, e.g. with failed "
        "robots dragging on one side, turns by reversing); 0 disables; see "
        "failure_tolerant_when",
    )
    turn_stall_error_deg: float = Field(60.0, gt=0.0, le=180.0)
    turn_stall_progress_deg: float = Field(10.0, ge=0.0, le=180.0)
    turn_reverse_s: float = Field(2.0, gt=0.0, le=30.0)


class MembershipFunction(_Model):
    """A triangle (3 points) or trapezoid (4 points), points non-decreasing."""

    points: tuple[float, ...]

    @model_validator(mode="after")
    def _shape(self) -> MembershipFunction:
        if len(self.points) not in (3, 4):
            raise ValueError(f"a membership function has 3 or 4 points, got {len(self.points)}")
        if any(not math.isfinite(p) for p in self.points):
            raise ValueError("membership function points must be finite")
        if any(b < a for a, b in zip(self.points, self.points[1:], strict=False)):
            raise ValueError(f"membership function points must not decrease: {self.points}")
        return self


def _mf(*points: float) -> MembershipFunction:
    return MembershipFunction(points=points)


ERROR_LABELS = ("NL", "NS", "Z", "PS", "PL")
PLACEMENT_LABELS = ("TRAIL", "MID", "LEAD")
STEERING_LABELS = ("LR", "SR", "ST", "SL", "LL")
FORCE_LABELS = ("S", "M", "F")


def _default_error_sets() -> dict[str, MembershipFunction]:
    return {
        "NL": _mf(-180.0, -180.0, -60.0, -20.0),
        "NS": _mf(-60.0, -20.0, 0.0),
        "Z": _mf(-20.0, 0.0, 20.0),
        "PS": _mf(0.0, 20.0, 60.0),
        "PL": _mf(20.0, 60.0, 180.0, 180.0),
    }


def _default_placement_sets() -> dict[str, MembershipFunction]:
    return {
        "TRAIL": _mf(-1.0, -1.0, -0.6, 0.0),
        "MID": _mf(-0.6, 0.0, 0.6),
        "LEAD": _mf(0.0, 0.6, 1.0, 1.0),
    }


def _paper_placement_sets() -> dict[str, MembershipFunction]:
    # The paper's placement is leading or trailing; a robot between the ends is
    # partly both.
    return {"TRAIL": _mf(-1.0, -1.0, 1.0), "LEAD": _mf(-1.0, 1.0, 1.0)}


def _default_steering_sets() -> dict[str, MembershipFunction]:
    return {
        "LR": _mf(-1.0, -1.0, -0.95, -0.6),
        "SR": _mf(-0.9, -0.5, -0.1),
        "ST": _mf(-0.3, 0.0, 0.3),
        "SL": _mf(0.1, 0.5, 0.9),
        "LL": _mf(0.6, 0.95, 1.0, 1.0),
    }


def _default_force_sets() -> dict[str, MembershipFunction]:
    return {
        "S": _mf(0.2, 0.4, 0.6),
        "M": _mf(0.4, 0.65, 0.9),
        "F": _mf(0.7, 0.95, 1.0, 1.0),
    }


def _default_steering_rules(mid: bool = True) -> dict[str, dict[str, str]]:
    # Positive heading error = the heading is to the left. Leading robots steer
    # toward it, trailing robots the opposite way, robots at the middle of the
    # payload straight: the team turns about its centre like a vehicle with
    # steering at both ends.
    lead = {"NL": "LR", "NS": "SR", "Z": "ST", "PS": "SL", "PL": "LL"}
    trail = {"NL": "LL", "NS": "SL", "Z": "ST", "PS": "SR", "PL": "LR"}
    if not mid:
        return {"LEAD": lead, "TRAIL": trail}
    return {"LEAD": lead, "MID": dict.fromkeys(ERROR_LABELS, "ST"), "TRAIL": trail}


def _default_force_rules() -> dict[str, str]:
    return {"NL": "S", "NS": "M", "Z": "F", "PS": "M", "PL": "S"}


class FuzzyConfig(_Model):
    """The fuzzy motion controller's linguistic variables and rule base, as data.

    Inputs: heading error (degrees, [-180, 180]) and placement ([-1, 1]: -1 at
    the trailing end of the payload, +1 at the leading end). Outputs:
    normalised steering ([-1, 1], positive = left, scaled by the steering
    limit) and normalised drive force ([0, 1], scaled by the maximum force).
    """

    heading_error_deg: dict[str, MembershipFunction] = Field(default_factory=_default_error_sets)
    placement: dict[str, MembershipFunction] = Field(default_factory=_default_placement_sets)
    steering: dict[str, MembershipFunction] = Field(default_factory=_default_steering_sets)
    force: dict[str, MembershipFunction] = Field(default_factory=_default_force_sets)
    steering_rules: dict[str, dict[str, str]] = Field(default_factory=_default_steering_rules)
    force_rules: dict[str, str] = Field(default_factory=_default_force_rules)
    mid_placement: bool = Field(
        True,
        description="a MID placement set whose robots steer straight, between TRAIL and "
        "LEAD; false: the paper's two placements, leading and trailing (TRAIL and LEAD "
        "triangles over the whole payload), unless the file gives its own sets",
    )
    inference: Literal["additive", "mamdani"] = Field(
        "additive",
        description="additive: product AND, product implication, sum aggregation, centroid "
        "(Kosko's standard additive model; monotone in the heading error for this rule base); "
        "mamdani: min AND, min (clip) implication, max aggregation, centroid",
    )
    resolution: int = Field(201, ge=21, le=5001, description="output universe samples")
    surface_shape: tuple[int, int] = Field(
        (721, 41), description="precomputed control surface grid (heading error x placement)"
    )

    @model_validator(mode="before")
    @classmethod
    def _merge_with_defaults(cls, data: Any) -> Any:
        """A file names only what it changes: set and rule tables merge with the
        defaults (per set, per rule row), instead of replacing them."""
        if not isinstance(data, dict):
            return data
        merged = dict(data)
        mid = data.get("mid_placement", True) is not False
        defaults = {
            "heading_error_deg": _default_error_sets,
            "placement": _default_placement_sets if mid else _paper_placement_sets,
            "steering": _default_steering_sets,
            "force": _default_force_sets,
            "force_rules": _default_force_rules,
        }
        for key, factory in defaults.items():
            if isinstance(data.get(key), dict):
                merged[key] = {**factory(), **data[key]}
            elif key not in data and not mid and key == "placement":
                merged[key] = factory()
        if not mid and "steering_rules" not in data:
            merged["steering_rules"] = _default_steering_rules(mid)
        if isinstance(data.get("steering_rules"), dict):
            rules = _default_steering_rules(mid)
            for placement, row in data["steering_rules"].items():
                rules[placement] = (
                    {**rules.get(placement, {}), **row} if isinstance(row, dict) else row
                )
            merged["steering_rules"] = rules
        return merged

    @model_validator(mode="after")
    def _rules_reference_sets(self) -> FuzzyConfig:
        for name, sets in (
            ("heading_error_deg", self.heading_error_deg),
            ("placement", self.placement),
            ("steering", self.steering),
            ("force", self.force),
        ):
            if not sets:
                raise ValueError(f"{name} needs at least one membership function")
        for p_label, row in self.steering_rules.items():
            if p_label not in self.placement:
                raise ValueError(f"steering_rules: unknown placement set {p_label!r}")
            for e_label, out in row.items():
                if e_label not in self.heading_error_deg:
                    raise ValueError(f"steering_rules.{p_label}: unknown error set {e_label!r}")
                if out not in self.steering:
                    raise ValueError(
                        f"steering_rules.{p_label}.{e_label}: unknown steering "
                        f"set {out!r} (have {sorted(self.steering)})"
                    )
        for e_label, out in self.force_rules.items():
            if e_label not in self.heading_error_deg:
                raise ValueError(f"force_rules: unknown error set {e_label!r}")
            if out not in self.force:
                raise ValueError(
                    f"force_rules.{e_label}: unknown force set {out!r} (have {sorted(self.force)})"
                )
        if not self.steering_rules or not self.force_rules:
            raise ValueError("the rule base needs steering_rules and force_rules")
        if min(self.surface_shape) < 5:
            raise ValueError(f"surface_shape must be at least 5 x 5, got {self.surface_shape}")
        return self


class MotionConfig(_Model):
    """The fuzzy motion controller. Its outputs are normalised; the platform's limits
    (steering angle, drive force) come from the robot's HAL, not from here."""

    fuzzy: FuzzyConfig = Field(default_factory=FuzzyConfig)
    use_surface: bool = Field(
        True,
        description="interpolate a precomputed control surface "
        "instead of running the inference every step",
    )
    mirror_reverse_steering: bool = Field(
        True,
        description="while reversing, steer the other way, so the team still turns toward "
        "its heading; false: the same steering as driving forward",
    )


class ControllerConfig(_Model):
    """Everything one robot's controller needs."""

    control_rate_hz: float = Field(60.0, gt=0.0, le=1000.0)
    team_size: int | None = Field(
        None,
        ge=1,
        le=1024,
        description="robots carrying the payload, this one included (the simulation and "
        "the world server fill it in); lets a robot notice teammates that do not talk",
    )
    failure_tolerant_when: Literal["always", "teammate_silent"] = Field(
        "teammate_silent",
        description="when sensing.footprint_clearance and the turn-stall reverse act: "
        "always, or only while this robot hears fewer than team_size - 1 teammates (a "
        "failed robot does not talk; without team_size they never act), so a healthy "
        "team drives without them",
    )
    sensing: SensingConfig = SensingConfig()
    negotiation: NegotiationConfig = NegotiationConfig()
    cooperative: CooperativeConfig = CooperativeConfig()
    backtrack: BacktrackConfig = BacktrackConfig()
    motion: MotionConfig = MotionConfig()

    @model_validator(mode="before")
    @classmethod
    def _former_names(cls, data: Any) -> Any:
        """Read the former section name; refuse settings that now belong to the HAL."""
        if not isinstance(data, dict):
            return data
        motion = data.get("motion")
        if isinstance(motion, dict):
            moved = sorted(k for k in _HAL_OWNED_MOTION_FIELDS if k in motion)
            if moved:
                raise ValueError(
                    f"motion.{moved[0]} is no longer a controller setting: the platform's "
                    "limits come from the robot's HAL (the sim backend's drive settings, the "
                    "robot's firmware); remove it from the controller configuration"
                )
        if DEPRECATED_SECTION in data:
            if "cooperative" in data:
                raise ValueError("give [cooperative] or its former name [transport], not both")
            data = dict(data)
            data["cooperative"] = data.pop(DEPRECATED_SECTION)
        return data

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    def with_negotiation(self, **fields: Any) -> ControllerConfig:
        """This configuration with ``negotiation`` fields replaced (command-line
        overrides: the scheme, the neighbour selection)."""
        if not fields:
            return self
        return self.model_copy(update={"negotiation": self.negotiation.model_copy(update=fields)})


# The cooperative-transport section's former name (``coopnav.transport`` is the network).
DEPRECATED_SECTION = "transport"
_HAL_OWNED_MOTION_FIELDS = ("steering_limit_deg", "max_drive_force_n")


def format_validation_error(
    source: str, err: ValidationError, given_by: Mapping[str, str] | None = None
) -> str:
    """One line per problem: ``source: field.path: message``. ``given_by``: top-level
    fields that another source set (a command-line option), named instead of ``source``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        top = str(e["loc"][0]) if e["loc"] else ""
        if given_by and top in given_by:
            lines.append(f"{given_by[top]}: {msg}")
        else:
            lines.append(f"{source}: {loc}: {msg}")
    return "\n".join(lines)


def read_structured_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON file into a dict; ConfigError names the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte {exc.start}): is it the right file?"
        ) from None
    try:
        data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(
            f"{p}: not valid {p.suffix.lstrip('.').upper() or 'JSON'}: {exc}"
        ) from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: (top level): expected a table/object, got {type(data).__name__}")
    return data


def validate_model(
    model: type[M], data: Any, source: str, given_by: Mapping[str, str] | None = None
) -> M:
    """Validate ``data`` against a pydantic model; ConfigError names ``source`` (or, for a
    field in ``given_by``, what set it) and the fields."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc, given_by)) from None


def load_model(model: type[M], path: str | Path) -> M:
    """Validate a file against a pydantic model; errors name the file and fields."""
    return validate_model(model, read_structured_file(path), str(path))


def load_config(path: str | Path | None) -> ControllerConfig:
    """Load a controller configuration; ``None`` gives the defaults."""
    if path is None:
        return ControllerConfig()
    data = read_structured_file(path)
    if DEPRECATED_SECTION in data and "cooperative" not in data:
        log.warning(
            "%s: section [%s] is deprecated: call it [cooperative] (the cooperative "
            "transport behaviour's settings)",
            path,
            DEPRECATED_SECTION,
        )
    return validate_model(ControllerConfig, data, str(path))


def field_value(config: BaseModel, path: str) -> Any:
    """The value of a dotted field (``negotiation.beta``) of a configuration; a
    ConfigError names an unknown field (with the section's fields, and the nearest
    name) or a section given where a value belongs."""
    import difflib

    node: Any = config.model_dump()
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise ConfigError(f"{path!r}: not a field name (sections and fields joined by dots)")
    for k, part in enumerate(parts):
        where = ".".join(parts[:k]) or "the configuration"
        if not isinstance(node, dict):
            raise ConfigError(f"{path}: {where} is a value, it has no field {part!r}")
        if part not in node:
            near = difflib.get_close_matches(part, [str(n) for n in node], n=1)
            hint = f"; did you mean {'.'.join([*parts[:k], near[0]])}?" if near else ""
            raise ConfigError(
                f"{path}: unknown field {part!r} in {where} (it has: "
                f"{', '.join(str(n) for n in node)}){hint}"
            )
        node = node[part]
    if isinstance(node, dict):
        raise ConfigError(
            f"{path} is a section, not a value; give one of its fields: {', '.join(node)}"
        )
    return node


def with_overrides(
    config: ControllerConfig, overrides: Mapping[str, Any], source: str = "overrides"
) -> ControllerConfig:
    """``config`` with dotted fields replaced (``{"negotiation.beta": 0.1}``), validated
    as a whole; a ConfigError names ``source``, the field and the problem."""
    if not overrides:
        return config
    data = config.model_dump()
    for path, value in overrides.items():
        field_value(config, path)  # an unknown field is named before the values are checked
        node = data
        *sections, leaf = path.split(".")
        for part in sections:
            node = node[part]
        node[leaf] = value
    return validate_model(ControllerConfig, data, source)
