"""The Vehicle the coopnav script's bindings reach (firmware_bridge.ardupilot.host): the
clock, parameters, the photodiodes' analog pins, NAMED_VALUE_FLOAT and STATUSTEXT,
the GCS's last heartbeat, arming, modes, RC overrides and the servo outputs, as
ArduPilot's scripting bindings give them (libraries/AP_Scripting/docs/docs.lua).
A part of ``ArduPilotRover`` (firmware_bridge.ardupilot.rover): it uses the Rover's
state and its lock."""

from __future__ import annotations

import logging
import math
import time

from coopnav.hal.mavlink import contract as c
from firmware_bridge.ardupilot.params import REAL32

log = logging.getLogger("firmware_bridge.ardupilot.rover")
M = c.M
MODES = {0, 1, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 15, 16}  # Rover/mode.h Mode::Number


class ScriptVehicle:
    """What the script's bindings call on ``ArduPilotRover``."""

    def millis(self) -> float:
        return (time.monotonic() - self._boot) * 1000.0

    def param_get(self, name: str) -> float | None:
        return self.params.get(name)

    def param_add(self, name: str, default: float) -> None:
        with self._vlock:
            if name not in self.params:
                self.params[name] = float(self._preset.get(name, default))
                self.types[name] = REAL32

    def analog_voltage(self, pin: int) -> float | None:
        """Four photodiodes on pins 13-16 (front, right, back, left), each a cosine
        response to the light of up to 3.3 V."""
        if not 13 <= pin <= 16:
            return None
        light = self.frame.light if self.frame is not None else None
        if light is None:
            return 0.0
        frd = -light.bearing_rad
        angle = math.radians(90.0 * (pin - 13))
        return 3.3 * min(1.0, light.intensity) * max(0.0, math.cos(frd - angle))

    def send_named_float(self, name: str, value: float) -> None:
        self.send(M.MAVLink_named_value_float_message(int(self.millis()), name.encode(), value))

    def send_text(self, severity: int, text: str) -> None:
        self.send(M.MAVLink_statustext_message(severity, text.encode()[:50]))
        log.info("robot %d: %s", self.robot_id, text)

    def gcs_last_seen_ms(self) -> float:
        return self.gcs_seen_ms

    def is_armed(self) -> bool:
        return self.armed

    def disarm(self) -> bool:
        with self._vlock:
            self._disarm_vehicle("the script")
        return True

    def get_mode(self) -> int:
        return self.mode

    def set_mode(self, mode: int, reason: str = "the script") -> bool:
        if mode not in MODES:
            return False
        with self._vlock:
            if mode != self.mode:
                self.events[f"mode_{mode}"] += 1
                log.info("robot %d: mode %d (%s)", self.robot_id, mode, reason)
            self.mode = mode
            self._update_outputs()
        return True

    def rc_override(self, channel: int, pwm: int) -> None:
        with self._vlock:
            self.overrides[channel] = (pwm, time.monotonic())
            self.radio_in[channel] = pwm
            self.last_rc_ms = self.millis()
            self._update_outputs()

    def rc_channels(self) -> int:
        return 16

    def output_scaled(self, function: int) -> float:
        """SRV_Channels' scaled outputs: GroundSteering ±4500, Throttle ±100."""
        cmd, lim = self.cmd, self.hal.limits
        if function == 26:
            return -cmd.steering_rad / lim.steering_limit_rad * 4500.0
        if function == 70:
            return cmd.drive_force_n / lim.max_drive_force_n * 100.0
        return 0.0
