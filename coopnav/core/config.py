"""The controller's configuration: every parameter of the algorithm, with its unit.

Defaults are the best configuration the project measured in simulation: the
paper's scheme with the project's additions switched on (docs/algorithm.md
lists every addition, its switch and its measured effect, and which numbers
are the paper's and which are reconstructed). ``configs/paper.toml`` switches
every addition off: the paper's scheme and nothing else. The fuzzy rule base is
coopnav.core.fuzzy_rules; reading a configuration file (TOML or JSON, errors
naming the file, the field and the problem) is coopnav.config_files.load_config.
Nothing here reads a file.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from coopnav.core.fuzzy_rules import FuzzyConfig
from coopnav.core.model import ConfigModel
from coopnav.core.types import MAX_ROBOT_ID


class SensingConfig(ConfigModel):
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
    blind_speed_factor: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="while a robot's range sensor is stuck (range_stuck_after_s) and no "
        "teammate covers it (none within blind_cover_m), every robot of the team drives at "
        "this fraction of its force: 0 stops the team until the sensor sees again, for no "
        "working sensor sees that robot's side of the path. While any robot is blind, "
        "every robot judges obstacles by the team's footprint (as with a silent teammate), "
        "so the others' scans cover the blind side",
    )
    blind_cover_m: float = Field(
        0.75,
        ge=0.0,
        description="a blind robot is covered by a teammate heard within this distance",
    )
    blind_horizon_hops: int = Field(
        64, ge=0, le=64, description="how far (in hops) the news of a blind robot spreads"
    )

    @model_validator(mode="after")
    def _safe_inside_max(self) -> SensingConfig:
        if self.d_safe_m >= self.d_max_m:
            raise ValueError(
                f"d_safe_m ({self.d_safe_m}) must be smaller than d_max_m ({self.d_max_m})"
            )
        return self


class InfluenceTable(ConfigModel):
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


class NegotiationConfig(ConfigModel):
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
    rounds: int = Field(
        1,
        ge=1,
        le=16,
        description="negotiation rounds per control period: each robot publishes and "
        "mediates this many times a period, the rounds before the last relaying what its "
        "neighbours said in the previous one (headings, episodes, obstacle news), so news "
        "crosses this many hops a period instead of one (docs/algorithm.md, 'Rounds within "
        "a period'); 1: the paper's one round",
    )
    relay_escape_heading: bool = Field(
        False,
        description="with rounds > 1, mediate the heading in the relay rounds while the "
        "team follows a trap's boundary too; off: the relay rounds carry the first "
        "round's heading then (the escape episode's news is relayed either way), which "
        "keeps the robots' headings apart enough to turn the payload out of a concave "
        "corner (docs/algorithm.md, 'Rounds within a period')",
    )
    escape_max_neighbours: int = Field(
        0,
        ge=0,
        le=16,
        description="while the team follows a trap's boundary, a robot mediates its "
        "heading with at most this many of the neighbours it hears (the nearest; the "
        "escape's news still from all): mediated with many, the robots' headings become "
        "one and the payload stops turning out of a concave corner; 0: max_neighbours "
        "then too. It acts only where max_neighbours is larger; 2 gets a 6-robot team "
        "with 16 neighbours out of the 'lips' trap but holds a 30-robot team's headings "
        "17 degrees apart (docs/algorithm.md, 'Rounds within a period')",
    )
    reject_implausible: bool = Field(
        True,
        description="discard a teammate's message that no robot on this payload could send "
        "(a position off the payload, an episode longer or generations further ahead than "
        "any): a forged teammate is bounded even without a team key (coopnav.agent.plausible)",
    )


class CooperativeConfig(ConfigModel):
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
    goal_from_centre: bool = Field(
        False,
        description="with a goal fix, steer by the goal's bearing from the payload centre "
        "(from this robot's position and mounting) rather than from the robot, also while "
        "the light is seen: near the goal the robots of a large payload see the light at "
        "bearings far apart (parallax), and the team's heading is the centre's",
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


class BacktrackConfig(ConfigModel):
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


class EscapeConfig(ConfigModel):
    """Escaping traps by following the boundary as one team (coopnav.core.escape)."""

    enabled: bool = Field(
        True,
        description="a team held in a dead end (no progress toward the goal for "
        "stuck_after_s while avoiding) follows the obstacle's boundary on one side, decided "
        "as one team, until it is nearer the goal than it has been (coopnav.core.escape)",
    )
    stuck_after_s: float = Field(
        20.0,
        gt=0.0,
        le=600.0,
        description="time without a new progress record (by progress_m), counted while the "
        "team avoids an obstacle, after which the team is in a trap",
    )
    progress_m: float = Field(
        0.5, gt=0.0, le=50.0, description="progress toward the goal that counts as a record"
    )
    leave_margin_m: float = Field(
        1.0,
        ge=0.0,
        le=50.0,
        description="the team leaves the boundary once this much nearer the goal than its "
        "record when it began following",
    )
    follow_m: float = Field(
        0.9,
        gt=0.0,
        le=20.0,
        description="distance kept from the boundary while following (from the team's "
        "footprint where it is judged so, else from the sensor); below sensing.d_max_m",
    )
    look_ahead_m: float = Field(
        1.4,
        gt=0.0,
        le=20.0,
        description="while following, a return this near in the direction of travel turns "
        "the team further from the boundary (a concave corner ahead)",
    )
    wedged_after_s: float = Field(
        15.0,
        gt=0.0,
        le=600.0,
        description="while following, a payload centre that stays within progress_m of one "
        "place this long is wedged (a corner it cannot turn out of): the team follows the "
        "other side instead (needs a position)",
    )
    max_s: float = Field(
        150.0,
        gt=0.0,
        le=3600.0,
        description="an episode ends after this long on each robot's own clock; one that "
        "ran out is followed by one on the other side",
    )
    lost_turn_deg: float = Field(
        35.0,
        gt=0.0,
        le=180.0,
        description="no robot sees the boundary any more (the team rounded a corner): turn "
        "this far toward its side",
    )
    log_intensity_per_m: float = Field(
        0.1,
        gt=0.0,
        le=10.0,
        description="without a position, progress is the logarithm of the light's "
        "intensity; it grows by about this much per metre toward the goal",
    )


class MotionConfig(ConfigModel):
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


class ControllerConfig(ConfigModel):
    """Everything one robot's controller needs."""

    control_rate_hz: float = Field(60.0, gt=0.0, le=1000.0)
    team_size: int | None = Field(
        None,
        ge=1,
        le=MAX_ROBOT_ID + 1,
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
    escape: EscapeConfig = EscapeConfig()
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

    @model_validator(mode="after")
    def _follow_within_reach(self) -> ControllerConfig:
        if self.escape.enabled and self.escape.follow_m >= self.sensing.d_max_m:
            raise ValueError(
                f"escape.follow_m ({self.escape.follow_m}) must be smaller than sensing.d_max_m "
                f"({self.sensing.d_max_m}): the boundary must stay in view while following"
            )
        return self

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
