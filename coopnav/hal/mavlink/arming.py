"""The ``mavlink`` backend's arming policy, for every firmware: the agent arms once, at
start (on ArduPilot after setting MANUAL mode: Rover drives from MANUAL_CONTROL
only in MANUAL, ACRO or STEERING). A disarm or mode change it did not cause (an
operator, the firmware's own checks) is never undone: the agent stops commanding,
says why, and waits until the robot is armed in its mode again. Only after the
robot's own link failsafe, and only with ``rearm_after_failsafe``, does it arm
the robot again itself. A part of ``MavlinkHAL`` (coopnav.hal.mavlink.mavlink):
it uses the backend's link (``_send``, ``_pump``) and fields."""

from __future__ import annotations

import logging
import time

from coopnav.hal.mavlink import contract as c

log = logging.getLogger("coopnav.hal.mavlink.mavlink")
M = c.M


class ArmingPolicy:
    """Commands, arming and the hold of ``MavlinkHAL``."""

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
