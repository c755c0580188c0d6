"""Sensor imperfection as a wrapper around any HAL: noise on ranges, light bearing, heading.

Configured by the harness, never inside behaviours; seeded, so runs repeat.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import RobotHAL, SensorFrame, WrappedHAL


class NoiseConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    range_std_m: float = Field(0.01, ge=0.0)
    light_bearing_std_deg: float = Field(2.0, ge=0.0)
    heading_std_deg: float = Field(0.5, ge=0.0)


class NoisyHAL(WrappedHAL):
    """Delegates to ``inner`` and perturbs its readings.

    A reading that the inner sensor has not updated since the last read (a
    range sensor at 20 Hz read at 60 Hz returns the same scan object) keeps
    the same noise, as a real sensor's last measurement would; the compass
    gets fresh noise on every read.
    """

    _BLOCK = 1024

    def __init__(self, inner: RobotHAL, noise: NoiseConfig, seed: int) -> None:
        super().__init__(inner)
        self.noise = noise
        self._rng = np.random.default_rng(seed)
        self._z = self._rng.standard_normal(self._BLOCK)  # scalar draws, taken in order
        self._zi = 0
        self._scan_in: RangeScan | None = None
        self._scan_out: RangeScan | None = None
        self._light_in: LightReading | None = None
        self._light_out: LightReading | None = None

    def _normal(self) -> float:
        if self._zi == self._BLOCK:
            self._z = self._rng.standard_normal(self._BLOCK)
            self._zi = 0
        self._zi += 1
        return float(self._z[self._zi - 1])

    def _read(self) -> SensorFrame:
        f = self.inner.read()
        n = self.noise
        scan = f.scan
        if scan is not self._scan_in:
            self._scan_in = scan
            if n.range_std_m > 0.0 and scan.ranges_m.size:
                noisy = scan.ranges_m + self._rng.normal(0.0, n.range_std_m, scan.ranges_m.shape)
                self._scan_out = RangeScan(scan.angles_rad, noisy)
            else:
                self._scan_out = scan
        light = f.light
        if light is not self._light_in:
            self._light_in = light
            if light is not None and n.light_bearing_std_deg > 0.0:
                self._light_out = LightReading(
                    light.bearing_rad + math.radians(n.light_bearing_std_deg) * self._normal(),
                    light.intensity,
                )
            else:
                self._light_out = light
        yaw = f.yaw_rad
        if n.heading_std_deg > 0.0:
            yaw += math.radians(n.heading_std_deg) * self._normal()
        assert self._scan_out is not None
        return SensorFrame(f.stamp_s, self._scan_out, self._light_out, yaw, f.position_m)
