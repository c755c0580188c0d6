"""Sensor imperfection as a wrapper around any HAL: noise on ranges, light bearing, heading.

Configured by the harness, never inside behaviours; seeded, so runs repeat.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import ActuatorCommand, RobotHAL, SensorFrame


class NoiseConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    range_std_m: float = Field(0.01, ge=0.0)
    light_bearing_std_deg: float = Field(2.0, ge=0.0)
    heading_std_deg: float = Field(0.5, ge=0.0)


class NoisyHAL(RobotHAL):
    """Delegates to ``inner`` and perturbs its readings."""

    def __init__(self, inner: RobotHAL, noise: NoiseConfig, seed: int) -> None:
        super().__init__(inner.limits)
        self.inner = inner
        self.noise = noise
        self._rng = np.random.default_rng(seed)

    def configure(self) -> None:
        self.inner.configure()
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

    def _read(self) -> SensorFrame:
        f = self.inner.read()
        n = self.noise
        rng = self._rng
        ranges = f.scan.ranges_m
        if n.range_std_m > 0.0 and ranges.size:
            ranges = ranges + rng.normal(0.0, n.range_std_m, ranges.shape)
        light = f.light
        if light is not None and n.light_bearing_std_deg > 0.0:
            light = LightReading(
                light.bearing_rad + math.radians(rng.normal(0.0, n.light_bearing_std_deg)),
                light.intensity,
            )
        yaw = f.yaw_rad
        if n.heading_std_deg > 0.0:
            yaw += math.radians(rng.normal(0.0, n.heading_std_deg))
        return replace(f, scan=RangeScan(f.scan.angles_rad, ranges), light=light, yaw_rad=yaw)

    def _write(self, cmd: ActuatorCommand) -> None:
        self.inner.write(cmd)

    def safe_stop(self) -> None:
        self.inner.safe_stop()
        self.last_command = ActuatorCommand.stop()
