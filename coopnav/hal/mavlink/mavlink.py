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
ArduPilot Rover with the coopnav script (docs/ardupilot.md). On ArduPilot the
agent reads only the parameters it needs, by name (Rover has about 1000, and
GCS_Param.cpp sends a list at most 5 a call); asks for its streams with
MAV_CMD_SET_MESSAGE_INTERVAL (Rover's defaults are 1 Hz); and sets MANUAL mode
at start (Rover drives from MANUAL_CONTROL only in MANUAL, ACRO or STEERING).

Arming, for every firmware: the agent arms once, at start. A disarm or mode
change it did not cause (an operator, the firmware's own checks) is never
undone: the agent stops commanding, says why, and waits until the robot is
armed in its mode again. Only after the robot's own link failsafe, and only
with ``rearm_after_failsafe``, does it arm the robot again itself.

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

import numpy as np

from coopnav.core.types import LightReading, Mounting, RangeScan
from coopnav.hal.base import (
    REFERENCE_LIMITS,
    ActuatorCommand,
    ActuatorLimits,
    EndOfRun,
    HalError,
    LinkLostError,
    ReadError,
    RobotHAL,
    SensorFrame,
    mounting_of,
)
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.tlog import Tlog
from coopnav.hal.registry import OpenRobot, RobotContext

log = logging.getLogger(__name__)
M = c.M

FRESH_S = 1.0  # at least: a light or position reading older than this is not used
RANGER_FRESH_S = 0.5  # at least: a fixed ranger silent this long reads NaN
STALE_PERIODS = 3.0  # a stream is stale after this many of its measured periods
MAX_FRESH_S = 5.0
PARAM_BATCH = 5  # PARAM_REQUEST_READs in flight at once (ArduPilot queues 20)
SCRIPT = frozenset(c.SCRIPT_PARAMS)


class RateMeter:
    """Each stream's period as received (a running mean of the gaps between arrivals), for
    staleness windows that follow what the robot really sends."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}
        self._period: dict[str, float] = {}

    def arrived(self, stream: str, t: float) -> None:
        last = self._last.get(stream)
        self._last[stream] = t
        if last is None or t <= last:
            return
        gap = t - last
        old = self._period.get(stream)
        self._period[stream] = gap if old is None else 0.8 * old + 0.2 * gap

    def window(self, stream: str, floor_s: float) -> float:
        """How long a reading of ``stream`` stays usable: three of its periods, at least
        ``floor_s`` and at most MAX_FRESH_S."""
        p = self._period.get(stream)
        return floor_s if p is None else min(MAX_FRESH_S, max(floor_s, STALE_PERIODS * p))

    def rates_hz(self) -> dict[str, float]:
        return {k: round(1.0 / v, 2) for k, v in sorted(self._period.items()) if v > 0}


class LogEnded(EndOfRun):
    """A replayed log has no more frames."""


class RobotPoweredOff(EndOfRun):
    """The robot said it is shutting down (heartbeat ``MAV_STATE_POWEROFF``): a normal end,
    as when a world server ends a simulated robot's run."""


class MavlinkHAL(RobotHAL):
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
        now = self.now_s()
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

    # -- lifecycle -------------------------------------------------------------
    def _configure(self) -> None:
        cfg = self.cfg
        self._open()
        try:
            self._connect(cfg)
        except BaseException:
            self._close()
            raise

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

    def _command(self, command: int, *params: float, wait_s: float = 1.0) -> int | None:
        """COMMAND_LONG to the robot, sent up to three times until acknowledged; the result
        (None: no answer)."""
        for _attempt in range(3):
            self._acks.pop(command, None)
            self._send_command(command, *params)
            self._pump(time.monotonic() + wait_s, lambda: command in self._acks)
            if command in self._acks:
                return self._acks[command]
        return None

    def _confirm_armed(self) -> None:
        """Wait for a heartbeat that shows the robot armed (the one before the arm command
        may still be on its way). A robot whose heartbeat never shows it is not watched for
        disarms (said once)."""

        def armed() -> bool:
            hb = self._robot_hb
            return hb is not None and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

        self._pump(time.monotonic() + 2.5, armed)
        self._watch_arming = armed()
        if not self._watch_arming:
            log.warning(
                "robot %d accepted the arm command but its heartbeat does not show "
                "MAV_MODE_FLAG_SAFETY_ARMED: a disarm by someone else cannot be seen",
                self.target,
            )

    def _set_mode(self, mode: int) -> None:
        """MAV_CMD_DO_SET_MODE with a custom (Rover) mode, confirmed by the heartbeat."""
        where = c.describe(self.cfg.device)
        flag = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        result = self._command(M.MAV_CMD_DO_SET_MODE, flag, float(mode))
        if result != M.MAV_RESULT_ACCEPTED:
            raise c.MavlinkError(
                f"{where}: robot {self.target} refused mode {mode} (MANUAL) (result {result})"
            )
        self._pump(
            time.monotonic() + 2.0,
            lambda: self._robot_hb is not None and self._robot_hb.custom_mode == mode,
        )
        if self._robot_hb is None or self._robot_hb.custom_mode != mode:
            raise c.MavlinkError(f"{where}: robot {self.target} did not change to mode {mode}")
        self.events["mode_set"] += 1

    def _arm(self) -> None:
        where = c.describe(self.cfg.device)
        result = self._command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if result is None:
            raise c.NoHeartbeatError(f"{where}: robot {self.target} did not answer the arm command")
        if result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_UNSUPPORTED):
            raise c.MavlinkError(f"{where}: robot {self.target} refused to arm (result {result})")
        self.events["armed"] += 1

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

    def _watch_robot(self) -> None:
        """A disarm or mode change the agent did not cause puts it on hold: no commands go
        to the robot until it is armed in its mode again. Only the robot's own link
        failsafe, once cleared, is undone by the agent, and only with
        ``rearm_after_failsafe``."""
        hb = self._robot_hb
        if self.replay or hb is None or self.state.value != "active":
            return
        armed = bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) or not self._watch_arming
        in_mode = self._mode is None or hb.custom_mode == self._mode
        # The contract's robot says CRITICAL while its failsafe holds; the ArduPilot script
        # says so in CN_WHY (Rover's own status knows nothing of the script's failsafe).
        in_failsafe = hb.system_status == M.MAV_STATE_CRITICAL or (
            self.autopilot == "ardupilot" and self._robot_why == c.APPLIED_FAILSAFE
        )
        if armed and in_mode:
            if self.hold is not None:
                how = "by this agent after its link failsafe" if self._rearming else "again"
                log.warning("robot %d is armed %s: commanding it again", self.target, how)
                self.events["resumed"] += 1
                self.hold, self._rearming = None, False
            return
        if self.hold is None:
            what = "disarmed" if not armed else f"switched to mode {hb.custom_mode}"
            self._hold_failsafe = in_failsafe
            who = (
                "by its link failsafe"
                if in_failsafe
                else "by someone other than this agent (an operator, or the firmware's own checks)"
            )
            self.hold = f"robot {self.target} was {what} {who}"
            then = (
                "this agent arms it again once the failsafe clears"
                if in_failsafe and self.cfg.rearm_after_failsafe
                else "it stays stopped, and this agent sends it no commands until it is "
                "armed in its mode again"
            )
            log.warning("%s: %s", self.hold, then)
            self.events["held"] += 1
        now = time.monotonic()
        if (
            self._hold_failsafe
            and self.cfg.rearm_after_failsafe
            and not in_failsafe
            and now >= self._next_arm
        ):
            self._next_arm = now + 1.0
            self._rearming = True
            self.events["rearm_after_failsafe"] += 1
            if not in_mode and self._mode is not None:
                flag = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                self._send_command(M.MAV_CMD_DO_SET_MODE, flag, float(self._mode))
            if not armed:
                self._send_command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def _send_command(self, command: int, *params: float) -> None:
        """COMMAND_LONG without waiting for its answer (from the control loop)."""
        args = [*params, *([0.0] * (7 - len(params)))]
        self._send(
            M.MAVLink_command_long_message(self.target, c.ROBOT_COMPONENT, command, 0, *args)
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
    yaw0 = c.yaw_from_ned(hal._attitude.yaw)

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
