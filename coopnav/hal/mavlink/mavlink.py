"""The ``mavlink`` HAL backend: a robot reached over a MAVLink 2 link (pymavlink).

The agent's end of the contract in docs/mavlink.md. ``configure()`` opens the
link, waits for the robot's heartbeat (a ground rover), reads its parameters
(its place on the payload, limits, range reach, team size) and its first
sensor frame. ``activate()`` arms the robot. ``read()`` waits for the robot's
next ATTITUDE (the frame marker) and returns it with the latest range scan
(OBSTACLE_DISTANCE, or the DISTANCE_SENSOR of each fixed ranger or proximity
sector), light and position; ``write()`` sends MANUAL_CONTROL. Heartbeats go
out at 1 Hz from the control loop, so a controller that hangs stops its
robot's heartbeat too.

Two paths, chosen from the heartbeat's autopilot field (``autopilot`` in the
configuration overrides it): the contract's (docs/mavlink.md) and stock
ArduPilot Rover with the coopnav script (docs/ardupilot.md); both are
coopnav.hal.mavlink.connect.

Arming, for every firmware: the agent arms once, at start, and never undoes a
disarm or mode change it did not cause (coopnav.hal.mavlink.arming).

Staleness windows follow the rates the robot really sends (three periods of
each stream, measured), not fixed numbers.

Link loss: no frame for ``link_timeout_s`` (a serial port that vanished is
reopened meanwhile) or no heartbeat for ``heartbeat_timeout_s`` raises
``LinkLostError`` (after a silence, counted from when the robot's packets came
again: a robot that restarted streams before its first heartbeat reaches us);
the robot's own deadman stops it long before. A recorded ``.tlog`` given as
the device replays the robot's side of the link as fast as it is read, on the
log's clock; commands go nowhere.

Single-threaded: every packet is read in the caller's thread, inside ``read()``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import time
from collections import Counter, deque
from typing import Any

from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import (
    REFERENCE_LIMITS,
    ActuatorCommand,
    EndOfRun,
    HalError,
    LinkLostError,
    RobotHAL,
    SensorFrame,
)
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.arming import ArmingPolicy
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.connect import ConnectPath
from coopnav.hal.mavlink.rates import RateMeter
from coopnav.hal.mavlink.streams import FRESH_S, RobotStreams
from coopnav.hal.mavlink.tlog import Tlog

log = logging.getLogger(__name__)
M = c.M


class LogEnded(EndOfRun):
    """A replayed log has no more frames."""


class RobotPoweredOff(EndOfRun):
    """The robot said it is shutting down (heartbeat ``MAV_STATE_POWEROFF``): a normal end,
    as when a world server ends a simulated robot's run."""


class MavlinkHAL(ConnectPath, ArmingPolicy, RobotStreams, RobotHAL):
    """A robot over its MAVLink link. Its connection (the contract's path and the
    ArduPilot path) is coopnav.hal.mavlink.connect; its arming policy (arm once, hold
    on a disarm or mode change it did not cause) coopnav.hal.mavlink.arming; what its
    streams say, as they arrive, coopnav.hal.mavlink.streams."""

    def __init__(self, config: MavlinkHALConfig, robot_id: int = 0) -> None:
        super().__init__(REFERENCE_LIMITS, None)
        self.cfg = config
        self.robot_id = robot_id
        self.target = config.robot_sysid or c.robot_sysid(robot_id)
        self.replay = c.is_log(config.device)
        self.key = c.read_signing_key(config.signing_key) if config.signing_key else None
        self.signing = c.SigningCounters() if self.key else None
        self.dropped: Counter[str] = Counter()
        self.params: dict[str, float] = {}
        self.param_count: int | None = None
        self._param_indices: set[int] = set()
        self.conn: Any = None
        self.tlog = Tlog(config.tlog) if config.tlog else None
        self.frames = 0
        self.reconnects = 0
        self._closed_counters: dict[str, Any] = {}
        self._attitude: Any = None
        self._new_attitude = False
        self._scan: RangeScan | None = None
        self._scan_t = -math.inf
        self._rangers: dict[int, tuple[float, float, float, float]] = {}  # id → (a, r, t, reach)
        self._light: tuple[LightReading | None, float] = (None, -math.inf)
        self._position: tuple[tuple[float, float] | None, float] = (None, -math.inf)
        self._robot_hb_t = -math.inf
        self._robot_hb: Any = None
        # When the robot's packets last came, and when they came again after a silence
        # longer than the heartbeat timeout (a robot that restarted, a link back): the
        # heartbeat's age counts from then at the earliest.
        self._robot_rx_t = -math.inf
        self._link_back_t = -math.inf
        self._other_vehicle: Any = None
        self._next_hb = 0.0
        self._next_arm = 0.0
        self._next_telemetry = 0.0
        self._next_neutral = 0.0
        self._acks: dict[int, int] = {}
        self._clock = 0.0  # the log's clock, in replay
        self._powered_off = False
        self._inbox: deque[Any] = deque()
        self.autopilot: str | None = None  # "contract" | "ardupilot", from the heartbeat
        self.rates = RateMeter()
        self.events: Counter[str] = Counter()
        # Why the agent is not commanding the robot (a disarm or mode change it did not
        # cause), or None; and whether that was the robot's own link failsafe.
        self.hold: str | None = None
        self._hold_failsafe = False
        self._rearming = False
        self._watch_arming = True
        self._mode: int | None = None  # the robot's mode while the agent commands it
        self._robot_why: int | None = None  # APPLIED z / CN_WHY: why the robot applies
        self.param_reads: dict[str, float | None] = {}  # by-name reads (ArduPilot path)

    @property
    def yaw_ned_rad(self) -> float:
        """The robot's yaw (NED, radians) in the latest ATTITUDE it sent."""
        return self._attitude.yaw

    # -- clock ---------------------------------------------------------------
    def now_s(self) -> float:
        return self._clock if self.replay else time.monotonic()

    # -- link ----------------------------------------------------------------
    def _open(self) -> None:
        self.conn = c.open_connection(
            self.cfg.device,
            baud=self.cfg.baud,
            source_system=self.cfg.sysid,
            source_component=c.AGENT_COMPONENT,
        )
        if self.key is not None and not self.replay:
            assert self.signing is not None
            c.harden_signing(self.conn, self.key, self.signing)

    def _send(self, msg: Any) -> None:
        if self.replay or self.conn is None:
            return
        try:
            self.conn.mav.send(msg)
        except OSError as exc:
            self.dropped["send_failed"] += 1
            raise LinkLostError(f"{c.describe(self.cfg.device)}: cannot send: {exc}") from exc
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    def _heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if self.replay:
            return
        if self.autopilot == "ardupilot" and self.state.value != "active":
            self._neutral_if_due(now)
        if now < self._next_hb:
            return
        self._next_hb = now + c.HEARTBEAT_PERIOD_S
        active = self.state.value == "active"
        self._send(
            M.MAVLink_heartbeat_message(
                M.MAV_TYPE_ONBOARD_CONTROLLER,
                M.MAV_AUTOPILOT_INVALID,
                0,
                0,
                M.MAV_STATE_ACTIVE if active else M.MAV_STATE_STANDBY,
                3,
            )
        )

    def _neutral_if_due(self, now: float) -> None:
        """Neutral MANUAL_CONTROL at 10 Hz until the agent commands: Rover's throttle
        failsafe holds while no RC input comes (Rover/radio.cpp), and would put the rover
        back in HOLD as soon as MANUAL is selected (Rover/failsafe.cpp)."""
        if now < self._next_neutral:
            return
        self._next_neutral = now + 0.1
        self._send(M.MAVLink_manual_control_message(self.target, 0, 0, 0, 0, 0))

    def _recv(self, timeout_s: float) -> Any:
        """One packet, or None when nothing came within ``timeout_s``."""
        if self._inbox:
            return self._inbox.popleft()
        conn = self.conn
        if self.replay:
            msg = conn.recv_msg()
            if msg is None:
                raise LogEnded(f"{self.cfg.device}: end of the recorded log")
            self._clock = getattr(msg, "_timestamp", self._clock)
            return msg
        try:
            got = c.read_packets(conn)
            if not got:
                fd = conn.fd if conn.fd is not None else conn.port.fileno()
                select.select([fd], [], [], max(0.0, timeout_s))
                got = c.read_packets(conn)
        except (OSError, ValueError) as exc:  # a serial port that vanished
            self._reopen(exc)
            return None
        self._inbox.extend(got)
        return self._inbox.popleft() if self._inbox else None

    def _reopen(self, exc: BaseException) -> None:
        log.warning("%s: %s; reopening", c.describe(self.cfg.device), exc)
        with contextlib.suppress(Exception):
            self.conn.close()
        time.sleep(0.2)
        try:
            self._open()
            self.reconnects += 1
        except c.NoSuchDeviceError:
            pass

    def _pump(self, deadline: float, done: Any) -> bool:
        """Take packets until ``done()`` or the monotonic clock reaches ``deadline``
        (in replay: until ``done()`` or the log ends)."""
        while not done():
            self._heartbeat_if_due()
            left = deadline - time.monotonic()
            if left <= 0 and not self.replay:
                return False
            msg = self._recv(min(left, 0.1))
            if msg is not None:
                self._take(msg)
        return True

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.dropped["bad_data"] += 1
            return
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())
        src = msg.get_srcSystem()
        if src != self.target:
            if kind == "HEARTBEAT" and msg.type != M.MAV_TYPE_GCS:
                self._other_vehicle = msg
            self.dropped["other_system"] += 1
            return
        mono = time.monotonic()
        if mono - self._robot_rx_t > self.cfg.heartbeat_timeout_s:
            self._link_back_t = mono
        self._robot_rx_t = mono
        self._take_stream(kind, msg, self.now_s())

    # -- lifecycle -------------------------------------------------------------
    def _configure(self) -> None:
        cfg = self.cfg
        self._open()
        try:
            self._connect(cfg)
        except BaseException:
            self._close()
            raise

    def activate(self) -> None:
        if self.state.value == "inactive":
            if self.replay:  # on to where the live agent armed: its first frame is next
                cmd = M.MAV_CMD_COMPONENT_ARM_DISARM
                self._pump(math.inf, lambda: cmd in self._acks)
                self._confirm_armed()
                self._limits_from_params()
            else:
                if self.autopilot == "ardupilot":
                    self._pump(time.monotonic() + 0.3, lambda: False)  # RC input valid first
                    self._set_mode(c.ROVER_MANUAL)
                self._arm()
                self._confirm_armed()
                hb = self._robot_hb
                self._mode = c.ROVER_MANUAL if self.autopilot == "ardupilot" else hb.custom_mode
        super().activate()

    def _close(self) -> None:
        if self.conn is None:
            return
        try:
            if not self.replay and self.state.value != "unconfigured":
                self._send_command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)  # disarm
        except HalError:
            pass
        finally:
            try:
                self.conn.close()
            finally:
                self.conn = None
                if self.tlog is not None:
                    self.tlog.close()

    # -- I/O -------------------------------------------------------------------
    def _read(self) -> SensorFrame:
        cfg = self.cfg
        timeout = self.rates.window("ATTITUDE", cfg.link_timeout_s)
        deadline = time.monotonic() + timeout
        got = self._pump(deadline, lambda: self._new_attitude or self._powered_off)
        if self._powered_off:
            raise RobotPoweredOff(f"robot {self.target} is powering off")
        if not got:
            raise LinkLostError(
                f"{c.describe(cfg.device)}: no sensor frame from robot {self.target} in "
                f"{timeout:g} s"
            )
        heard_since = max(self._robot_hb_t, self._link_back_t)
        if not self.replay and time.monotonic() - heard_since > cfg.heartbeat_timeout_s:
            raise LinkLostError(
                f"{c.describe(cfg.device)}: no heartbeat from robot {self.target} in "
                f"{cfg.heartbeat_timeout_s:g} s"
            )
        self._new_attitude = False
        self.frames += 1
        now = self.now_s()
        att = self._attitude
        light, t_light = self._light
        pos, t_pos = self._position
        self._watch_robot()
        return SensorFrame(
            now,
            self._current_scan(now),
            light if now - t_light <= self.rates.window("LIGHT", FRESH_S) else None,
            c.yaw_from_ned(att.yaw),
            pos if now - t_pos <= FRESH_S else None,
        )

    def _write(self, cmd: ActuatorCommand) -> None:
        if self.conn is None:
            raise LinkLostError("the link is closed")
        if self.hold is not None:  # waiting for the operator: no commands
            self.events["commands_held"] += 1
            self._heartbeat_if_due()
            return
        y, z = c.steering_to_manual(cmd, self.limits)
        self._send(M.MAVLink_manual_control_message(self.target, 0, y, z, 0, 0))
        self._heartbeat_if_due()

    def telemetry(self, output: Any) -> None:
        """The controller's state, for the robot's log and a ground station (rate-limited)."""
        if self.replay or self.cfg.telemetry_hz <= 0 or self.conn is None:
            return
        now = time.monotonic()
        if now < self._next_telemetry:
            return
        self._next_telemetry = now + 1.0 / self.cfg.telemetry_hz
        t_us = int(now * 1e6)
        err = output.heading_error_rad
        obs = output.obstacle
        state = c.STATE_CODES.index(str(output.state)) if str(output.state) in c.STATE_CODES else 0
        self._send(
            M.MAVLink_debug_vect_message(
                c.CTRL_NAME.encode(),
                t_us,
                c.yaw_to_ned(output.theta_social_rad),
                err if err is not None and math.isfinite(err) else math.nan,
                float(state),
            )
        )
        self._send(
            M.MAVLink_debug_vect_message(
                c.OBS_NAME.encode(),
                t_us,
                math.nan if obs is None else obs.d_obs_m,
                math.nan if obs is None else c.yaw_to_ned(obs.theta_obs_rad),
                float(output.message.backtrack_dir),
            )
        )

    def counters(self) -> dict[str, Any]:
        """The link's counters: live while it is open, as they were at close after."""
        link = (
            c.link_counters(self.conn, self.dropped, self.signing)
            if self.conn is not None
            else self._closed_counters
        )
        return {
            "mavlink": {
                "frames": self.frames,
                "reconnects": self.reconnects,
                "autopilot": self.autopilot,
                "hold": self.hold,
                "events": dict(self.events),
                "rates_hz": self.rates.rates_hz(),
            }
            | link
        }

    def close(self) -> None:
        if self.conn is not None:
            self._closed_counters = c.link_counters(self.conn, self.dropped, self.signing)
        super().close()
