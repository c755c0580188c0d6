"""What a teammate can claim, on one rigid payload: a forged teammate bounded even
without a team key.

Every robot of a team is fixed to the same payload, so a teammate's message can be
checked against this robot's own pose and mounting (``coopnav.core.types.Mounting``):

- its position lies on the payload: within the payload's half diagonal (its half
  length, and its half width where known, else the half length), the robots'
  footprint margin and ``POSITION_TOLERANCE_M`` of estimation error, of the payload
  centre this robot computes from its own position, heading and mounting;
- a backtrack episode it reports lasts no longer than the team's configuration
  lets one last (``backtrack.duration_s``, ``turn_reverse_s``), and an escape
  episode no longer than ``escape.max_s``.

A message that fails is discarded, counted as ``implausible`` (once per message).
What a forger that claims only what is physically possible can still do is in
docs/reliability.md: it stands for one neighbour among those the robot mediates
with, whose heading proposals and episodes count as any teammate's (an episode's
generation is not bounded: a teammate out of hearing may have started any number).
"""

from __future__ import annotations

import math

from coopnav.core import ControllerConfig
from coopnav.core.types import Mounting
from coopnav.transport.messages import Envelope

POSITION_TOLERANCE_M = 0.5
DURATION_TOLERANCE_S = 0.5


class Plausibility:
    """One robot's bounds on its teammates' claims."""

    def __init__(self, mounting: Mounting, cfg: ControllerConfig) -> None:
        half_width = mounting.half_width_m or mounting.half_length_m
        self.radius_m = (
            math.hypot(mounting.half_length_m, half_width)
            + cfg.sensing.footprint_margin_m
            + POSITION_TOLERANCE_M
        )
        bt = cfg.backtrack
        self.max_episode_s = max(bt.duration_s, bt.turn_reverse_s) + DURATION_TOLERANCE_S
        self.max_escape_s = cfg.escape.max_s + DURATION_TOLERANCE_S
        self._judged: dict[int, tuple[int, int]] = {}  # robot -> (incarnation, seq) refused

    def why(self, msg: Envelope, centre_m: tuple[float, float] | None) -> str | None:
        """Why ``msg`` cannot be a teammate's on this payload, or None."""
        st = msg.state
        pos = msg.position_m
        if (
            pos is not None
            and centre_m is not None
            and math.hypot(pos[0] - centre_m[0], pos[1] - centre_m[1]) > self.radius_m
        ):
            return "off the payload"
        if st.backtrack_remaining_s > self.max_episode_s:
            return "episode longer than any"
        if st.escape_remaining_s > self.max_escape_s:
            return "escape episode longer than any"
        return None

    def keep(
        self, heard: list[Envelope], centre_m: tuple[float, float] | None
    ) -> tuple[list[Envelope], int]:
        """The plausible messages of ``heard``, and how many new ones were refused."""
        kept: list[Envelope] = []
        refused = 0
        for m in heard:
            if self.why(m, centre_m) is None:
                kept.append(m)
                continue
            tag = (m.incarnation, m.seq)
            if self._judged.get(m.robot_id) != tag:
                self._judged[m.robot_id] = tag
                refused += 1
        return kept, refused
