"""The contract's encodings, frames and link budget (docs/mavlink.md), through real bytes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav.core.types import ActuatorCommand, ActuatorLimits, LightReading, RangeScan
from coopnav.hal.mavlink import contract as c

M = c.M


def wire(msg):
    """``msg`` packed into MAVLink 2 bytes and parsed back, as the far end sees it."""
    tx, rx = M.MAVLink(None, 1, 1), M.MAVLink(None, 255, 191)
    got = rx.parse_buffer(msg.pack(tx))
    assert got is not None and len(got) == 1
    return got[0]


def test_headings_go_over_as_ned_yaw():
    assert c.yaw_to_ned(0.0) == pytest.approx(math.pi / 2)  # east
    assert c.yaw_to_ned(math.pi / 2) == pytest.approx(0.0)  # north
    for yaw in np.linspace(-3.1, 3.1, 13):
        assert c.yaw_from_ned(c.yaw_to_ned(yaw)) == pytest.approx(yaw)


def test_a_sweep_goes_as_obstacle_distance_in_the_body_frd_frame():
    angles = np.radians(np.linspace(-135.0, 135.0, 24))
    ranges = np.full(24, np.inf)
    left = int(np.argmin(np.abs(angles - math.radians(90.0 - 1.0))))
    ranges[left] = 0.8  # an obstacle on the left
    ranges[3] = 0.0  # touching
    ranges[5] = np.nan  # an unusable reading
    layout = c.ScanLayout.of(angles)
    assert layout.kind == "obstacle_distance"
    msg = wire(c.obstacle_distance(layout, RangeScan(angles, ranges), 1.5, 1000))
    assert msg.frame == M.MAV_FRAME_BODY_FRD
    assert msg.max_distance == 150
    assert 0 not in msg.distances  # 0 is "ignore" to ArduPilot
    assert msg.distances.count(151) == 21  # nothing seen: max + 1
    # FRD is clockwise: the obstacle on the left is at a negative angle.
    k = msg.distances.index(80)
    assert msg.angle_offset + k * msg.increment_f == pytest.approx(-math.degrees(angles[left]))
    scan, reach = c.decode_obstacle_distance(msg)
    assert reach == 1.5
    keep = ~np.isnan(ranges)  # an unusable ray is an unknown sector: not sent
    np.testing.assert_allclose(scan.angles_rad, angles[keep], atol=1e-5)
    expect = np.where(ranges[keep] == 0.0, 0.01, ranges[keep])  # 1 cm, the sensor minimum
    np.testing.assert_allclose(scan.ranges_m, expect)


def test_fixed_rangers_go_as_one_distance_sensor_each():
    angles = np.radians([-90.0, -45.0, 0.0, 45.0, 90.0])
    ranges = np.array([0.5, np.inf, 1.2, np.inf, 0.3])
    layout = c.ScanLayout.of(angles)
    assert layout.kind == "distance_sensor"
    msgs = [wire(m) for m in c.distance_sensors(layout, RangeScan(angles, ranges), 1.5, 7)]
    by_orient = {m.orientation: m for m in msgs}
    # The ranger on the left (+90° counter-clockwise) is yaw 270° clockwise.
    assert by_orient[M.MAV_SENSOR_ROTATION_YAW_270].current_distance == 30
    assert by_orient[M.MAV_SENSOR_ROTATION_NONE].current_distance == 120
    assert by_orient[M.MAV_SENSOR_ROTATION_YAW_45].current_distance == 151
    for m in msgs:
        a, r, reach = c.distance_sensor_reading(m)
        i = int(np.argmin(np.abs(angles - a)))
        assert a == pytest.approx(angles[i])
        assert r == pytest.approx(ranges[i])
        assert reach == 1.5


def test_more_than_five_rangers_go_as_one_obstacle_distance():
    eight = np.radians(np.arange(-180.0, 180.0, 45.0))
    assert c.ScanLayout.of(eight).kind == "obstacle_distance"
    assert c.ScanLayout.of(eight[:5]).kind == "distance_sensor"
    uneven = np.radians([-90.0, 0.0, 45.0, 90.0, 135.0, 180.0])  # no even sweep: one each
    assert c.ScanLayout.of(uneven).kind == "distance_sensor"


def test_steering_left_is_negative_y_and_commands_round_trip():
    lim = ActuatorLimits(math.radians(35.0), 20.0)
    y, z = c.steering_to_manual(ActuatorCommand(math.radians(10.0), 5.0), lim)
    assert y < 0 and z == 250
    msg = wire(M.MAVLink_manual_control_message(1, 0, y, z, 0, 0))
    back = c.manual_to_command(msg.y, msg.z, lim)
    assert back.steering_rad == pytest.approx(math.radians(10.0), abs=lim.steering_limit_rad / 1000)
    assert back.drive_force_n == pytest.approx(5.0)
    assert c.steering_to_manual(ActuatorCommand(9.0, 99.0), lim) == (-1000, 1000)


def test_the_light_is_a_debug_vect_and_not_seen_is_intensity_zero():
    msg = wire(c.light_vector(LightReading(0.4, 0.8), 5))
    assert c.debug_name(msg) == "LIGHT"
    got = c.decode_light(msg)
    assert got.bearing_rad == pytest.approx(0.4) and got.intensity == pytest.approx(0.8)
    assert c.decode_light(wire(c.light_vector(None, 5))) is None


def test_default_streams_fit_57600_baud_with_30_percent_to_spare_signed():
    lines = c.link_budget(c.default_streams(), signed=True)
    for direction in ("robot→agent", "agent→robot"):
        total = sum(ln.bytes_per_s for ln in lines if ln.stream.direction == direction)
        assert c.utilisation(total, 57600) <= 1.0 - c.SPARE, (direction, total)


def test_eight_distance_sensors_at_20_hz_alone_exceed_57600_baud():
    """The budget is measured from real packets: the issue's example holds."""
    ds = M.MAVLink_distance_sensor_message(123456, 1, 150, 151, 0, 7, 7, 0)
    per_s = c.wire_bytes(ds, signed=True) * 8 * 20
    assert c.utilisation(per_s, 57600) > 1.0


def test_signing_keys_are_read_or_refused_by_name(tmp_path):
    good = tmp_path / "k"
    good.write_text("ab" * 32 + "\n")
    assert c.read_signing_key(good) == bytes.fromhex("ab" * 32)
    short = tmp_path / "short"
    short.write_text("abcd")
    with pytest.raises(c.SigningKeyError, match="short: need a 32-byte key"):
        c.read_signing_key(short)
    with pytest.raises(c.SigningKeyError, match="nope"):
        c.read_signing_key(tmp_path / "nope")


def test_a_missing_port_or_log_is_named(tmp_path):
    with pytest.raises(c.NoSuchDeviceError, match="serial port /dev/ttyNOPE9: no such port"):
        c.open_connection("/dev/ttyNOPE9", source_system=255, source_component=191)
    with pytest.raises(c.NoSuchDeviceError, match="no such file"):
        c.open_connection(str(tmp_path / "x.tlog"), source_system=255, source_component=191)


def test_the_docs_list_every_parameter_and_give_the_budget_this_code_computes():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "mavlink.md").read_text()
    assert [p.name for p in c.PARAMS if p.name not in doc] == []

    def total(signed: bool, direction: str) -> int:
        lines = c.link_budget(c.default_streams(), signed)
        return round(sum(ln.bytes_per_s for ln in lines if ln.stream.direction == direction))

    for direction in ("robot→agent", "agent→robot"):
        assert f"**{total(False, direction)} ({total(True, direction)})**" in doc, direction


def test_north_aligned_obstacle_distance_is_rotated_by_the_yaw():
    """MAV_FRAME_GLOBAL sectors point north-aligned (as ArduPilot's AP_Proximity_MAV reads
    them): with the robot facing east, an obstacle to the north is on its left."""
    d = [120] + [c.UNKNOWN_CM] * 71
    msg = M.MAVLink_obstacle_distance_message(1, 0, d, 5, 1, 150, 5.0, 0.0, M.MAV_FRAME_GLOBAL)
    east = math.pi / 2  # NED yaw: clockwise from north
    scan, reach = c.decode_obstacle_distance(msg, east)
    assert reach == 1.5 and scan.angles_rad[0] == pytest.approx(math.pi / 2)
    assert scan.ranges_m[0] == pytest.approx(1.2)
    # the same in the body frame is straight ahead; north-aligned without a yaw cannot be placed
    body = M.MAVLink_obstacle_distance_message(1, 0, d, 5, 1, 150, 5.0, 0.0, M.MAV_FRAME_BODY_FRD)
    assert c.decode_obstacle_distance(body, east)[0].angles_rad[0] == pytest.approx(0.0)
    assert c.decode_obstacle_distance(msg, None) is None
    other = M.MAVLink_obstacle_distance_message(1, 0, d, 5, 1, 150, 5.0, 0.0, M.MAV_FRAME_BODY_NED)
    assert c.decode_obstacle_distance(other, east) is None


def test_an_empty_proximity_sector_at_exactly_max_distance_reads_nothing_seen():
    msg = M.MAVLink_distance_sensor_message(1, 1, 150, 150, 0, 12, 2, 0)  # ArduPilot's empty
    angle, r, reach = c.distance_sensor_reading(msg)
    assert math.isinf(r) and reach == 1.5 and angle == pytest.approx(-math.pi / 2)
    near = M.MAVLink_distance_sensor_message(1, 1, 150, 149, 0, 12, 2, 0)
    assert c.distance_sensor_reading(near)[1] == pytest.approx(1.49)


def test_staleness_windows_follow_the_rates_received():
    from coopnav.hal.mavlink.rates import RateMeter

    rates = RateMeter()
    assert rates.window("ATTITUDE", 1.0) == 1.0  # nothing measured: the floor
    for k in range(10):
        rates.arrived("ATTITUDE", k * 1.0)  # Rover's default 1 Hz
        rates.arrived("DISTANCE_SENSOR 10", k * 0.05)  # 20 Hz
    assert rates.window("ATTITUDE", 1.0) == pytest.approx(3.0)
    assert rates.window("DISTANCE_SENSOR 10", 0.5) == 0.5  # fast: the floor holds
    for k in range(10, 14):
        rates.arrived("ATTITUDE", k * 10.0)
    assert rates.window("ATTITUDE", 1.0) == 5.0  # at most MAX_FRESH_S
    assert rates.rates_hz()["DISTANCE_SENSOR 10"] == pytest.approx(20.0)
