"""What a robot's streams say, as each packet arrives (the ``mavlink`` backend's receive
side): its heartbeat, the ATTITUDE that marks each frame, the range scan
(OBSTACLE_DISTANCE, or the DISTANCE_SENSOR of each fixed ranger or proximity
sector), the light and why the robot applies what it applies (DEBUG_VECT in the
contract, NAMED_VALUE_FLOAT from the ArduPilot script), its position, its
parameters and command answers; and the current range scan from them. A part of
``MavlinkHAL`` (coopnav.hal.mavlink.mavlink): it keeps the backend's fields."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from coopnav.core.types import RangeScan
from coopnav.hal.base import ReadError
from coopnav.hal.mavlink import contract as c

M = c.M
SCRIPT = frozenset(c.SCRIPT_PARAMS)
FRESH_S = 1.0  # at least: a light or position reading older than this is not used
RANGER_FRESH_S = 0.5  # at least: a fixed ranger silent this long reads NaN


class RobotStreams:
    """The robot's streams into ``MavlinkHAL``'s latest state."""

    def _take_stream(self, kind: str, msg: Any, now: float) -> None:
        """One packet from the robot (``kind``: its type), received at ``now``."""
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == c.ROBOT_COMPONENT:
                self._robot_hb, self._robot_hb_t = msg, time.monotonic()
                if msg.system_status == M.MAV_STATE_POWEROFF:
                    self._powered_off = True
        elif kind == "ATTITUDE":
            self._attitude, self._new_attitude = msg, True
            self.rates.arrived("ATTITUDE", now)
        elif kind == "OBSTACLE_DISTANCE":
            yaw = None if self._attitude is None else float(self._attitude.yaw)
            got = c.decode_obstacle_distance(msg, yaw)
            if got is None:
                self.dropped["unsupported_frame"] += 1
                return
            self._scan, reach = got
            self._scan_t = now
            self.range_reach_m = reach
            self.rates.arrived("OBSTACLE_DISTANCE", now)
        elif kind == "DISTANCE_SENSOR":
            got = c.distance_sensor_reading(msg)
            if got is None:
                self.dropped["not_a_yaw_ranger"] += 1
                return
            a, r, reach = got
            self._rangers[msg.id] = (a, r, now, reach)
            self.range_reach_m = max(v[3] for v in self._rangers.values())
            self.rates.arrived(f"DISTANCE_SENSOR {msg.id}", now)
        elif kind in ("DEBUG_VECT", "NAMED_VALUE_FLOAT"):
            self._named(msg, kind, now)
        elif kind == "LOCAL_POSITION_NED":
            if math.isfinite(msg.x) and math.isfinite(msg.y):
                self._position = ((float(msg.y), float(msg.x)), now)
        elif kind == "PARAM_VALUE":
            name = c.param_id(msg)
            value = float(msg.param_value)
            self.params[name] = value
            if name in self.param_reads:
                self.param_reads[name] = value
            if name.startswith(c.SCRIPT_PREFIX) and name[len(c.SCRIPT_PREFIX) :] in SCRIPT:
                self.params[name[len(c.SCRIPT_PREFIX) :]] = value  # the contract's name
            self.param_count = msg.param_count
            if 0 <= msg.param_index < msg.param_count:
                self._param_indices.add(msg.param_index)
        elif kind == "COMMAND_ACK":
            self._acks[msg.command] = msg.result

    def _named(self, msg: Any, kind: str, now: float) -> None:
        """The light, and why the robot applies what it applies: DEBUG_VECT in the
        contract, NAMED_VALUE_FLOAT from the ArduPilot script."""
        name = c.debug_name(msg)
        if name == c.LIGHT_NAME:
            self._light = (c.decode_light(msg), now)
            self.rates.arrived("LIGHT", now)
        elif kind == "DEBUG_VECT" and name == c.APPLIED_NAME:
            self._robot_why = int(msg.z) if math.isfinite(msg.z) else None
        elif kind == "NAMED_VALUE_FLOAT" and name == c.WHY_NAME:
            self._robot_why = int(msg.value) if math.isfinite(msg.value) else None

    def _current_scan(self, now: float) -> RangeScan:
        if self._scan is not None and now - self._scan_t <= self.rates.window(
            "OBSTACLE_DISTANCE", FRESH_S
        ):
            return self._scan
        if self._rangers:
            items = sorted((a, r, t, i) for i, (a, r, t, _) in self._rangers.items())
            w = self.rates.window
            return RangeScan(
                np.array([a for a, *_ in items]),
                np.array(
                    [
                        r if now - t <= w(f"DISTANCE_SENSOR {i}", RANGER_FRESH_S) else math.nan
                        for _, r, t, i in items
                    ]
                ),
            )
        if self._scan is not None:  # a scanning sensor gone silent: nothing usable
            return RangeScan(self._scan.angles_rad, np.full(self._scan.ranges_m.shape, np.nan))
        raise ReadError("no range sensor reading")
