"""Check a MAVLink endpoint against coopnav's robot contract (docs/mavlink.md).

    python -m firmware_bridge.conformance --device CONN [--baud B] [--signing-key FILE]
                                          [--sysid N] [--json]

What a user runs against their own robot's firmware (or ``firmware-bridge``)
before an agent drives it. The suite acts as the robot's controller (system
id ``CTRL_SYSID``, 255 by default) and checks, in order: the heartbeat, the
sensor streams and their rates, the link budget, the parameter protocol,
arming, the response to MANUAL_CONTROL, the deadman, that commands from
another system id are ignored, MAVLink 2 signing (with a key: unsigned,
forged and far-future-timestamp packets), and the heartbeat-loss failsafe.
The robot drives during the command checks: run it on blocks or in open space.

Any autopilot: what the robot drives with is judged by the contract's
``APPLIED`` where the robot sends it, else by the standard SERVO_OUTPUT_RAW
(the throttle output's PWM against its trim). Parameter types are checked
only for the contract's own parameters. On stock ArduPilot Rover (from the
heartbeat's autopilot field) the suite does what the agent does: asks for the
streams with MAV_CMD_SET_MESSAGE_INTERVAL, reads the coopnav script's CN_*
parameters by name and selects MANUAL before arming; a Rover without the
script fails on one line that says so. A check that cannot be judged (no
APPLIED and no SERVO_OUTPUT_RAW, say) is reported as such, never passed.

Prints a table (PASS, FAIL, skip: not asked for, UNJUDGED: could not be
judged); exits 0 only when every check asked for passed, 1 otherwise, 2 for
bad options.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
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


class Suite:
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

    # -- the checks ----------------------------------------------------------
    def run(self) -> list[Check]:
        t0 = time.monotonic()
        self.pump(OBSERVE_S)
        if not self._heartbeat(t0):
            for name in (
                "streams",
                "link budget",
                "parameters",
                "arming",
                "command response",
                "deadman",
                "foreign commands",
                "signing",
                "heartbeat failsafe",
            ):
                self.add(name, False, "not run: no heartbeat")
            return self.checks
        if self.ardupilot and not self._ardupilot_setup():
            for name in ("streams", "link budget", "parameters", "arming", "command response"):
                self.add(name, False, "not run: no coopnav script")
            for name in ("deadman", "foreign commands", "signing", "heartbeat failsafe"):
                self.add(name, False, "not run: no coopnav script")
            return self.checks
        if self.ardupilot:
            t0 = time.monotonic()
            self.pump(OBSERVE_S)  # the streams at the rates asked for
        self._streams(t0)
        self._budget(t0)
        self._parameters()
        if self._arming():
            self._command_response()
            self._deadman()
            self._foreign()
            self._signing()
            self._failsafe()
        else:
            for name in ("command response", "deadman", "foreign commands", "signing"):
                self.add(name, False, "not run: the robot did not arm")
            self._failsafe()
        self.send(
            M.MAVLink_command_long_message(
                self.target, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        return self.checks

    def _ardupilot_setup(self) -> bool:
        """What an agent does with stock Rover: the script's parameters by name, the
        throttle output's channel and trim, the streams asked for, RC input kept valid.
        False (with the failing check) when the coopnav script is not running."""
        names = ["CN_DEADMAN_S", "CN_HB_LOSS_S", *c.GCS_SYSID_PARAMS]
        names += [f"SERVO{k}_FUNCTION" for k in range(1, 9)]
        self._read_by_name(names)
        light = self.seen.times.get("NAMED_VALUE_FLOAT LIGHT")
        if "CN_DEADMAN_S" not in self.params and not light:
            self.add("coopnav script", False, NO_SCRIPT)
            return False
        self.add(
            "coopnav script",
            "CN_DEADMAN_S" in self.params and bool(light),
            "CN_* parameters and the LIGHT stream present"
            if light and "CN_DEADMAN_S" in self.params
            else ("no LIGHT stream" if not light else "no CN_DEADMAN_S parameter"),
        )
        for k in range(1, 9):
            if self.params.get(f"SERVO{k}_FUNCTION", (0,))[0] == 70:  # k_throttle
                self.throttle_ch = k
        self._read_by_name([f"SERVO{self.throttle_ch}_TRIM"])
        self.throttle_trim = int(self.params.get(f"SERVO{self.throttle_ch}_TRIM", (1500,))[0])
        for msg_id, hz in ((30, 20.0), (132, 5.0), (36, 10.0)):
            self._command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        self.neutral = True
        return True

    def _read_by_name(self, names: list[str]) -> None:
        for _ in range(2):
            missing = [n for n in names if n not in self.params]
            for i in range(0, len(missing), 5):
                batch = missing[i : i + 5]
                for n in batch:
                    self.send(M.MAVLink_param_request_read_message(self.target, 1, n.encode(), -1))
                self.pump(0.5, lambda b=batch: all(n in self.params for n in b))

    def _command_long(self, command: int, *params: float) -> int | None:
        args = [*params, *([0.0] * (7 - len(params)))]
        for _ in range(3):
            self.acks.pop(command, None)
            self.send(M.MAVLink_command_long_message(self.target, 1, command, 0, *args))
            if self.pump(1.0, lambda: command in self.acks):
                return self.acks[command]
        return None

    def _heartbeat(self, t0: float) -> bool:
        hb = self.seen.last.get("HEARTBEAT")
        if hb is None:
            who = "any ground rover" if self.target is None else f"system {self.target}"
            return self.add("heartbeat", False, f"no heartbeat from {who} in {OBSERVE_S:g} s")
        self.ardupilot = c.autopilot_of(hb) == "ardupilot"
        rate = self.rate("HEARTBEAT", t0)
        ok = hb.type == M.MAV_TYPE_GROUND_ROVER and hb.get_srcComponent() == 1
        ok = ok and 0.5 <= rate <= 2.0
        return self.add(
            "heartbeat",
            ok,
            f"system {self.target} component {hb.get_srcComponent()}, MAV_TYPE {hb.type} "
            f"(need {M.MAV_TYPE_GROUND_ROVER}, component 1), {rate:.2f} Hz (need ~1 Hz)",
        )

    def _streams(self, t0: float) -> None:
        att = self.rate("ATTITUDE", t0)
        od, ds = self.rate("OBSTACLE_DISTANCE", t0), self.rate("DISTANCE_SENSOR", t0)
        light = max(
            self.rate(f"DEBUG_VECT {c.LIGHT_NAME}", t0), self.rate("NAMED_VALUE_FLOAT LIGHT", t0)
        )
        problems = []
        if att < 5.0:
            problems.append(f"ATTITUDE at {att:.1f} Hz (need >= 5)")
        if max(od, ds) < 2.0:
            problems.append("no range stream (OBSTACLE_DISTANCE or DISTANCE_SENSOR) at >= 2 Hz")
        if self.seen.zero_ranges:
            problems.append(f"{self.seen.zero_ranges} range readings of 0 cm (use max + 1)")
        od_msg = self.seen.last.get("OBSTACLE_DISTANCE")
        placed = {M.MAV_FRAME_BODY_FRD, *c.NORTH_ALIGNED_FRAMES}
        if od_msg is not None and od_msg.frame not in placed:
            problems.append(
                f"OBSTACLE_DISTANCE frame {od_msg.frame} (need MAV_FRAME_BODY_FRD, or a "
                "north-aligned MAV_FRAME_GLOBAL / MAV_FRAME_LOCAL_NED)"
            )
        if light <= 0.0:
            problems.append("no light stream (DEBUG_VECT or NAMED_VALUE_FLOAT LIGHT)")
        self.add(
            "streams",
            not problems,
            "; ".join(problems)
            or f"ATTITUDE {att:.1f} Hz, range {max(od, ds):.1f} Hz "
            f"({'OBSTACLE_DISTANCE' if od >= ds else 'DISTANCE_SENSOR'}), light {light:.1f} Hz",
        )

    def _budget(self, t0: float) -> None:
        elapsed = time.monotonic() - t0
        bps = self.seen.bytes / max(elapsed, 1e-9)
        use = c.utilisation(bps, self.baud)
        self.add(
            "link budget",
            use <= 1.0 - c.SPARE,
            f"{bps:.0f} B/s from the robot: {100 * use:.0f}% of {self.baud} baud "
            f"(need <= {100 * (1 - c.SPARE):.0f}%)",
        )

    def _contract_names(self) -> dict[str, str]:
        """The contract's parameters as this robot names them (the script's CN_* on
        ArduPilot, where CTRL_SYSID is SYSID_MYGCS)."""
        if not self.ardupilot:
            return {p.name: p.name for p in c.PARAMS}
        return {c.script_param(n): n for n in c.SCRIPT_PARAMS}

    def _parameters(self) -> None:
        problems = []
        own = self._contract_names()
        deadman = "CN_DEADMAN_S" if self.ardupilot else "DEADMAN_S"
        if self.ardupilot:  # about 1000 parameters: read by name, as the agent does
            self._read_by_name(list(own))
            count = len(own)
            missing = [n for n in ("CN_DEADMAN_S", "CN_HB_LOSS_S") if n not in self.params]
            if not any(n in self.params for n in c.GCS_SYSID_PARAMS):
                missing.append(" or ".join(c.GCS_SYSID_PARAMS))
        else:
            self.send(M.MAVLink_param_request_list_message(self.target, 1))

            def counted() -> bool:
                return bool(self.params) and len(self.params) >= next(iter(self.params.values()))[2]

            self.pump(3.0, counted)
            if not self.params:
                self.add("parameters", False, "no PARAM_VALUE answered PARAM_REQUEST_LIST in 3 s")
                return
            count = next(iter(self.params.values()))[2]
            if len(self.params) < count:
                problems.append(f"{len(self.params)} of {count} parameters listed")
            missing = [n for n in REQUIRED_PARAMS if n not in self.params]
        bad_type = sorted(
            n for n, v in self.params.items() if n in own and v[1] != M.MAV_PARAM_TYPE_REAL32
        )
        if bad_type:
            problems.append(f"not MAV_PARAM_TYPE_REAL32: {', '.join(bad_type)}")
        if missing:
            problems.append(f"missing {', '.join(missing)}")
        if deadman in self.params:
            value = self.params.pop(deadman)[0]
            self.send(M.MAVLink_param_request_read_message(self.target, 1, deadman.encode(), -1))
            if not self.pump(1.0, lambda: deadman in self.params):
                problems.append(f"PARAM_REQUEST_READ {deadman}: no answer")
            self.params.pop(deadman, None)
            self.send(
                M.MAVLink_param_set_message(
                    self.target, 1, deadman.encode(), value, M.MAV_PARAM_TYPE_REAL32
                )
            )
            if not self.pump(1.0, lambda: deadman in self.params):
                problems.append(f"PARAM_SET {deadman}: no PARAM_VALUE answered")
                self.params[deadman] = (value, M.MAV_PARAM_TYPE_REAL32, count, -1)
        checked = sum(1 for n in self.params if n in own)
        self.add(
            "parameters",
            not problems,
            "; ".join(problems)
            or f"{checked} of the contract's parameters, all REAL32; read and set work",
        )

    def _arming(self) -> bool:
        if self.ardupilot:
            result = self._command_long(M.MAV_CMD_DO_SET_MODE, 1, c.ROVER_MANUAL)
            t = time.monotonic()
            in_manual = self.pump(
                2.0,
                lambda: (
                    self.seen.times["HEARTBEAT"][-1] > t
                    and self.seen.last["HEARTBEAT"].custom_mode == c.ROVER_MANUAL
                ),
            )
            if result != M.MAV_RESULT_ACCEPTED or not in_manual:
                return self.add("arming", False, f"MAV_CMD_DO_SET_MODE MANUAL answered {result}")
        cmd = M.MAV_CMD_COMPONENT_ARM_DISARM
        self.acks.pop(cmd, None)
        self.send(M.MAVLink_command_long_message(self.target, 1, cmd, 0, 1, 0, 0, 0, 0, 0, 0))
        self.pump(1.5, lambda: cmd in self.acks)
        result = self.acks.get(cmd)
        armed_hb = lambda: bool(  # noqa: E731
            self.seen.last.get("HEARTBEAT")
            and self.seen.last["HEARTBEAT"].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        )
        t = time.monotonic()
        self.pump(2.0, lambda: armed_hb() and self.seen.times["HEARTBEAT"][-1] > t)
        self.neutral = False  # from here on the suite's own commands keep RC input valid
        if result != M.MAV_RESULT_ACCEPTED:
            return self.add("arming", False, f"arm command answered {result} (need ACCEPTED 0)")
        return self.add(
            "arming",
            armed_hb(),
            "ACK ACCEPTED, heartbeat shows armed"
            if armed_hb()
            else "ACK ACCEPTED, but the heartbeat does not show MAV_MODE_FLAG_SAFETY_ARMED",
        )

    def _command_response(self) -> None:
        t = time.monotonic()
        self.command(300, 1.0)
        drives = self.drives_after(t)
        if drives is None:
            self.unjudged("command response")
            return
        moved = [ts for ts, driving in drives if driving]
        self.add(
            "command response",
            bool(moved),
            f"drive applied {1e3 * (moved[0] - t):.0f} ms after the first command "
            f"({self.judged_by()})"
            if moved
            else f"MANUAL_CONTROL z=300 for 1 s: {self.judged_by()} shows no drive",
        )

    def _deadman_limit(self) -> float:
        name = "CN_DEADMAN_S" if self.ardupilot else "DEADMAN_S"
        return min(self.params.get(name, (c.DEFAULT_DEADMAN_S,))[0], CONTRACT_MAX_DEADMAN_S)

    def _deadman(self) -> None:
        t_last = self.command(300, 0.5)
        limit = self._deadman_limit()
        if self.drives_after(0.0) is None:
            self.unjudged("deadman")
            return
        # SERVO_OUTPUT_RAW comes at its own rate: a stop is seen up to one period late.
        late = 0.1 if self.judged_by() == "APPLIED" else 0.1 + 1.0 / 10.0

        def stopped() -> bool:
            return any(not driving for _, driving in self.drives_after(t_last) or [])

        self.pump(limit + 1.0, stopped)
        stops = [ts for ts, driving in self.drives_after(t_last) or [] if not driving]
        if not stops:
            self.add("deadman", False, f"still driving {limit + 1.0:.1f} s after the last command")
            return
        dt = stops[0] - t_last
        self.add(
            "deadman",
            dt <= limit + late,
            f"drive 0 {1e3 * dt:.0f} ms after the last command (deadman {limit:g} s, "
            f"contract <= {CONTRACT_MAX_DEADMAN_S:g} s; {self.judged_by()})",
        )

    def _foreign(self) -> None:
        self.command(0, 0.2)  # stopped by the controller itself first
        self.pump(0.3)
        t = time.monotonic()
        self.command(300, 0.5, sysid=77)
        self.pump(0.3)
        drives = self.drives_after(t)
        if drives is None:
            self.unjudged("foreign commands")
            return
        driven = [ts for ts, driving in drives if driving]
        self.add(
            "foreign commands",
            not driven,
            "MANUAL_CONTROL from system 77 ignored"
            if not driven
            else "MANUAL_CONTROL from system 77 was applied (only CTRL_SYSID may command)",
        )

    def _signing(self) -> None:
        if self.key is None:
            self.add("signing", None, "not checked: no --signing-key")
            return
        if self.drives_after(0.0) is None:
            self.unjudged("signing")
            return

        def drove(since: float) -> bool:
            return any(driving for _, driving in self.drives_after(since) or [])

        problems = []
        self.pump(0.3)
        t = time.monotonic()
        self.command(300, 0.4, pack=self._packer(None))  # unsigned
        if drove(t):
            problems.append("an unsigned command was applied")
        far_future = c.signing_now() + 100 * 365 * 86400 * 100_000
        self.pump(0.3)
        t = time.monotonic()
        self.command(300, 0.4, pack=self._packer(None, os.urandom(32), far_future))  # forged
        if drove(t):
            problems.append("a forged command (another key, a far-future timestamp) was applied")
        # The real controller still commands.
        t = time.monotonic()
        self.command(300, 0.6)
        if not drove(t):
            problems.append("after a forged far-future packet, signed commands are refused")
        self.command(0, 0.2)
        self.add(
            "signing",
            not problems,
            "; ".join(problems)
            or "unsigned and forged commands refused; a forged far-future timestamp did not "
            "lock the controller out",
        )

    def _failsafe(self) -> None:
        limit = self.params.get("CN_HB_LOSS_S" if self.ardupilot else "HB_LOSS_S", (1.5,))[0]
        self.heartbeats = False
        self.neutral = False
        t = self.last_hb_sent
        try:

            def failed() -> bool:
                if any(a[3] == c.APPLIED_FAILSAFE for a in self.applied_after(t)):
                    return True
                key = f"NAMED_VALUE_FLOAT {c.WHY_NAME}"
                why = self.seen.last.get(key)
                if why is not None and self.seen.times[key][-1] > t and why.value == 2:
                    return True  # the ArduPilot script's failsafe (CN_WHY)
                hb = self.seen.last.get("HEARTBEAT")
                return bool(
                    hb is not None
                    and self.seen.times["HEARTBEAT"][-1] > t
                    and (
                        not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
                        or hb.system_status == M.MAV_STATE_CRITICAL
                    )
                )

            ok = self.pump(limit + 2.5, failed)
            dt = time.monotonic() - t
            # Seen from APPLIED or CN_WHY at once; from the 1 Hz heartbeat up to 1 s late.
            said = bool(self.seen.applied) or f"NAMED_VALUE_FLOAT {c.WHY_NAME}" in self.seen.last
            ok = ok and dt <= limit + (0.5 if said else 1.5)
        finally:
            self.heartbeats = True
        driving = [ts for ts, d in self.drives_after(t + limit + 0.2) or [] if d]
        self.add(
            "heartbeat failsafe",
            ok and not driving,
            f"stopped and disarmed {dt:.2f} s after our last heartbeat (HB_LOSS_S {limit:g})"
            if ok
            else f"still armed {dt:.1f} s after our last heartbeat (HB_LOSS_S {limit:g})",
        )


def table(checks: list[Check]) -> str:
    width = max(len(ch.name) for ch in checks)
    rows = [f"{'check':<{width}}  result    detail", f"{'-' * width}  --------  ------"]
    for ch in checks:
        verdict = (
            "skip"
            if ch.passed is None
            else "UNJUDGED"
            if ch.passed == UNJUDGED
            else ("PASS" if ch.passed else "FAIL")
        )
        rows.append(f"{ch.name:<{width}}  {verdict:<8}  {ch.detail}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m firmware_bridge.conformance", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--device", required=True, help="serial port, udpin:, udpout: or tcp:")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate; the link budget's")
    ap.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file")
    ap.add_argument("--sysid", type=int, help="the robot's system id (default: the first rover)")
    ap.add_argument("--controller-sysid", type=int, default=c.DEFAULT_CONTROLLER_SYSID)
    ap.add_argument("--json", action="store_true", help="also print the checks as one JSON line")
    args = ap.parse_args(argv)
    try:
        key = c.read_signing_key(args.signing_key) if args.signing_key else None
        suite = Suite(args.device, args.baud, key, args.sysid, args.controller_sysid)
    except (c.SigningKeyError, c.NoSuchDeviceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        checks = suite.run()
    finally:
        suite.conn.close()
    print(table(checks))
    failed = [ch.name for ch in checks if ch.passed is False]
    unjudged = [ch.name for ch in checks if ch.passed == UNJUDGED]
    passed = sum(1 for ch in checks if ch.passed is True)
    asked = sum(1 for ch in checks if ch.passed is not None)
    verdict = "FAIL" if failed else ("INCOMPLETE" if unjudged else "PASS")
    print(
        f"\n{verdict}: {passed} of {asked} checks passed"
        + (f"; failed: {', '.join(failed)}" if failed else "")
        + (f"; not judged: {', '.join(unjudged)}" if unjudged else "")
    )
    no_script = next((ch for ch in checks if ch.name == "coopnav script" and not ch.passed), None)
    if no_script is not None:
        print(f"error: {no_script.detail}", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                {"passed": not failed and not unjudged, "checks": [ch.__dict__ for ch in checks]}
            )
        )
    return 1 if failed or unjudged else 0


if __name__ == "__main__":
    sys.exit(main())
