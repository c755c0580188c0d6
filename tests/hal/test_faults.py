"""Sensor faults injected around a HAL (coopnav.hal.faults), on the kinematic test double."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav.hal.fake import FakeHAL, FakeHALConfig
from coopnav.hal.faults import FaultyHAL, SensorFaults

# A wall of obstacles in front of the robot, in reach of every beam, and a light.
WORLD = FakeHALConfig.model_validate(
    {
        "fov_deg": 90.0,
        "range_m": 3.0,
        "light_x_m": 5.0,
        "light_y_m": 0.5,
        "obstacles": [{"x_m": 1.2, "y_m": y / 10, "radius_m": 0.12} for y in range(-15, 16, 2)],
    }
)


def frames(faults: SensorFaults, n: int = 200, seed: int = 1):
    hal = FaultyHAL(FakeHAL(WORLD), faults, seed)
    hal.configure()
    hal.activate()
    out = [hal.read() for _ in range(n)]
    hal.close()
    return out


def clean(n: int = 200):
    return frames(SensorFaults(), n)


def test_no_faults_changes_nothing() -> None:
    for f, g in zip(frames(SensorFaults()), clean(), strict=True):
        assert np.array_equal(f.scan.ranges_m, g.scan.ranges_m)
        assert f.light == g.light


@pytest.mark.parametrize(
    ("field", "check"), [("range_dropout", np.isposinf), ("range_nan", np.isnan)]
)
def test_beam_faults_hit_about_the_given_share(field, check) -> None:
    got = frames(SensorFaults(**{field: 0.4}))
    base = clean()
    hit = sum(
        int((check(f.scan.ranges_m) & ~check(g.scan.ranges_m)).sum())
        for f, g in zip(got, base, strict=True)
    )
    beams = sum(int((~check(g.scan.ranges_m)).sum()) for g in base)
    assert 0.3 < hit / beams < 0.5, hit / beams


def test_a_blinking_sensor_reads_whole_scans_infinite() -> None:
    got = frames(SensorFaults(scan_inf=0.5))
    blank = [bool(np.isposinf(f.scan.ranges_m).all()) for f in got]
    assert 0.3 < sum(blank) / len(blank) < 0.7


def test_a_stuck_sensor_returns_its_scan_from_then_on() -> None:
    got = frames(SensorFaults(range_stuck_after_s=1.0), n=180)
    after = [f for f in got if f.stamp_s >= 1.0]
    assert len(after) > 100 and all(f.scan is after[0].scan for f in after)
    before = [f for f in got if f.stamp_s < 1.0]
    assert len({id(f.scan) for f in before}) > 1


def test_light_faults_add_noise_and_lose_readings() -> None:
    got = frames(SensorFaults(light_bearing_std_deg=30.0, light_lost=0.3))
    base = clean()
    lost = sum(f.light is None and g.light is not None for f, g in zip(got, base, strict=True))
    seen = [
        (f.light.bearing_rad, g.light.bearing_rad)
        for f, g in zip(got, base, strict=True)
        if f.light and g.light
    ]
    assert 0.15 < lost / len(base) < 0.45
    errors = [math.degrees(abs(math.remainder(a - b, math.tau))) for a, b in seen]
    assert 15.0 < float(np.std(errors)) + float(np.mean(errors)) < 60.0


def test_faults_are_seeded() -> None:
    a, b = frames(SensorFaults(range_nan=0.3), seed=5), frames(SensorFaults(range_nan=0.3), seed=5)
    assert all(
        np.array_equal(x.scan.ranges_m, y.scan.ranges_m, equal_nan=True)
        for x, y in zip(a, b, strict=True)
    )


def test_bad_fault_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="range_dropout"):
        SensorFaults(range_dropout=1.5)
