"""What one tick did, in the form a run record keeps (``TickReport``)."""

from __future__ import annotations

import math

from coopnav.agent.runtime import TickRecord
from coopnav.transport.world_messages import HeardWire, TickReport


def _finite(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def tick_report(rec: TickRecord) -> TickReport:
    """The record's fields of one tick (built without re-validation: the values are ours)."""
    out = rec.output
    light = rec.frame.light
    obs = out.obstacle
    return TickReport.model_construct(
        d_obs_m=None if obs is None else obs.d_obs_m,
        theta_obs_rad=None if obs is None else obs.theta_obs_rad,
        light_bearing_rad=None if light is None else light.bearing_rad,
        theta_social_rad=out.theta_social_rad,
        state=out.state,
        backtrack_dir=out.message.backtrack_dir,
        heading_error_rad=_finite(out.heading_error_rad),
        heard=[
            HeardWire.model_construct(
                sender=m.robot_id,
                seq=m.seq,
                theta_social_rad=m.state.theta_social_rad,
                d_obs_m=m.state.d_obs_m,
                state=m.state.state,
            )
            for m in rec.heard
        ],
    )
