"""How the ``mavlink`` backend connects to its robot: the robot's heartbeat (a ground
rover, signing as this agent expects), then one of two paths, chosen from the
heartbeat's autopilot field (``autopilot`` in the configuration overrides it):

- the contract's (docs/mavlink.md): every parameter, the list and then what went
  missing by index;
- stock ArduPilot Rover with the coopnav script (docs/ardupilot.md): only the
  parameters the agent needs, by name (Rover has about 1000, and GCS_Param.cpp
  sends a list at most 5 a call), the GCS system id checked, and the streams asked
  for with MAV_CMD_SET_MESSAGE_INTERVAL (Rover's defaults are 1 Hz);

and the first ATTITUDE and range reading. A part of ``MavlinkHAL``
(coopnav.hal.mavlink.mavlink): it uses the backend's link (``_send``, ``_pump``)
and fields."""

from __future__ import annotations

import logging
import math
import time

from coopnav.hal.base import ActuatorLimits
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig

log = logging.getLogger("coopnav.hal.mavlink.mavlink")
M = c.M

PARAM_BATCH = 5  # PARAM_REQUEST_READs in flight at once (ArduPilot queues 20)


class ConnectPath:
    """The connection steps of ``MavlinkHAL``."""

    def _connect(self, cfg: MavlinkHALConfig) -> None:
        where = c.describe(cfg.device)
        end = time.monotonic() + cfg.connect_timeout_s
        self._pump(end, lambda: self._robot_hb is not None)
        if self._robot_hb is None:
            raise self._no_heartbeat(where, cfg.connect_timeout_s)
        hb = self._robot_hb
        if self.key is None and not self.replay and hb.get_header().incompat_flags & 1:
            raise c.SignatureRejectedError(
                f"{where}: robot {self.target} signs its packets (MAVLink 2 signing) and "
                "refuses unsigned ones: give this agent its key with --signing-key "
                "(coopnav-signing-setup installs one)"
            )
        if hb.type != M.MAV_TYPE_GROUND_ROVER:
            raise c.WrongVehicleError(
                f"{where}: system {self.target} is MAV_TYPE {hb.type}, not a ground rover "
                f"(MAV_TYPE_GROUND_ROVER = {M.MAV_TYPE_GROUND_ROVER})"
            )
        self.autopilot = c.autopilot_of(hb) if cfg.autopilot == "auto" else cfg.autopilot
        if self.autopilot == "ardupilot":
            self._connect_ardupilot(end, where)
        else:
            self._fetch_params(end, where)
        self._pump(end, lambda: self._attitude is not None and self._has_scan())
        if self._attitude is None or not self._has_scan():
            raise c.NoHeartbeatError(
                f"{where}: robot {self.target} sends heartbeats but no "
                f"{'ATTITUDE' if self._attitude is None else 'range sensor'} stream within "
                f"{cfg.connect_timeout_s:g} s"
            )
        self._new_attitude = True  # the first frame is read by the first read()
        self._limits_from_params()

    def _limits_from_params(self) -> None:
        p = self.params
        steer, drive = p.get("STEER_LIM_DEG", 0.0), p.get("DRIVE_MAX_N", 0.0)
        if steer > 0 and drive > 0:
            self.limits = ActuatorLimits(math.radians(steer), drive)
        if p.get("RNG_MAX_M", 0.0) > 0:
            self.range_reach_m = p["RNG_MAX_M"]

    def _no_heartbeat(self, where: str, timeout_s: float) -> c.MavlinkError:
        s = self.signing
        if s is not None and (s.forged or s.replayed or s.stale_stream):
            return c.SignatureRejectedError(
                f"{where}: {s.forged + s.replayed + s.stale_stream} packets arrived whose "
                "MAVLink 2 signature does not verify with --signing-key: do both ends use "
                "the same key?"
            )
        if s is not None and s.unsigned:
            return c.SignatureRejectedError(
                f"{where}: {s.unsigned} unsigned packets arrived and were refused: the robot "
                "does not sign (give it the same --signing-key)"
            )
        other = self._other_vehicle
        if other is not None:
            return c.WrongVehicleError(
                f"{where}: system {other.get_srcSystem()} (MAV_TYPE {other.type}) answers, "
                f"not robot system {self.target}: check --robot or --robot-sysid"
            )
        return c.NoHeartbeatError(
            f"{where}: no heartbeat from robot system {self.target} within {timeout_s:g} s "
            "(is the robot powered, the port and baud right, its firmware sending MAVLink 2?)"
        )

    def _fetch_params(self, end: float, where: str) -> None:
        """Every parameter the robot has: the list, then what went missing by index."""
        if self.replay:
            return  # the log's PARAM_VALUEs are taken as they come
        self._send(M.MAVLink_param_request_list_message(self.target, c.ROBOT_COMPONENT))

        def complete() -> bool:
            return self.param_count is not None and len(self._param_indices) >= self.param_count

        self._pump(min(end, time.monotonic() + 2.0), complete)
        for _attempt in range(3):
            if complete() or self.param_count is None:
                break
            for i in sorted(set(range(self.param_count)) - self._param_indices):
                self._send(
                    M.MAVLink_param_request_read_message(self.target, c.ROBOT_COMPONENT, b"", i)
                )
            self._pump(min(end, time.monotonic() + 1.0), complete)
        if self.param_count is None:
            log.info("%s: the robot answered no PARAM_REQUEST_LIST", where)
        elif not complete():
            log.warning(
                "%s: %d of %d parameters read", where, len(self._param_indices), self.param_count
            )

    def _connect_ardupilot(self, end: float, where: str) -> None:
        """Stock Rover with the coopnav script: the parameters the agent needs, by name
        (the script's under CN_, stored under the contract's names too), the GCS system id
        checked, and the streams asked for at the agent's rates."""
        if self.replay:
            return
        script = [c.script_param(n) for n in c.SCRIPT_PARAMS]
        self._read_params_by_name([*c.GCS_SYSID_PARAMS, *script], end)
        gcs = next(
            (
                (n, self.param_reads[n])
                for n in c.GCS_SYSID_PARAMS
                if self.param_reads[n] is not None
            ),
            None,
        )
        if gcs is not None and int(gcs[1]) != self.cfg.sysid:  # type: ignore[arg-type]
            raise c.MavlinkError(
                f"{where}: robot {self.target} takes MANUAL_CONTROL only from {gcs[0]} = "
                f"{gcs[1]:g}, and this agent is system {self.cfg.sysid}: set {gcs[0]} to "
                f"{self.cfg.sysid} on the robot, or give the agent sysid = {gcs[1]:g}"
            )
        if all(self.param_reads[n] is None for n in script):
            log.warning(
                "%s: robot %d has none of the coopnav script's CN_* parameters: is "
                "coopnav.lua installed and SCR_ENABLE = 1 (docs/ardupilot.md)?",
                where,
                self.target,
            )
        cfg = self.cfg
        for msg_id, hz in (
            (M.MAVLINK_MSG_ID_ATTITUDE, cfg.attitude_hz),
            (M.MAVLINK_MSG_ID_DISTANCE_SENSOR, cfg.range_hz),
            (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, cfg.position_hz),
        ):
            interval = round(1e6 / hz) if hz > 0 else -1  # -1: stop sending it
            result = self._command(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), float(interval))
            if result != M.MAV_RESULT_ACCEPTED:
                log.warning(
                    "%s: robot %d answered %s to SET_MESSAGE_INTERVAL for message %d",
                    where,
                    self.target,
                    result,
                    msg_id,
                )

    def _read_params_by_name(self, names: list[str], end: float) -> None:
        """PARAM_REQUEST_READ by name, a few in flight at once, with retries; what the
        robot does not have stays None in ``param_reads``."""
        for n in names:
            self.param_reads.setdefault(n, None)
        for attempt in range(3):
            missing = [n for n in names if self.param_reads[n] is None]
            for i in range(0, len(missing), PARAM_BATCH):
                batch = missing[i : i + PARAM_BATCH]
                for n in batch:
                    self._send(
                        M.MAVLink_param_request_read_message(
                            self.target, c.ROBOT_COMPONENT, n.encode(), -1
                        )
                    )
                wait = 0.5 if attempt == 0 else 0.25
                self._pump(
                    min(end, time.monotonic() + wait),
                    lambda b=batch: all(self.param_reads[n] is not None for n in b),
                )

    def _has_scan(self) -> bool:
        return self._scan is not None or bool(self._rangers)
