"""The conformance suite's link to the robot under test, what it has seen of it, and
the verdicts (firmware_bridge.conformance)."""

from __future__ import annotations

import math
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from coopnav.hal.mavlink import contract as c

M = c.M
CONTRACT_MAX_DEADMAN_S = 0.5  # the longest deadman the contract allows
REQUIRED_PARAMS = ("CTRL_SYSID", "DEADMAN_S", "HB_LOSS_S")
OBSERVE_S = 3.0
COMMAND_HZ = 20.0
PWM_MOVING_US = 20  # a throttle output this far from its trim is driving
NO_SCRIPT = (
    "the coopnav script is not running on this ArduPilot robot: no CN_* parameters and no "
    "LIGHT stream (copy coopnav.lua to APM/scripts, set SCR_ENABLE = 1, reboot: "
    "docs/ardupilot.md)"
)
UNJUDGED = "unjudged"


@dataclass
class Check:
    name: str
    passed: bool | str | None  # None: not asked for (skipped); UNJUDGED: could not judge
    detail: str


@dataclass
class Seen:
    """Packets from the robot, by type, with our receipt times."""

    times: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    last: dict[str, Any] = field(default_factory=dict)
    applied: list[tuple[float, float, float, int]] = field(default_factory=list)  # t, s, d, why
    bytes: int = 0
    zero_ranges: int = 0


class SuiteLink:
    """The suite's end of the link: it acts as the robot's controller (heartbeats, and
    neutral MANUAL_CONTROL on ArduPilot), keeps what the robot sends, and sends commands."""

    def __init__(
        self,
        device: str,
        baud: int,
        key: bytes | None,
        sysid: int | None,
        ctrl_sysid: int = c.DEFAULT_CONTROLLER_SYSID,
    ) -> None:
        self.device = device
        self.baud = baud
        self.key = key
        self.target = sysid
        self.ctrl_sysid = ctrl_sysid
        self.conn = c.open_connection(
            device, baud=baud, source_system=ctrl_sysid, source_component=c.AGENT_COMPONENT
        )
        self.signing = c.SigningCounters() if key else None
        if key is not None:
            assert self.signing is not None
            c.harden_signing(self.conn, key, self.signing)
        self.seen = Seen()
        self.params: dict[str, tuple[float, int, int, int]] = {}  # name → value, type, count, i
        self.acks: dict[int, int] = {}
        self.heartbeats = True
        self._next_hb = 0.0
        self.last_hb_sent = -math.inf
        self.checks: list[Check] = []
        self.ardupilot = False  # the robot is stock ArduPilot (from its heartbeat)
        self.servo: list[tuple[float, int]] = []  # (t, throttle PWM) from SERVO_OUTPUT_RAW
        self.throttle_ch, self.throttle_trim = 3, 1500
        self.neutral = False  # send neutral MANUAL_CONTROL with the heartbeats (ArduPilot)
        self._next_neutral = 0.0

    # -- the link ------------------------------------------------------------
    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def pump(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if self.heartbeats and now >= self._next_hb:
                self._next_hb = now + 1.0
                self.last_hb_sent = now
                self.send(
                    M.MAVLink_heartbeat_message(
                        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3
                    )
                )
            if self.neutral and now >= self._next_neutral:
                self._next_neutral = now + 0.1
                self.send(M.MAVLink_manual_control_message(self.target, 0, 0, 0, 0, 0))
            if until is not None and until():
                return True
            if now >= end:
                return False
            msg = self.conn.recv_match(blocking=True, timeout=min(0.02, end - now))
            if msg is not None:
                self._take(msg, time.monotonic())

    def _take(self, msg: Any, t: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.target is None and kind == "HEARTBEAT" and msg.type == M.MAV_TYPE_GROUND_ROVER:
            self.target = msg.get_srcSystem()
        if msg.get_srcSystem() != self.target:
            return
        s = self.seen
        s.bytes += len(msg.get_msgbuf())
        name = kind
        if kind in ("DEBUG_VECT", "NAMED_VALUE_FLOAT"):
            name = f"{kind} {c.debug_name(msg)}"
        s.times[name].append(t)
        s.last[name] = msg
        if name == f"DEBUG_VECT {c.APPLIED_NAME}":
            s.applied.append((t, msg.x, msg.y, int(msg.z)))
        if kind == "SERVO_OUTPUT_RAW":
            pwm = getattr(msg, f"servo{self.throttle_ch}_raw", 0)
            if pwm:
                self.servo.append((t, int(pwm)))
        if kind == "DISTANCE_SENSOR" and msg.current_distance == 0:
            s.zero_ranges += 1
        if kind == "OBSTACLE_DISTANCE" and 0 in msg.distances:
            s.zero_ranges += 1
        if kind == "PARAM_VALUE":
            self.params[c.param_id(msg)] = (
                msg.param_value,
                msg.param_type,
                msg.param_count,
                msg.param_index,
            )
        if kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result

    def rate(self, name: str, since: float) -> float:
        ts = [t for t in self.seen.times.get(name, []) if t >= since]
        if len(ts) < 2:
            return 0.0
        return (len(ts) - 1) / (ts[-1] - ts[0])

    def command(
        self,
        z: int,
        seconds: float,
        sysid: int | None = None,
        pack: Callable[[Any], bytes] | None = None,
    ) -> float:
        """MANUAL_CONTROL with drive ``z`` at 20 Hz for ``seconds`` (from ``sysid``, or packed
        by ``pack`` instead of the link's own signing); the last one's time."""
        t_last = time.monotonic()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = M.MAVLink_manual_control_message(self.target, 0, 0, z, 0, 0)
            if sysid is None and pack is None:
                self.send(msg)
            else:
                self.conn.write((pack or self._packer(sysid))(msg))
            t_last = time.monotonic()
            self.pump(1.0 / COMMAND_HZ)
        return t_last

    def _packer(
        self, sysid: int | None, key: bytes | None = None, timestamp: int = 0
    ) -> Callable[[Any], bytes]:
        """Packs with an encoder of its own: another system id, no signature, or a
        signature with another key and timestamp."""
        mav = M.MAVLink(None, sysid or self.ctrl_sysid, c.AGENT_COMPONENT)
        mav.signing.link_id = self.conn.mav.signing.link_id  # as an attacker copies it
        if key is None and self.key is not None and sysid is not None:
            key, timestamp = self.key, c.signing_now()
        if key is not None:
            mav.signing.secret_key = key
            mav.signing.sign_outgoing = True
            mav.signing.timestamp = timestamp
        return lambda msg: msg.pack(mav)

    def applied_after(self, t: float) -> list[tuple[float, float, float, int]]:
        return [a for a in self.seen.applied if a[0] > t]

    def drives_after(self, t: float) -> list[tuple[float, bool]] | None:
        """(time, driving) of each report of what the robot applies after ``t``: the
        contract's APPLIED where the robot sends it, else SERVO_OUTPUT_RAW's throttle
        output against its trim; None when the robot sends neither."""
        if self.seen.applied:
            return [(a[0], a[2] > 0) for a in self.seen.applied if a[0] > t]
        if self.servo:
            trim = self.throttle_trim
            return [(ts, pwm - trim > PWM_MOVING_US) for ts, pwm in self.servo if ts > t]
        return None

    def judged_by(self) -> str:
        return "APPLIED" if self.seen.applied else "SERVO_OUTPUT_RAW"

    def unjudged(self, name: str) -> bool:
        self.add(
            name,
            UNJUDGED,
            "not judged: the robot sends neither DEBUG_VECT APPLIED nor SERVO_OUTPUT_RAW",
        )
        return False

    def add(self, name: str, passed: bool | None, detail: str) -> bool:
        self.checks.append(Check(name, passed, detail))
        return bool(passed)
