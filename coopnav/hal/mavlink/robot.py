"""A MAVLink robot for an agent process (the registry's opener of the ``mavlink``
backend): connected, its parameters read, its place on the payload, team size and
period from them (or from the configuration)."""

from __future__ import annotations

from typing import Any

from coopnav.core.types import Mounting
from coopnav.hal.base import mounting_of
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.mavlink import MavlinkHAL
from coopnav.hal.registry import OpenRobot, RobotContext


def open_robot(cfg: MavlinkHALConfig, ctx: RobotContext) -> OpenRobot:
    """Robot ``ctx.robot_id`` over its MAVLink link: connected, its parameters read."""
    hal = MavlinkHAL(cfg, ctx.robot_id)
    hal.configure()
    try:
        mounting = _mounting(cfg, hal)
    except BaseException:
        hal.close()
        raise
    p = hal.params
    team_size = cfg.team_size or (int(p["TEAM_SIZE"]) if p.get("TEAM_SIZE", 0) >= 1 else None)
    yaw0 = c.yaw_from_ned(hal.yaw_ned_rad)

    def after_tick(rec: Any, _bus: dict[str, Any]) -> None:
        hal.telemetry(rec.output)

    return OpenRobot(
        hal=hal,
        mounting=mounting,
        initial_heading_rad=yaw0 - mounting.yaw_rad,
        team_size=team_size,
        paced=True,
        period_s=1.0 / max(1.0, p.get("SR_ATT_HZ", 20.0)),
        after_tick=after_tick,
        counters=hal.counters,
    )


def _mounting(cfg: MavlinkHALConfig, hal: MavlinkHAL) -> Mounting:
    if cfg.mounting is not None:
        return mounting_of(cfg.mounting, "mounting")
    p = hal.params
    if p.get("MNT_HLEN_M", 0.0) <= 0.0:
        raise c.MavlinkError(
            f"{c.describe(cfg.device)}: robot {hal.target} has no MNT_HLEN_M parameter (its "
            "place on the payload); give mounting = [x_m, y_m, half_length_m, ...] in "
            "--hal-config"
        )
    hw = p.get("MNT_HWID_M", 0.0)
    return mounting_of(
        (p["MNT_X_M"], p["MNT_Y_M"], p["MNT_HLEN_M"], p.get("MNT_YAW_DEG", 0.0))
        + ((hw,) if hw > 0 else ()),
        "the robot's MNT_* parameters",
    )
