"""The per-robot tick loop.

Each ``tick()``: read the HAL; hear the neighbours on the bus, negotiate (the core
controller's first round) and publish this robot's message; with
``negotiation.rounds`` > 1, relay rounds, each published; then drive: write the
command to the HAL. The clock is the HAL's (sim time in simulation, the monotonic clock on
hardware). Nothing here knows whether it is simulated.

On a HAL error or a controller exception the agent commands a safe stop,
deactivates the HAL and raises ``AgentFault``; the caller decides whether to
retry or exit.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections import Counter
from dataclasses import dataclass

from coopnav.agent.plausible import Plausibility
from coopnav.core import ControlOutput, Perception, RobotController
from coopnav.core.types import NeighbourState, RangeScan
from coopnav.hal.base import (
    ActuatorCommand,
    EndOfRun,
    HalError,
    Lifecycle,
    RobotHAL,
    SensorFrame,
)
from coopnav.hal.base import validate_frame as _validate
from coopnav.transport.bus import NeighbourBus
from coopnav.transport.handshake import new_incarnation
from coopnav.transport.messages import Envelope

log = logging.getLogger(__name__)


class AgentFault(RuntimeError):
    """The agent stopped its robot safely because of ``cause``."""

    def __init__(self, robot_id: int, what: str, cause: BaseException) -> None:
        super().__init__(f"robot {robot_id}: {what}: {cause}; robot stopped safely")
        self.robot_id = robot_id
        self.cause = cause


@dataclass(frozen=True, slots=True)
class TickRecord:
    """What one tick saw and did."""

    frame: SensorFrame
    output: ControlOutput
    sent: ActuatorCommand
    heard: tuple[Envelope, ...]
    message: Envelope


def _nearest(position_m: tuple[float, float] | None, heard: tuple[Envelope, ...]) -> float | None:
    """How far the nearest teammate heard is, from the positions in their messages."""
    if position_m is None:
        return None
    ds = [
        math.hypot(m.position_m[0] - position_m[0], m.position_m[1] - position_m[1])
        for m in heard
        if m.position_m is not None
    ]
    return min(ds) if ds else None


class Agent:
    def __init__(
        self,
        robot_id: int,
        team: str,
        hal: RobotHAL,
        bus: NeighbourBus,
        controller: RobotController,
        incarnation: int | None = None,
        round_wait_s: float = 0.005,
    ) -> None:
        if controller.robot_id != robot_id or bus.robot_id != robot_id:
            raise ValueError(
                f"robot ids differ: agent {robot_id}, controller {controller.robot_id}, "
                f"bus {bus.robot_id}"
            )
        self.robot_id = robot_id
        self.team = team
        self.hal = hal
        self.bus = bus
        self.controller = controller
        # Random per start: teammates take this agent's messages once its announcement
        # proved this incarnation live (coopnav.transport.handshake).
        self.incarnation = incarnation if incarnation is not None else new_incarnation()
        self.seq = 0
        # How long a relay round waits for the neighbours' next messages (wall clock):
        # a silent neighbour costs the round this, never the period.
        self.round_wait_s = round_wait_s
        self.rounds: Counter[str] = Counter()  # relay rounds, and those whose wait timed out
        self.fault: AgentFault | None = None
        self._checked_scan: RangeScan | None = None
        self.plausibility = (
            Plausibility(controller.mounting, controller.cfg)
            if controller.cfg.negotiation.reject_implausible
            else None
        )

    def start(self) -> None:
        """Bring the HAL up, give the controller the platform's limits the HAL reports,
        and activate the HAL."""
        self.hal.configure()
        self.controller.configure(self.hal.limits, self.hal.range_reach_m)
        self.hal.activate()

    def _stop_safely(self, what: str, exc: BaseException) -> AgentFault:
        self.hal.safe_stop()
        with contextlib.suppress(HalError):
            self.hal.deactivate()
        fault = AgentFault(self.robot_id, what, exc)
        self.fault = fault
        log.log(logging.INFO if isinstance(exc, EndOfRun) else logging.ERROR, "%s", fault)
        return fault

    def _team_centre(self, frame: SensorFrame) -> tuple[float, float] | None:
        """The payload centre, from this robot's position, heading and mounting."""
        if frame.position_m is None:
            return None
        m = self.controller.mounting
        yaw = frame.yaw_rad - m.yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        return (
            frame.position_m[0] - (c * m.x_m - s * m.y_m),
            frame.position_m[1] - (s * m.x_m + c * m.y_m),
        )

    def sense(self) -> SensorFrame:
        """Read and check this period's sensor frame (the start of ``tick``)."""
        if self.fault is not None:
            raise self.fault
        if self.hal.state is not Lifecycle.ACTIVE:
            raise AgentFault(self.robot_id, "tick", HalError(f"HAL is {self.hal.state}"))
        try:
            frame = _validate(self.hal.read(), self._checked_scan)
        except HalError as exc:
            raise self._stop_safely("sensor read failed", exc) from exc
        self._checked_scan = frame.scan
        return frame

    def _hear(self, frame: SensorFrame, centre: tuple[float, float] | None) -> tuple[Envelope, ...]:
        try:
            heard = tuple(self.bus.heard(frame.position_m, frame.stamp_s, centre))
        except Exception as exc:  # a broken link must not leave the robot driving
            raise self._stop_safely("neighbour bus failed", exc) from exc
        if self.plausibility is not None and heard:
            kept, refused = self.plausibility.keep(list(heard), centre)
            if refused:
                self.bus.stats.dropped["implausible"] += refused
            heard = tuple(kept)
        return heard

    def _publish(self, frame: SensorFrame, state: NeighbourState) -> Envelope:
        self.seq += 1
        msg = Envelope(
            self.team, self.incarnation, self.seq, frame.stamp_s, state, frame.position_m
        )
        try:
            self.bus.publish(msg)
        except Exception as exc:
            raise self._stop_safely("neighbour bus failed", exc) from exc
        return msg

    def negotiate(self, frame: SensorFrame) -> tuple[tuple[Envelope, ...], Envelope]:
        """The period's first negotiation round: hear, perceive, propose, mediate, publish.
        What was heard and the message published."""
        heard = self._hear(frame, self._team_centre(frame))
        try:
            state = self.controller.negotiate(
                Perception(frame.yaw_rad, frame.scan, frame.light, frame.position_m),
                [m.state for m in heard],
                frame.stamp_s,
                self.bus.teammates_heard(),
                _nearest(frame.position_m, heard),
            )
        except Exception as exc:  # a controller bug must not leave the robot driving
            raise self._stop_safely("controller failed", exc) from exc
        return heard, self._publish(frame, state)

    def relay(self, frame: SensorFrame) -> tuple[tuple[Envelope, ...], Envelope | None]:
        """One more negotiation round (``negotiation.rounds``): what the neighbours said
        in the last round, relayed in a new message. What was heard and the message
        published (None before the first ``negotiate``)."""
        heard = self._hear(frame, self._team_centre(frame))
        try:
            state = self.controller.relay(
                [m.state for m in heard], frame.stamp_s, _nearest(frame.position_m, heard)
            )
        except Exception as exc:  # a controller bug must not leave the robot driving
            raise self._stop_safely("controller failed", exc) from exc
        return heard, None if state is None else self._publish(frame, state)

    def drive(
        self, frame: SensorFrame, heard: tuple[Envelope, ...], message: Envelope
    ) -> TickRecord:
        """The period's end: drive the heading the last round left. ``heard`` and
        ``message``: the first round's, and the last message published."""
        try:
            out = self.controller.drive(frame.stamp_s)
        except Exception as exc:  # a controller bug must not leave the robot driving
            raise self._stop_safely("controller failed", exc) from exc
        try:
            sent = self.hal.write(
                ActuatorCommand(out.command.steering_rad, out.command.drive_force_n)
            )
        except HalError as exc:
            raise self._stop_safely("actuator write failed", exc) from exc
        return TickRecord(frame, out, sent, heard, message)

    def tick(self) -> TickRecord:
        """One control period: sense, the first negotiation round (``negotiate``), the
        relay rounds (``negotiation.rounds`` - 1, each after waiting up to
        ``round_wait_s`` for the neighbours' messages of the round before), ``drive``."""
        frame = self.sense()
        heard, message = self.negotiate(frame)
        last = heard
        for _ in range(self.controller.cfg.negotiation.rounds - 1):
            if not self.bus.await_round(last, self.round_wait_s):
                self.rounds["timed_out"] += 1
            last, sent = self.relay(frame)
            self.rounds["relayed"] += 1
            message = sent or message
        return self.drive(frame, heard, message)

    def close(self) -> None:
        """Safe stop, release the HAL and the bus."""
        try:
            self.hal.close()
        finally:
            self.bus.close()
