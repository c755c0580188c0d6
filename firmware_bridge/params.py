"""The firmware bridge's parameters (the contract's table, docs/mavlink.md): the initial
values and the read-only ones that describe the robot, and the parameter protocol
(PARAM_REQUEST_READ by name or index, PARAM_SET within each parameter's range,
every value REAL32). A part of ``Bridge`` (firmware_bridge.bridge): it keeps the
bridge's ``params`` and answers on its link."""

from __future__ import annotations

import math
from typing import Any

from coopnav.hal.mavlink import contract as c

M = c.M


class ParamTable:
    """The parameters of ``Bridge``; a profile (``--profile ardupilot``) overrides which
    values describe the robot and how a read names its parameter."""

    def _initial_params(self, given: dict[str, float]) -> dict[str, float]:
        p = {s.name: float(s.default) for s in c.PARAMS}
        for name, value in given.items():
            spec = c.PARAM_BY_NAME.get(name)
            if spec is None:
                raise ValueError(f"unknown parameter {name!r}; known: {', '.join(p)}")
            if not spec.lo <= value <= spec.hi:
                raise ValueError(f"parameter {name}={value:g} is outside {spec.lo:g}..{spec.hi:g}")
            p[name] = float(value)
        return p | self._robot_values()

    def _robot_values(self) -> dict[str, float]:
        """The read-only parameters that describe the robot: its number and team, its
        limits and reach, its place on the payload (the contract's names)."""
        r, hal = self.robot, self.hal
        m = r.mounting
        return {
            "ROBOT_ID": float(self.robot_id),
            "TEAM_SIZE": float(r.team_size or 0),
            "STEER_LIM_DEG": math.degrees(hal.limits.steering_limit_rad),
            "DRIVE_MAX_N": hal.limits.max_drive_force_n,
            "RNG_MAX_M": float(hal.range_reach_m or 0.0),
            "MNT_X_M": m.x_m,
            "MNT_Y_M": m.y_m,
            "MNT_HLEN_M": m.half_length_m,
            "MNT_YAW_DEG": math.degrees(m.yaw_rad),
            "MNT_HWID_M": m.half_width_m or 0.0,
        }

    def _param_value(self, name: str) -> Any:
        names = list(self.params)
        return M.MAVLink_param_value_message(
            name.encode(),
            self.params[name],
            M.MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
        )

    def _param_asked(self, msg: Any) -> str | None:
        """The parameter a PARAM_REQUEST_READ names, by name (index -1) or by index; None
        (counted) when the robot has no such parameter."""
        names = list(self.params)
        name = c.param_id(msg) if msg.param_index < 0 else None
        if name is None and 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self.params:
            return name
        self.dropped["unknown_param"] += 1
        return None

    def _param_read(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        name = self._param_asked(msg)
        if name is not None:
            self.send(self._param_value(name))

    def _param_set(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        name = c.param_id(msg)
        spec = c.PARAM_BY_NAME.get(name)
        if spec is None:
            self.dropped["unknown_param"] += 1
            return
        value = float(msg.param_value)
        if spec.writable and math.isfinite(value) and spec.lo <= value <= spec.hi:
            self.params[name] = value
            self.events["param_set"] += 1
        else:
            self.dropped["param_refused"] += 1  # answered with the value it keeps
        self.send(self._param_value(name))
