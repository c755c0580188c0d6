"""What the firmware bridge streams to its agent: each stream at its rate (the SR_*_HZ
parameters) on a schedule that does not burst to catch up, sent as one write a
period with the ATTITUDE that closes the frame last; the heartbeat (the firmware's
autopilot, mode and failsafe, which a profile overrides); the link budget checked
at start and the utilisation measured. A part of ``Bridge`` (firmware_bridge.bridge)."""

from __future__ import annotations

import logging
from typing import Any

from coopnav.core.types import SensorFrame
from coopnav.hal.mavlink import contract as c

log = logging.getLogger("firmware_bridge.bridge")
M = c.M


class StreamSender:
    """The streams of ``Bridge``."""

    def _due_now(self, stream: str, rate_hz: float, now: float) -> bool:
        if rate_hz <= 0:
            return False
        period = 1.0 / rate_hz
        due = self._due.get(stream, now)
        if now + 0.004 < due:  # a few ms early still counts (frames come in ticks)
            return False
        nxt = due + period
        self._due[stream] = nxt if nxt > now else now + period  # late: no burst to catch up
        return True

    def _stream(self, frame: SensorFrame, now: float) -> None:
        """Send the streams that are due, as one write: the frame's data first, the
        ATTITUDE that closes it last."""
        p = self.params
        t_us = int((now - self._boot) * 1e6)
        t_ms = t_us // 1000 & 0xFFFFFFFF
        out: list[Any] = []
        if self._due_now("heartbeat", 1.0 / c.HEARTBEAT_PERIOD_S, now):
            out.append(self._heartbeat_message())
        if self._due_now("util", 1.0, now):
            self._measure_utilisation(now)
            out.append(
                M.MAVLink_named_value_float_message(t_ms, c.LINK_NAME.encode(), self.tx_utilisation)
            )
        if self._due_now("applied", 1.0, now):
            out.append(self._applied_message())
        reach = self.hal.range_reach_m or float(frame.scan.ranges_m.max(initial=1.0))
        if self._due_now("range", p["SR_RANGE_HZ"], now) and frame.scan.ranges_m.size:
            if self.layout is None:
                self.layout = c.ScanLayout.of(frame.scan.angles_rad)
                self._check_budget(frame)
            if self.layout.kind == "distance_sensor":
                out += c.distance_sensors(self.layout, frame.scan, reach, t_ms)
            else:
                out.append(c.obstacle_distance(self.layout, frame.scan, reach, t_us))
        if self._due_now("light", p["SR_LIGHT_HZ"], now):
            out.append(c.light_vector(frame.light, t_us))
        if frame.position_m is not None and self._due_now("pos", p["SR_POS_HZ"], now):
            x, y = frame.position_m
            out.append(M.MAVLink_local_position_ned_message(t_ms, y, x, 0.0, 0.0, 0.0, 0.0))
        if self._due_now("attitude", p["SR_ATT_HZ"], now):  # last: it closes the frame
            out.append(
                M.MAVLink_attitude_message(t_ms, 0.0, 0.0, c.yaw_to_ned(frame.yaw_rad), 0, 0, 0)
            )
        self.send_batch(out)

    def _check_budget(self, frame: SensorFrame) -> None:
        """The streams' predicted share of the link at ``baud`` (docs/mavlink.md)."""
        assert self.layout is not None
        streams = c.default_streams(
            rays=frame.scan.ranges_m.size,
            fixed_rangers=self.layout.kind == "distance_sensor",
            position=frame.position_m is not None,
            rates=self.params,
        )
        out = sum(
            ln.bytes_per_s
            for ln in c.link_budget(streams, signed=self.key is not None)
            if ln.stream.direction == "robot→agent"
        )
        self.predicted_utilisation = c.utilisation(out, self.cfg.baud)
        if c.is_serial(self.cfg.device) and self.predicted_utilisation > 1.0 - c.SPARE:
            log.warning(
                "robot %d: the streams need %.0f%% of %d baud (more than %.0f%%): lower "
                "SR_RANGE_HZ or SR_ATT_HZ, or raise the baud rate",
                self.robot_id,
                100 * self.predicted_utilisation,
                self.cfg.baud,
                100 * (1 - c.SPARE),
            )

    # What the heartbeat says of the firmware: its autopilot, its mode, its failsafe.
    AUTOPILOT = M.MAV_AUTOPILOT_GENERIC

    def _custom_mode(self) -> tuple[int, bool]:
        """(custom_mode, whether it takes manual input)."""
        return 0, True

    def _in_failsafe(self) -> bool:
        return self.failsafe is not None

    def _heartbeat_message(self, status: int | None = None) -> Any:
        custom, manual = self._custom_mode()
        mode = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if manual:
            mode |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            mode |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if status is None:
            status = (
                M.MAV_STATE_CRITICAL
                if self._in_failsafe()
                else (M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY)
            )
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_GROUND_ROVER, self.AUTOPILOT, mode, custom, status, 3
        )

    def _measure_utilisation(self, now: float) -> None:
        t0, b0 = self._util
        b = self.conn.mav.total_bytes_sent
        if now - t0 >= 0.5:
            self.tx_bytes_per_s = (b - b0) / (now - t0)
            self.tx_utilisation = c.utilisation(self.tx_bytes_per_s, self.cfg.baud)
            if self._burst_t < t0:  # the streams' share, not a parameter list on request
                self.max_tx_utilisation = max(self.max_tx_utilisation, self.tx_utilisation)
            self._util = (now, b)
