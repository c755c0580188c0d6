"""The hardware-abstraction layer: one robot's sensors and actuators.

Contract (every backend):

- Lifecycle: ``UNCONFIGURED --configure()--> INACTIVE --activate()--> ACTIVE``;
  ``deactivate()`` returns to INACTIVE after a safe stop; ``close()`` ends it
  (from any state, idempotent). Reads work from INACTIVE on (the link is up,
  readings are available); commands are accepted only when ACTIVE and raise
  ``NotActiveError`` otherwise.
- ``read()`` returns one ``SensorFrame`` stamped with the backend's clock
  (sim time in simulation, the monotonic clock on hardware). A failed read
  raises ``ReadError`` (or ``LinkLostError`` when the link is gone); the
  caller commands a safe stop and deactivates.
- ``write(cmd)`` clips the command to the platform's limits and returns what
  was really sent, so the caller sees the limit at work.
- ``safe_stop()`` zeroes the drive and centres the steering; it never raises
  for a lost link (it does what it can) and is allowed in every state.
- ``now_s()`` is the only clock the controller sees.
- Backends are context managers: ``with make_hal(cfg) as hal:`` configures on
  entry and always safe-stops and closes on exit.
"""

from __future__ import annotations

import abc
import contextlib
import math
from enum import StrEnum
from types import TracebackType

import numpy as np

from coopnav.core.types import ActuatorCommand, ActuatorLimits, Mounting, RangeScan, SensorFrame

# The reference robot's platform limits (the simulated robot's and the fake's defaults):
# front wheels steer 35° either side, drive force up to 20 N.
REFERENCE_STEERING_LIMIT_DEG = 35.0
REFERENCE_MAX_DRIVE_FORCE_N = 20.0


class HalError(RuntimeError):
    """Base class of HAL errors."""


class NotConfiguredError(HalError):
    """Used before ``configure()``: configure the backend first."""


class NotActiveError(HalError):
    """A command was sent while the backend is not ACTIVE: call ``activate()`` first."""


class ReadError(HalError):
    """A sensor read failed or returned unusable data."""


class LinkLostError(ReadError):
    """The link to the robot (or world) is gone; the robot must be stopped."""


class EndOfRun(HalError):
    """The other side ended the run normally (e.g. a world server's run finished)."""


class Lifecycle(StrEnum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    CLOSED = "closed"


class RobotHAL(abc.ABC):
    """One robot's hardware. Subclasses implement the ``_``-prefixed hooks."""

    def __init__(self, limits: ActuatorLimits, range_reach_m: float | None = None) -> None:
        self.limits = limits
        # How far the range sensor sees (None: not reported); the controller refuses a
        # sensing.d_max_m beyond it.
        self.range_reach_m = range_reach_m
        self.state = Lifecycle.UNCONFIGURED
        self.last_command = ActuatorCommand.stop()

    # -- lifecycle -------------------------------------------------------
    def configure(self) -> None:
        if self.state is Lifecycle.CLOSED:
            raise HalError("backend is closed; create a new one")
        if self.state is Lifecycle.UNCONFIGURED:
            self._configure()
            self.state = Lifecycle.INACTIVE

    def activate(self) -> None:
        if self.state is Lifecycle.UNCONFIGURED:
            raise NotConfiguredError("configure() the backend before activate()")
        if self.state is Lifecycle.CLOSED:
            raise HalError("backend is closed; create a new one")
        self.state = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        if self.state is Lifecycle.ACTIVE:
            self.safe_stop()
            self.state = Lifecycle.INACTIVE

    def close(self) -> None:
        if self.state is Lifecycle.CLOSED:
            return
        if self.state is not Lifecycle.UNCONFIGURED:
            self.safe_stop()
        self._close()
        self.state = Lifecycle.CLOSED

    def __enter__(self) -> RobotHAL:
        self.configure()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- I/O ---------------------------------------------------------------
    def read(self) -> SensorFrame:
        if self.state in (Lifecycle.UNCONFIGURED, Lifecycle.CLOSED):
            raise NotConfiguredError(f"read() in state {self.state}: configure() first")
        return self._read()

    def write(self, cmd: ActuatorCommand) -> ActuatorCommand:
        if self.state is not Lifecycle.ACTIVE:
            raise NotActiveError(f"command refused in state {self.state}: activate() first")
        sent = self.limits.clip(cmd)
        self._write(sent)
        self.last_command = sent
        return sent

    def safe_stop(self) -> None:
        """Zero drive, centre steering. Never raises for a lost link."""
        with contextlib.suppress(HalError):
            self._write(ActuatorCommand.stop())
        self.last_command = ActuatorCommand.stop()

    @abc.abstractmethod
    def now_s(self) -> float:
        """The backend's clock (seconds)."""

    # -- hooks -------------------------------------------------------------
    def _configure(self) -> None:  # noqa: B027 - optional hook
        """Bring the link up."""

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the link."""

    @abc.abstractmethod
    def _read(self) -> SensorFrame: ...

    @abc.abstractmethod
    def _write(self, cmd: ActuatorCommand) -> None: ...


class WrappedHAL(RobotHAL):
    """A HAL in front of another (``inner``) that changes what it reads: the lifecycle,
    the clock, the commands and the safe stop are the inner HAL's. Subclasses implement
    ``_read`` (sensor noise, injected sensor faults)."""

    def __init__(self, inner: RobotHAL) -> None:
        super().__init__(inner.limits, inner.range_reach_m)
        self.inner = inner

    def configure(self) -> None:
        self.inner.configure()
        self.limits, self.range_reach_m = self.inner.limits, self.inner.range_reach_m
        super().configure()

    def activate(self) -> None:
        self.inner.activate()
        super().activate()

    def deactivate(self) -> None:
        super().deactivate()
        self.inner.deactivate()

    def close(self) -> None:
        super().close()
        self.inner.close()

    def now_s(self) -> float:
        return self.inner.now_s()

    def _write(self, cmd: ActuatorCommand) -> None:
        self.inner.write(cmd)

    def safe_stop(self) -> None:
        self.inner.safe_stop()
        self.last_command = ActuatorCommand.stop()


REFERENCE_LIMITS = ActuatorLimits(
    math.radians(REFERENCE_STEERING_LIMIT_DEG), REFERENCE_MAX_DRIVE_FORCE_N
)


def validate_frame(frame: SensorFrame, checked_scan: RangeScan | None = None) -> SensorFrame:
    """Raise ReadError for readings a controller must not act on (non-finite heading
    or clock, a scan of nothing but NaN). Other NaN ranges are left to the
    controller, which treats them as no return. ``checked_scan``: a scan object
    already validated (a sensor slower than the control loop returns the same
    scan again), whose check is skipped."""
    if not math.isfinite(frame.yaw_rad):
        raise ReadError(f"heading is not finite: {frame.yaw_rad}")
    if not math.isfinite(frame.stamp_s):
        raise ReadError(f"timestamp is not finite: {frame.stamp_s}")
    scan = frame.scan
    if scan is not checked_scan and scan.ranges_m.size and np.all(np.isnan(scan.ranges_m)):
        raise ReadError("every range reading is NaN")
    return frame


def mounting_numbers(v: object) -> object:
    """A pydantic ``before`` validator's body for a mounting given as numbers: a list, or
    the same numbers comma-separated (x_m, y_m, half_length_m[, yaw_deg[, half_width_m]])."""
    if isinstance(v, str):
        try:
            v = tuple(float(x) for x in v.split(","))
        except ValueError:
            raise ValueError("need 3, 4 or 5 comma-separated numbers") from None
    if isinstance(v, list | tuple) and len(v) not in (3, 4, 5):
        raise ValueError(f"need 3, 4 or 5 numbers, got {len(v)}")
    return v


def mounting_of(v: tuple[float, ...], given_by: str) -> Mounting:
    """The ``Mounting`` of x_m, y_m, half_length_m[, yaw_deg[, half_width_m]]; a
    ``ConfigError`` naming ``given_by`` when the numbers make no mounting."""
    from coopnav.core.model import ConfigError

    try:
        yaw = math.radians(v[3]) if len(v) >= 4 else 0.0
        return Mounting(v[0], v[1], v[2], yaw, v[4] if len(v) == 5 else None)
    except (ValueError, IndexError) as exc:
        raise ConfigError(f"{given_by} {','.join(f'{x:g}' for x in v)}: {exc}") from None
