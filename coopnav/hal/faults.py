"""Sensor faults as a wrapper around any HAL, for testing what a controller does with a
sensor that lies: range beams that return nothing, NaN or infinite readings, a range
sensor that sticks, a noisy or lost light sensor.

Configured by the harness (``coopnav-sim bench faults``, ``RunSpec.sensor_faults``),
never inside behaviours; seeded, so runs repeat. Like ``NoisyHAL``, a scan the inner
sensor has not updated since the last read keeps the same fault.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import RobotHAL, SensorFrame, WrappedHAL


class SensorFaults(BaseModel):
    """What goes wrong with one robot's sensors (all off by default)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    range_dropout: float = Field(
        0.0, ge=0.0, le=1.0, description="each beam of each scan returns nothing (+inf)"
    )
    range_nan: float = Field(0.0, ge=0.0, le=1.0, description="each beam reads NaN")
    scan_inf: float = Field(
        0.0, ge=0.0, le=1.0, description="a whole scan reads +inf (the sensor blinks)"
    )
    range_stuck_after_s: float | None = Field(
        None, ge=0.0, description="from this time on (HAL clock) the range scan never changes"
    )
    light_bearing_std_deg: float = Field(0.0, ge=0.0, description="extra light bearing noise")
    light_lost: float = Field(0.0, ge=0.0, le=1.0, description="a light reading is missing")


class FaultyHAL(WrappedHAL):
    """Delegates to ``inner`` and corrupts its readings as ``faults`` says."""

    def __init__(self, inner: RobotHAL, faults: SensorFaults, seed: int) -> None:
        super().__init__(inner)
        self.faults = faults
        self._rng = np.random.default_rng(seed)
        self._scan_in: RangeScan | None = None
        self._scan_out: RangeScan | None = None
        self._stuck: RangeScan | None = None
        self._light_in: LightReading | None = None
        self._light_out: LightReading | None = None

    def _corrupt(self, scan: RangeScan) -> RangeScan:
        f = self.faults
        ranges = scan.ranges_m
        if not ranges.size or not (f.range_dropout or f.range_nan or f.scan_inf):
            return scan
        ranges = ranges.copy()
        if f.scan_inf and self._rng.random() < f.scan_inf:
            ranges[:] = math.inf
        if f.range_dropout:
            ranges[self._rng.random(ranges.shape) < f.range_dropout] = math.inf
        if f.range_nan:
            ranges[self._rng.random(ranges.shape) < f.range_nan] = math.nan
        return RangeScan(scan.angles_rad, ranges)

    def _read(self) -> SensorFrame:
        frame = self.inner.read()
        f = self.faults
        scan = frame.scan
        if scan is not self._scan_in:
            self._scan_in = scan
            self._scan_out = self._corrupt(scan)
        out = self._scan_out
        assert out is not None
        if f.range_stuck_after_s is not None and frame.stamp_s >= f.range_stuck_after_s:
            if self._stuck is None:
                self._stuck = out
            out = self._stuck
        light = frame.light
        if light is not self._light_in:
            self._light_in = light
            if light is not None and f.light_lost and self._rng.random() < f.light_lost:
                self._light_out = None
            elif light is not None and f.light_bearing_std_deg:
                self._light_out = LightReading(
                    light.bearing_rad
                    + math.radians(f.light_bearing_std_deg) * float(self._rng.standard_normal()),
                    light.intensity,
                )
            else:
                self._light_out = light
        return SensorFrame(frame.stamp_s, out, self._light_out, frame.yaw_rad, frame.position_m)
