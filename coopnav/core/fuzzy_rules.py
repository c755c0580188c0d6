"""The fuzzy motion controller's rule base: membership functions over the heading
error, the robot's placement in the team, the steering and the drive force; the
steering and force rules; their defaults (the paper's Tables 1-2, with the
placement sets the project measured best) and how a configuration's partial rule
base merges with them. Evaluated by coopnav.core.fuzzy."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, model_validator

from coopnav.core.model import ConfigModel


class MembershipFunction(ConfigModel):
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


class FuzzyConfig(ConfigModel):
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
