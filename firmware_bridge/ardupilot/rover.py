"""``firmware-bridge --profile ardupilot``: a robot that behaves as stock ArduPilot Rover with
the shipped coopnav.lua and coopnav.param, serving any HAL.

No ArduPilot binary runs on the machines coopnav is built on, so this is the closest
check of the agent's ArduPilot path: each behaviour below follows the ArduPilot source
file named beside it (in the ArduPilot/ardupilot repository), and the script is the
shipped one, run in Lua 5.4 (``host.ScriptHost``).

- HEARTBEAT: ``MAV_AUTOPILOT_ARDUPILOTMEGA``, ``custom_mode`` the Rover mode,
  ``base_mode`` with CUSTOM_MODE_ENABLED, MANUAL_INPUT_ENABLED in the manual modes and
  SAFETY_ARMED when armed; ``system_status`` CRITICAL in failsafe, ACTIVE armed, STANDBY
  (Rover/GCS_Mavlink.cpp).
- Streams at the parameter file's SR2_* rates (1 Hz for ATTITUDE in EXTRA1 and for
  DISTANCE_SENSOR in EXTRA3, SERVO_OUTPUT_RAW in RC_CHAN; LOCAL_POSITION_NED off) until
  MAV_CMD_SET_MESSAGE_INTERVAL asks for another (GCS_Common.cpp,
  GCS_MAVLink_Parameters.cpp and Rover/GCS_Mavlink.cpp's stream lists).
- The range sensor as proximity: DISTANCE_SENSOR in eight 45° sectors, orientation
  0-7, id PROXIMITY_SENSOR_ID_START + sector, an empty sector reading exactly
  ``max_distance``, a sector never seen not sent (GCS_Common.cpp, send_proximity).
  OBSTACLE_DISTANCE is never sent (AP_Proximity_MAV.cpp only receives it).
- MANUAL_CONTROL only from SYSID_MYGCS, as RC overrides of the steering and throttle
  channels (Rover/GCS_Mavlink.cpp handle_manual_control_axes, GCS_Common.cpp
  manual_override), driving only in MANUAL, ACRO or STEERING (Rover/mode_manual.cpp).
  An override lapses after RC_OVERRIDE_TIME, but with no receiver the last value stays
  the input (RC_Channel.cpp).
- The throttle failsafe: no new RC input for RC_FS_TIMEOUT (Rover/radio.cpp), the GCS
  failsafe: no heartbeat from SYSID_MYGCS for FS_GCS_TIMEOUT (Rover/Rover.cpp
  gcs_failsafe_check); either acts after FS_TIMEOUT with FS_ACTION (2: HOLD), clearing
  the RC overrides, not while in HOLD, and disarms only for FS_ACTION 5 (Terminate)
  (Rover/failsafe.cpp failsafe_trigger). So an agent must keep RC input valid (neutral
  MANUAL_CONTROL) before it selects MANUAL, or the failsafe that held since boot acts at
  once.
- Arming and mode commands from any system (GCS_Common.cpp), MAV_CMD_DO_SET_MODE with
  a custom mode.
- Parameters with ArduPilot's own types (INT8, INT16, INT32, REAL32, the value sent as
  a float) in a list of a Rover's length, about 1000, sent at most 5 a call, with at most
  20 PARAM_REQUEST_READs queued (GCS_Param.cpp); an unknown name is not answered.
- SETUP_SIGNING installs the key and signs from then on (GCS_Signing.cpp).
- The script: the CN_* parameters, LIGHT, CN_WHY/CN_STEER/CN_THR, its deadman and
  heartbeat failsafe. ``script=False`` is the same Rover without it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from coopnav.core.types import ActuatorCommand, SensorFrame
from coopnav.hal.mavlink import contract as c
from coopnav.hal.registry import OpenRobot
from firmware_bridge.ardupilot.params import (
    INT_RANGES,
    RADIO_MAX,
    RADIO_MIN,
    RADIO_TRIM,
    REAL32,
    rover_parameters,
)
from firmware_bridge.ardupilot.vehicle import ScriptVehicle
from firmware_bridge.bridge import Bridge, BridgeConfig

log = logging.getLogger(__name__)
M = c.M

PROXIMITY_SENSOR_ID_START = 10  # AP_Proximity: DISTANCE_SENSOR ids of the sectors
PARAMS_PER_CALL = 5  # GCS_Param.cpp: parameters sent per call of the queue
PARAM_QUEUE = 20  # GCS_Param.cpp: queued PARAM_REQUEST_READs
STEER_CH, THROTTLE_CH = 1, 3
# FS_ACTION (Rover/failsafe.cpp FailsafeAction): 1 RTL, 3 SmartRTL and 4 SmartRTL_Hold
# fall through to HOLD without a position (a companion-driven rover has none), 2 HOLD,
# 5 Terminate disarms, 0 nothing.
FS_HOLD_ACTIONS = {1, 2, 3, 4}
FS_TERMINATE = 5


class ArduPilotRover(ScriptVehicle, Bridge):
    """Stock Rover with (or without) coopnav.lua, serving ``robot`` over MAVLink."""

    def __init__(
        self,
        robot: OpenRobot,
        robot_id: int,
        cfg: BridgeConfig,
        *,
        script: bool = True,
        new_names: bool = False,
    ) -> None:
        self.new_names = new_names
        self.types: dict[str, int] = {}
        self._vlock = threading.RLock()
        super().__init__(robot, robot_id, cfg)
        self.mode = int(self.params["INITIAL_MODE"])
        self._boot = time.monotonic()
        self.overrides: dict[int, tuple[int, float]] = {}  # channel → (pwm, when)
        self.radio_in: dict[int, int] = {STEER_CH: RADIO_TRIM, THROTTLE_CH: RADIO_TRIM}
        self.last_rc_ms = -math.inf
        self.gcs_seen_ms = 0.0
        self.fs_bits: set[str] = set()
        self.fs_start_ms = 0.0
        self.fs_triggered = False
        self.intervals: dict[int, float] = {  # message id → Hz, the SR2_* streams
            M.MAVLINK_MSG_ID_ATTITUDE: self.params["SR2_EXTRA1"],
            M.MAVLINK_MSG_ID_DISTANCE_SENSOR: self.params["SR2_EXTRA3"],
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.params["SR2_RC_CHAN"],
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.params["SR2_POSITION"],
        }
        self._param_out: list[str] = []  # a PARAM_REQUEST_LIST's names still to go out
        self._read_queue: list[str] = []  # PARAM_REQUEST_READs still to answer
        self._reads = 0
        self._sectors_seen: set[int] = set()
        self._preset = self._script_values()
        self.host = None
        if script:
            from firmware_bridge.ardupilot.host import ScriptHost

            self.host = ScriptHost(self)

    # -- parameters ----------------------------------------------------------
    def _initial_params(self, given: dict[str, float]) -> dict[str, float]:
        table = rover_parameters(self.new_names)
        for name, value in given.items():
            if name not in table:
                raise ValueError(f"unknown parameter {name!r} of the ardupilot profile")
            table[name] = (value, table[name][1])
        self.types = {n: t for n, (_, t) in table.items()}
        return {n: float(v) for n, (v, _) in table.items()}

    def _script_values(self) -> dict[str, float]:
        """The CN_* values a user sets once the script has made them (docs/ardupilot.md):
        the robot's place, limits and team, and the photodiodes on pins 13-16."""
        values = self._robot_values() | {"LGT_N": 4.0}
        values |= {f"LGT_PIN{k}": 12.0 + k for k in range(1, 5)}
        return {c.SCRIPT_PREFIX + k: v for k, v in values.items()}

    def _gcs_sysid(self) -> int:
        return int(self.params.get("MAV_GCS_SYSID", self.params.get("SYSID_MYGCS", 255)))

    def _param_value(self, name: str) -> Any:
        names = list(self.params)
        return M.MAVLink_param_value_message(
            name.encode(),
            self.params[name],
            self.types.get(name, REAL32),
            len(names),
            names.index(name),
        )

    # -- the vehicle -----------------------------------------------------------
    def _disarm_vehicle(self, why: str) -> None:
        if self.armed:
            self.events["disarmed"] += 1
            log.info("robot %d: disarmed (%s)", self.robot_id, why)
        self.armed = False
        self._update_outputs()

    def _update_outputs(self, force: bool = False) -> None:
        """What the motors get: MANUAL/ACRO/STEERING and armed drive from the channels'
        inputs (an override, or the last one when it lapsed with no receiver), anything
        else stops (Rover/mode_manual.cpp, mode_hold.cpp)."""
        with self._vlock:
            if not self.armed:
                cmd, why = ActuatorCommand.stop(), c.APPLIED_DISARMED
            elif self.mode not in c.ROVER_DRIVING_MODES:  # HOLD and the rest stop it here
                cmd = ActuatorCommand.stop()
                why = c.APPLIED_FAILSAFE if self.fs_triggered else c.APPLIED_COMMAND
            else:
                lim = self.hal.limits
                steer = (self.radio_in[STEER_CH] - RADIO_TRIM) / (RADIO_MAX - RADIO_TRIM)
                thr = (self.radio_in[THROTTLE_CH] - RADIO_TRIM) / (RADIO_MAX - RADIO_TRIM)
                steer, thr = max(-1.0, min(1.0, steer)), max(-1.0, min(1.0, thr))
                cmd = ActuatorCommand(-steer * lim.steering_limit_rad, thr * lim.max_drive_force_n)
                why = c.APPLIED_COMMAND
            if force or cmd != self.cmd or why != self.why:  # a command is applied as it comes
                self.cmd, self.why = cmd, why
                self._apply(cmd, why)

    def _set(self, cmd: ActuatorCommand, why: int) -> None:  # no APPLIED on Rover's link
        self.cmd, self.why = cmd, why
        self._apply(cmd, why)

    # -- the link --------------------------------------------------------------
    def _handle(self, msg: Any, kind: str) -> None:
        src = msg.get_srcSystem()
        gcs = src == self._gcs_sysid()
        if self.host is not None and msg.get_msgId() in self.host.rx_ids:
            from firmware_bridge.ardupilot.host import message_struct

            self.host.deliver(message_struct(msg), 1, self.millis())
        with self._vlock:
            if kind == "HEARTBEAT":
                if gcs:
                    self.gcs_seen_ms = self.millis()
                    self.ctrl_hb_t = time.monotonic()
            elif kind == "MANUAL_CONTROL":
                self._manual_control_ap(msg, gcs)
            elif kind == "COMMAND_LONG":
                self._command_ap(msg)
            elif kind == "PARAM_REQUEST_LIST":
                if msg.target_system in (0, self.sysid):
                    self._burst_t = time.monotonic()
                    self._param_out = list(self.params)
            elif kind == "PARAM_REQUEST_READ":
                self._param_read_ap(msg)
            elif kind == "PARAM_SET":
                self._param_set_ap(msg)
            elif kind == "SETUP_SIGNING":
                self._setup_signing(msg)
            elif kind == "DEBUG_VECT" and gcs:
                self._telemetry(msg)  # the agent's state, for a simulated world's report

    def _manual_control_ap(self, msg: Any, gcs: bool) -> None:
        if msg.target != self.sysid:
            self.dropped["wrong_target"] += 1
            return
        if not gcs:  # GCS_Common.cpp: only from SYSID_MYGCS, silently
            self.dropped["wrong_sysid"] += 1
            return
        now = time.monotonic()
        self.cmd_t = now
        self.controller_seen = True
        self.events["commands"] += 1

        def pwm(v: int) -> int:  # manual_override(c, value, 1000, 2000): -1000..1000 → min..max
            return round(
                RADIO_MIN + (RADIO_MAX - RADIO_MIN) * (max(-1000, min(1000, v)) + 1000) / 2000
            )

        for ch, v in ((STEER_CH, msg.y), (THROTTLE_CH, msg.z)):
            self.overrides[ch] = (pwm(v), now)
            self.radio_in[ch] = pwm(v)
        self.last_rc_ms = self.millis()
        self._update_outputs(force=True)

    def _command_ap(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        cmd = msg.command
        result = M.MAV_RESULT_UNSUPPORTED
        if not all(math.isfinite(v) for v in (msg.param1, msg.param2)):
            result = M.MAV_RESULT_DENIED  # a mode or message id of NaN or infinity: refused
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                if not self.armed:
                    self.events["armed"] += 1
                self.armed = True
                self.controller_seen = True
                result = M.MAV_RESULT_ACCEPTED
            else:
                self._disarm_vehicle(f"command from system {msg.get_srcSystem()}")
                result = M.MAV_RESULT_ACCEPTED
            self._update_outputs()
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            ok = int(msg.param1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            ok = ok and self.set_mode(int(msg.param2), f"system {msg.get_srcSystem()}")
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, us = int(msg.param1), float(msg.param2)
            if msg_id in self.intervals:  # the streams this robot has
                self.intervals[msg_id] = 0.0 if us < 0 else (1e6 / us if us > 0 else 1.0)
                self.events["message_interval"] += 1
                result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_FAILED
        self.send(M.MAVLink_command_ack_message(cmd, result))

    def _param_read_ap(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        if len(self._read_queue) >= PARAM_QUEUE:
            self.dropped["param_queue_full"] += 1
            return
        name = self._param_asked(msg)  # GCS_Param.cpp: a name not found is not answered
        if name is not None:
            self._reads += 1
            self._read_queue.append(name)

    def _param_set_ap(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        name = c.param_id(msg)
        if name not in self.params or not math.isfinite(msg.param_value):
            self.dropped["unknown_param"] += 1
            return
        value = float(msg.param_value)
        kind = self.types[name]
        if kind != REAL32:  # an integer parameter keeps its type's range (AP_Param)
            lo, hi = INT_RANGES[kind]
            value = float(min(hi, max(lo, round(value))))
        self.params[name] = value
        self.events["param_set"] += 1
        self.send(self._param_value(name))

    def _setup_signing(self, msg: Any) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        key = bytes(msg.secret_key)
        self.events["setup_signing"] += 1
        if not any(key):
            log.info("robot %d: signing switched off", self.robot_id)
            return
        if self.signing is None:
            self.signing = c.SigningCounters()
        self.key = key
        c.harden_signing(self.conn, key, self.signing)
        log.info("robot %d: signing key installed", self.robot_id)

    # -- the HAL loop ----------------------------------------------------------
    AUTOPILOT = M.MAV_AUTOPILOT_ARDUPILOTMEGA

    def _custom_mode(self) -> tuple[int, bool]:
        return self.mode, self.mode in c.ROVER_DRIVING_MODES

    def _in_failsafe(self) -> bool:
        return bool(self.fs_bits)

    def _stream(self, frame: SensorFrame, now: float) -> None:
        t_ms = int(self.millis()) & 0xFFFFFFFF
        out: list[Any] = []
        if self._due_now("heartbeat", 1.0, now):
            out.append(self._heartbeat_message())
        if self._due_now("util", 1.0, now):
            self._measure_utilisation(now)
        rate = self.intervals.get
        if self._due_now("range", rate(M.MAVLINK_MSG_ID_DISTANCE_SENSOR, 0.0), now):
            out += self._proximity(frame, t_ms)
        if self._due_now("servo", rate(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 0.0), now):
            out.append(self._servo_output(t_ms))
        pos_hz = rate(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0.0)
        if frame.position_m is not None and self._due_now("pos", pos_hz, now):
            x, y = frame.position_m
            out.append(M.MAVLink_local_position_ned_message(t_ms, y, x, 0.0, 0.0, 0.0, 0.0))
        if self._due_now("attitude", rate(M.MAVLINK_MSG_ID_ATTITUDE, 0.0), now):
            out.append(
                M.MAVLink_attitude_message(t_ms, 0.0, 0.0, c.yaw_to_ned(frame.yaw_rad), 0, 0, 0)
            )
        with self._vlock:
            for _ in range(PARAMS_PER_CALL):
                queue = self._read_queue or self._param_out
                if not queue:
                    break
                out.append(self._param_value(queue.pop(0)))
        self.send_batch(out)

    def _proximity(self, frame: SensorFrame, t_ms: int) -> list[Any]:
        """The scan as AP_Proximity's eight 45° sectors: the nearest reading in each, an
        empty sector exactly max_distance, a sector never seen not sent."""
        reach = self.hal.range_reach_m or 1.5
        reach_cm = round(reach * 100.0)
        frd = -np.asarray(frame.scan.angles_rad)
        sector = np.round(np.degrees(frd) / 45.0).astype(int) % 8
        out = []
        for k in range(8):
            r = np.asarray(frame.scan.ranges_m)[sector == k]
            r = r[~np.isnan(r)]
            if r.size == 0:
                if k not in self._sectors_seen:
                    continue
                cm = reach_cm
            else:
                self._sectors_seen.add(k)
                nearest = float(r.min())
                cm = reach_cm if nearest >= reach else max(1, round(nearest * 100.0))
            out.append(
                M.MAVLink_distance_sensor_message(
                    t_ms,
                    1,
                    reach_cm,
                    cm,
                    M.MAV_DISTANCE_SENSOR_LASER,
                    PROXIMITY_SENSOR_ID_START + k,
                    k,
                    0,
                )
            )
        return out

    def _servo_output(self, t_ms: int) -> Any:
        """SERVO_OUTPUT_RAW: SERVO1 steering, SERVO3 throttle (PWM), the others at trim."""
        steer = self.output_scaled(26) / 4500.0
        thr = self.output_scaled(70) / 100.0
        pwm = [RADIO_TRIM] * 8
        pwm[0] = round(RADIO_TRIM + steer * (RADIO_MAX - RADIO_TRIM))
        pwm[2] = round(RADIO_TRIM + thr * (RADIO_MAX - RADIO_TRIM))
        return M.MAVLink_servo_output_raw_message(t_ms * 1000 & 0xFFFFFFFF, 0, *pwm)

    def _failsafes(self, now: float) -> None:
        """Rover's own failsafes (Rover/radio.cpp, Rover.cpp, failsafe.cpp), then the
        script's cycle."""
        with self._vlock:
            p, ms = self.params, self.millis()
            bits = set()
            if p["FS_THR_ENABLE"] and ms - self.last_rc_ms > 1000 * p["RC_FS_TIMEOUT"]:
                bits.add("Radio")
            gcs_seen = self.gcs_seen_ms
            if p["FS_GCS_ENABLE"] and gcs_seen > 0 and ms - gcs_seen > 1000 * p["FS_GCS_TIMEOUT"]:
                bits.add("GCS")
            if bits and not self.fs_bits:
                self.fs_start_ms = ms
            if self.fs_triggered and not bits:
                self.fs_triggered = False
                self.events["failsafe_cleared"] += 1
            self.fs_bits = bits
            if (
                bits
                and not self.fs_triggered
                and ms - self.fs_start_ms > 1000 * p["FS_TIMEOUT"]
                and self.mode != c.ROVER_HOLD
            ):
                self.fs_triggered = True
                self.events["rover_failsafe"] += 1
                self.send_text(4, f"{', '.join(sorted(bits))} Failsafe")
                self.overrides.clear()
                action = int(p["FS_ACTION"])
                if action in FS_HOLD_ACTIONS:
                    self.set_mode(c.ROVER_HOLD, "failsafe")
                elif action == FS_TERMINATE:
                    self._disarm_vehicle("failsafe, FS_ACTION 5")
            # An override lapses after RC_OVERRIDE_TIME; with no receiver its value stays.
            for ch, (_pwm, t) in list(self.overrides.items()):
                if now - t > p["RC_OVERRIDE_TIME"]:
                    del self.overrides[ch]
        if self.host is not None:
            self.host.step()
        self._update_outputs()

    def status(self) -> dict[str, Any]:
        out = super().status()
        out |= {
            "profile": "ardupilot",
            "script": self.host is not None,
            "mode": self.mode,
            "param_reads": self._reads,
            "message_rates_hz": {str(k): round(v, 2) for k, v in self.intervals.items()},
        }
        return out
