"""The robot's end of the MAVLink contract: any registered HAL backend, served as firmware.

``Bridge`` serves one robot's HAL (``--hal sim`` reaches a robot of a running
``coopnav-sim world``; ``--hal fake`` is the kinematic test double) over a
MAVLink 2 link, as docs/mavlink.md specifies: HEARTBEAT at 1 Hz as a
``MAV_TYPE_GROUND_ROVER`` (sysid = robot + 1, compid 1) and the sensor streams at
their rates (firmware_bridge.streams); MANUAL_CONTROL from the controller's system
id (``CTRL_SYSID``) only, and only while armed (``ARM_REQUIRE``); arming answered
with COMMAND_ACK; the deadman (no command for ``DEADMAN_S``: drive 0) and the
heartbeat failsafe (no controller heartbeat for ``HB_LOSS_S``: stop and disarm);
MAVLink 2 signing that a forged far-future timestamp cannot lock out; the
parameter protocol (firmware_bridge.params).

Two threads, and a third for a paced HAL: the link thread takes every packet as
it arrives and applies commands at once; the HAL thread sends the streams that
are due, runs the failsafes and writes the current command on the bridge's own
clock, every period (coopnav.pacing's grid), reading an unpaced HAL itself; a
paced HAL (a world's robot) is read by a world thread, which answers each of the
world's frames as it comes. The tlog records every packet in and out, and an
``APPLIED`` DEBUG_VECT for every command written to the HAL with why (command,
deadman, failsafe, disarmed), which the link carries at 1 Hz and on each change.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from coopnav.core.types import ActuatorCommand, MotionState, SensorFrame
from coopnav.hal.base import EndOfRun, HalError
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.tlog import Tlog
from coopnav.hal.registry import OpenRobot
from coopnav.pacing import Pacer
from firmware_bridge.params import ParamTable
from firmware_bridge.streams import StreamSender

log = logging.getLogger(__name__)
M = c.M


class BridgeConfig(BaseModel):
    """The bridge's link and the initial values of its parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    device: str = Field(min_length=1, description="the link: a serial port, udpin:, udpout:, tcp:")
    baud: int = Field(57600, gt=0, le=12_000_000)
    signing_key: Path | None = None
    sysid: int | None = Field(None, ge=1, le=254, description="default: robot number + 1")
    tlog: Path | None = None
    params: dict[str, float] = Field(
        default_factory=dict, description="initial parameter values (CTRL_SYSID, DEADMAN_S...)"
    )


@dataclass
class Telemetry:
    """The controller's state as its agent last sent it (CN_CTRL, CN_OBS)."""

    theta_social_ned: float | None = None
    heading_error: float | None = None
    state: int = 0
    d_obs: float | None = None
    theta_obs_ned: float | None = None
    backtrack_dir: int = -1


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


class Bridge(ParamTable, StreamSender):
    def __init__(self, robot: OpenRobot, robot_id: int, cfg: BridgeConfig) -> None:
        self.robot = robot
        self.hal = robot.hal
        self.robot_id = robot_id
        self.cfg = cfg
        self.sysid = cfg.sysid or c.robot_sysid(robot_id)
        self.key = c.read_signing_key(cfg.signing_key) if cfg.signing_key else None
        self.signing = c.SigningCounters() if self.key else None
        self.params = self._initial_params(cfg.params)
        self.dropped: Counter[str] = Counter()
        self.events: Counter[str] = Counter()
        self.tlog = Tlog(cfg.tlog) if cfg.tlog else None
        self._log_mav = M.MAVLink(None, self.sysid, c.ROBOT_COMPONENT)  # the record's own
        self._send_lock = threading.Lock()  # every use of the connection, in and out
        self._hal_lock = threading.Lock()
        self._stop = threading.Event()
        self.armed = False
        self.failsafe: str | None = None
        self.cmd = ActuatorCommand.stop()
        self.why = c.APPLIED_DISARMED
        self.cmd_t = -math.inf  # when the last accepted command arrived (monotonic)
        self.ctrl_hb_t = -math.inf
        self.controller_seen = False
        self.telemetry = Telemetry()
        self.frame: SensorFrame | None = None
        self._world_error: BaseException | None = None
        self.layout: c.ScanLayout | None = None
        self._due: dict[str, float] = {}
        self._util: tuple[float, int] = (time.monotonic(), 0)
        self.tx_bytes_per_s = 0.0
        self.tx_utilisation = 0.0
        self.max_tx_utilisation = 0.0  # of the streams, over 1 s windows
        self._burst_t = -math.inf  # when a parameter list was last asked for
        self.predicted_utilisation: float | None = None
        self._boot = time.monotonic()
        self.conn = c.open_connection(
            cfg.device, baud=cfg.baud, source_system=self.sysid, source_component=c.ROBOT_COMPONENT
        )
        if self.key is not None:
            assert self.signing is not None
            c.harden_signing(self.conn, self.key, self.signing)

    # -- sending -------------------------------------------------------------
    def send(self, msg: Any) -> None:
        with self._send_lock:
            try:
                self.conn.mav.send(msg)
            except OSError:
                self.dropped["send_failed"] += 1
                return
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    def send_batch(self, msgs: list[Any]) -> None:
        """A frame's messages in one write; recorded as sent when the write began."""
        if not msgs:
            return
        with self._send_lock:
            data = c.pack_batch(self.conn, msgs)
            t = time.time()
            try:
                self.conn.write(data)
            except OSError:
                self.dropped["send_failed"] += len(msgs)
                return
        if self.tlog is not None:
            for msg in msgs:
                self.tlog.write(msg.get_msgbuf(), t)

    def _record_applied(self, cmd: ActuatorCommand, why: int) -> None:
        if self.tlog is None:
            return
        t = time.time()
        msg = M.MAVLink_debug_vect_message(
            c.APPLIED_NAME.encode(),
            int(t * 1e6),
            cmd.steering_rad,
            cmd.drive_force_n,
            float(why),
        )
        with self._send_lock:
            buf = msg.pack(self._log_mav)
        self.tlog.write(buf, t)

    def _apply(self, cmd: ActuatorCommand, why: int) -> None:
        with self._hal_lock:
            try:
                sent = self.hal.write(cmd)
            except HalError as exc:
                self.dropped["hal_write_failed"] += 1
                log.warning("robot %d: command not applied: %s", self.robot_id, exc)
                return
        self._record_applied(sent, why)

    def _set(self, cmd: ActuatorCommand, why: int) -> None:
        changed = why != self.why
        self.cmd, self.why = cmd, why
        self._apply(cmd, why)
        if changed:  # at once when the reason changes (a ground station sees the deadman act)
            self.send(self._applied_message())

    def _applied_message(self) -> Any:
        """What the robot drives with, and why."""
        return M.MAVLink_debug_vect_message(
            c.APPLIED_NAME.encode(),
            int((time.monotonic() - self._boot) * 1e6),
            self.cmd.steering_rad,
            self.cmd.drive_force_n,
            float(self.why),
        )

    # -- the link thread -----------------------------------------------------
    def _link_loop(self) -> None:
        conn = self.conn
        fd = conn.fd if conn.fd is not None else conn.port.fileno()
        while not self._stop.is_set():
            try:
                # pymavlink's connection is not thread-safe: a UDP server's read adds to the
                # set of clients that a write in the HAL thread is going through.
                with self._send_lock:
                    got = c.read_packets(conn)
                if not got:
                    select.select([fd], [], [], 0.05)
                    continue
            except (OSError, ValueError) as exc:
                if self._stop.is_set():
                    return
                self.events["link_error"] += 1
                log.warning("robot %d: link error: %s", self.robot_id, exc)
                time.sleep(0.05)
                continue
            for msg in got:
                try:
                    self._take(msg)
                except Exception:  # a malformed packet must never stop the robot's link
                    self.dropped["handler_error"] += 1
                    log.exception("robot %d: packet handling failed", self.robot_id)

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.dropped["bad_data"] += 1
            return
        t_in = time.time()
        try:
            self._handle(msg, kind)
        finally:
            if self.tlog is not None:
                self.tlog.write(msg.get_msgbuf(), t_in)

    def _handle(self, msg: Any, kind: str) -> None:
        src = msg.get_srcSystem()
        ctrl = src == int(self.params["CTRL_SYSID"])
        now = time.monotonic()
        if kind == "HEARTBEAT":
            if ctrl:
                self.ctrl_hb_t = now
                if self.failsafe is not None:
                    self.events["failsafe_cleared"] += 1
                    log.info("robot %d: controller heartbeat back", self.robot_id)
                    self.failsafe = None
        elif kind == "MANUAL_CONTROL":
            self._manual_control(msg, ctrl, now)
        elif kind == "COMMAND_LONG":
            self._command(msg, ctrl)
        elif kind == "PARAM_REQUEST_LIST":
            if msg.target_system in (0, self.sysid):
                self._burst_t = now
                for name in list(self.params):
                    self.send(self._param_value(name))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind == "DEBUG_VECT" and ctrl:
            self._telemetry(msg)

    def _manual_control(self, msg: Any, ctrl: bool, now: float) -> None:
        if msg.target != self.sysid:
            self.dropped["wrong_target"] += 1
            return
        if not ctrl:
            self.dropped["wrong_sysid"] += 1
            return
        if self.failsafe is not None:
            self.dropped["in_failsafe"] += 1
            return
        if self.params["ARM_REQUIRE"] >= 0.5 and not self.armed:
            self.dropped["disarmed"] += 1
            return
        self.controller_seen = True
        self.cmd_t = now
        self.events["commands"] += 1
        self._set(c.manual_to_command(msg.y, msg.z, self.hal.limits), c.APPLIED_COMMAND)

    def _command(self, msg: Any, ctrl: bool) -> None:
        if msg.target_system != self.sysid:
            return
        result = M.MAV_RESULT_UNSUPPORTED
        if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not ctrl:
                result = M.MAV_RESULT_DENIED
                self.dropped["arm_wrong_sysid"] += 1
            elif msg.param1 >= 0.5:
                if self.failsafe is not None:
                    result = M.MAV_RESULT_TEMPORARILY_REJECTED
                else:
                    if not self.armed:
                        self.events["armed"] += 1
                    self.armed = True
                    self.controller_seen = True
                    self.ctrl_hb_t = max(self.ctrl_hb_t, time.monotonic())
                    result = M.MAV_RESULT_ACCEPTED
            else:
                self._disarm("disarm command")
                result = M.MAV_RESULT_ACCEPTED
        self.send(M.MAVLink_command_ack_message(msg.command, result))

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.events["disarmed"] += 1
            log.info("robot %d: disarmed (%s)", self.robot_id, why)
        self.armed = False
        self._set(ActuatorCommand.stop(), c.APPLIED_DISARMED)

    def _telemetry(self, msg: Any) -> None:
        name = c.debug_name(msg)
        t = self.telemetry
        if name == c.CTRL_NAME:
            t.theta_social_ned, t.heading_error = _finite(msg.x), _finite(msg.y)
            t.state = int(msg.z) if 0 <= msg.z < len(c.STATE_CODES) else 0
        elif name == c.OBS_NAME:
            t.d_obs, t.theta_obs_ned = _finite(msg.x), _finite(msg.y)
            t.backtrack_dir = 1 if msg.z > 0 else -1

    # -- the HAL thread ------------------------------------------------------
    def _failsafes(self, now: float) -> None:
        p = self.params
        if self.failsafe is None and self.controller_seen and now - self.ctrl_hb_t > p["HB_LOSS_S"]:
            self.failsafe = f"no controller heartbeat for {p['HB_LOSS_S']:g} s"
            self.events["heartbeat_failsafe"] += 1
            log.warning("robot %d: failsafe: %s; stopped", self.robot_id, self.failsafe)
            self.armed = False
            self._set(ActuatorCommand.stop(), c.APPLIED_FAILSAFE)
            return
        if self.cmd.drive_force_n != 0.0 and now - self.cmd_t > p["DEADMAN_S"]:
            self.events["deadman"] += 1
            log.info("robot %d: deadman: no command for %g s", self.robot_id, p["DEADMAN_S"])
            self._set(ActuatorCommand(self.cmd.steering_rad, 0.0), c.APPLIED_DEADMAN)

    def _report(self) -> None:
        """Tell the world what the robot's controller did (``--hal sim``), from its agent's
        telemetry; the report is what makes a world server count the robot as answering."""
        if self.robot.report is None or self.frame is None:
            return
        from coopnav.transport.world_messages import TickReport

        t = self.telemetry
        social = (
            c.yaw_from_ned(t.theta_social_ned)
            if t.theta_social_ned is not None
            else self.frame.yaw_rad
        )
        light = self.frame.light
        report = TickReport.model_construct(
            d_obs_m=t.d_obs,
            theta_obs_rad=None if t.theta_obs_ned is None else c.yaw_from_ned(t.theta_obs_ned),
            light_bearing_rad=None if light is None else light.bearing_rad,
            theta_social_rad=social,
            state=MotionState(c.STATE_CODES[t.state]),
            backtrack_dir=t.backtrack_dir,
            heading_error_rad=t.heading_error,
            heard=[],
        )
        self.robot.report(report, None)

    def _hal_loop(self, period_s: float) -> str:
        """Until stopped (the reason) or the HAL's run ends (``EndOfRun``): the streams
        and failsafes on the bridge's own clock, every ``period_s``. A HAL that is not
        paced is read here; a paced one (a world's robot) by ``_world_loop``."""
        paced = self.robot.paced
        if paced:
            self.frame = self.hal.read()  # the robot as it stands before the world starts
            world = threading.Thread(target=self._world_loop, name="world", daemon=True)
            world.start()
        pacer = Pacer(period_s)
        while not self._stop.is_set():
            if self._world_error is not None:
                raise self._world_error
            if not paced:
                self.frame = self.hal.read()
            now = time.monotonic()
            assert self.frame is not None
            self._stream(self.frame, now)
            self._failsafes(now)
            pacer.wait(self._stop.wait)
        return "stopped"

    def _world_loop(self) -> None:
        """A paced HAL's frames: each answered with the command the robot holds and a
        report, once the controller is up. The world counts the robot as joined from its
        first report, so its start waits for every robot's controller; meanwhile the
        streams go on with the last frame, and the agent sees a robot standing still."""
        try:
            while not self._stop.is_set() and not self.controller_seen:
                self._stop.wait(0.02)
            while not self._stop.is_set():
                self._apply(self.cmd, self.why)  # the world's tick needs its act
                self._report()
                self.frame = self.hal.read()
        except BaseException as exc:  # the run ended or the world was lost: tell run()
            self._world_error = exc

    # -- running -------------------------------------------------------------
    def run(self) -> str:
        """Serve until ``stop()`` or the HAL's run ends; the reason."""
        self.hal.activate()
        link = threading.Thread(target=self._link_loop, name="mavlink-link", daemon=True)
        link.start()
        try:
            return self._hal_loop(self.robot.period_s)
        except EndOfRun as exc:
            self._power_off()
            return str(exc)
        finally:
            self._stop.set()
            link.join(timeout=2.0)

    def _power_off(self) -> None:
        """The robot is going away (its world ended the run): say so, as firmware does on
        shutdown, so its agent stops cleanly instead of waiting for a lost link."""
        self.armed = False
        for _ in range(3):
            self.send(self._heartbeat_message(M.MAV_STATE_POWEROFF))
            time.sleep(0.05)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(HalError):
            self.hal.safe_stop()
        self._record_applied(ActuatorCommand.stop(), c.APPLIED_DISARMED)
        try:
            self.conn.close()
        finally:
            if self.tlog is not None:
                self.tlog.close()

    def status(self) -> dict[str, Any]:
        return {
            "sysid": self.sysid,
            "armed": self.armed,
            "failsafe": self.failsafe,
            "events": dict(self.events),
            "link": c.link_counters(self.conn, self.dropped, self.signing)
            | {
                "tx_bytes_per_s": round(self.tx_bytes_per_s, 1),
                "tx_utilisation": round(self.tx_utilisation, 4),
                "max_tx_utilisation": round(self.max_tx_utilisation, 4),
                "predicted_utilisation": None
                if self.predicted_utilisation is None
                else round(self.predicted_utilisation, 4),
                "baud": self.cfg.baud,
            },
        }
