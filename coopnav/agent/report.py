"""What one tick did, in the form an agent reports it to its world server (``TickReport``)."""

from __future__ import annotations

import math

from coopnav.agent.runtime import TickRecord
from coopnav.transport.world_messages import HeardWire, TickReport


def tick_report(rec: TickRecord) -> TickReport:
    """The record's fields of one tick (built without re-validation: the values are ours)."""
    out = rec.output
    light = rec.frame.light
    obs = out.obstacle
    err = out.heading_error_rad
    return TickReport.model_construct(
        d_obs_m=None if obs is None else obs.d_obs_m,
        theta_obs_rad=None if obs is None else obs.theta_obs_rad,
        light_bearing_rad=None if light is None else light.bearing_rad,
        theta_social_rad=out.theta_social_rad,
        state=out.state,
        backtrack_dir=out.message.backtrack_dir,
        heading_error_rad=err if err is not None and math.isfinite(err) else None,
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
