"""The conformance suite's checks against the robot contract (docs/mavlink.md), in the
order they run (firmware_bridge.conformance)."""

from __future__ import annotations

import os
import time

from coopnav.hal.mavlink import contract as c
from firmware_bridge.conformance.link import (
    CONTRACT_MAX_DEADMAN_S,
    NO_SCRIPT,
    OBSERVE_S,
    REQUIRED_PARAMS,
    Check,
    SuiteLink,
)

M = c.M


class Suite(SuiteLink):
    """The whole suite: ``run()`` the checks, in order."""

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
