"""Whatever arrives on a MAVLink link: random bytes and well-formed packets with any field
values. Nothing raises out of either end's packet handling; what cannot be used is dropped
and counted, and what is kept is usable (finite angles, parameters within their ranges)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coopnav.core.types import ActuatorCommand
from coopnav.hal.fake.config_fake import FakeHALConfig
from coopnav.hal.fake.fake import open_robot as open_fake
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.mavlink import MavlinkHAL
from coopnav.hal.registry import RobotContext
from firmware_bridge.bridge import Bridge, BridgeConfig
from tests.mavlink.link import free_udp_port

M = c.M
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
u8 = st.integers(0, 255)
u16 = st.integers(0, 65535)
i16 = st.integers(-32768, 32767)


def agent_end() -> MavlinkHAL:
    hal = MavlinkHAL(MavlinkHALConfig(device=f"udpout:127.0.0.1:{free_udp_port()}"))
    hal._open()
    return hal


HAL = agent_end()
ROBOT = open_fake(FakeHALConfig(), RobotContext("t", 0, 1))
BRIDGE = Bridge(ROBOT, 0, BridgeConfig(device=f"udpin:127.0.0.1:{free_udp_port()}"))
BRIDGE.hal.activate()


def through_the_wire(msg, src: int = 1, comp: int = 1) -> list:
    """``msg`` packed by a sender ``src`` and parsed back: what a receiver gets."""
    return M.MAVLink(None, 255, 191).parse_buffer(msg.pack(M.MAVLink(None, src, comp))) or []


@SETTINGS
@given(st.binary(max_size=600))
def test_random_bytes_never_raise_at_either_end(data):
    for msg in HAL.conn.mav.parse_buffer(data) or []:
        HAL._take(msg)
    for msg in BRIDGE.conn.mav.parse_buffer(data) or []:
        BRIDGE._take(msg)


@SETTINGS
@given(
    st.lists(u16, min_size=72, max_size=72),
    u8,
    u16,
    u16,
    floats,
    floats,
    u8,
)
def test_any_obstacle_distance_gives_a_usable_scan_or_is_dropped(
    distances, increment, min_cm, max_cm, increment_f, offset, frame
):
    msg = M.MAVLink_obstacle_distance_message(
        1, 0, distances, increment, min_cm, max_cm, increment_f, offset, frame
    )
    for m in through_the_wire(msg):
        HAL._take(m)
        got = c.decode_obstacle_distance(m)
        if got is None:
            continue
        scan, reach = got
        assert np.all(np.isfinite(scan.angles_rad))
        assert np.all(np.abs(scan.angles_rad) <= math.pi + 1e-9)
        assert math.isfinite(reach) and reach > 0
        assert not np.any(scan.ranges_m < 0)


@SETTINGS
@given(u16, u16, u16, u8, u8, u8, floats, floats, floats)
def test_any_distance_sensor_light_or_attitude_is_taken_safely(
    min_cm, max_cm, cur_cm, sensor_id, orientation, covariance, x, y, z
):
    msgs = [
        M.MAVLink_distance_sensor_message(1, min_cm, max_cm, cur_cm, 0, sensor_id, orientation, 0),
        M.MAVLink_debug_vect_message(c.LIGHT_NAME.encode(), 1, x, y, z),
        M.MAVLink_attitude_message(1, x, y, z, x, y, z),
        M.MAVLink_local_position_ned_message(1, x, y, z, x, y, z),
    ]
    for msg in msgs:
        for m in through_the_wire(msg):
            HAL._take(m)
    light, _ = HAL._light
    if light is not None:
        assert math.isfinite(light.bearing_rad) and light.intensity > 0
    for a, r, _t, reach in HAL._rangers.values():
        assert math.isfinite(a) and reach > 0 and not r < 0


@SETTINGS
@given(st.binary(min_size=1, max_size=16), floats, st.integers(0, 20), i16, i16, i16, floats)
def test_any_command_or_parameter_packet_leaves_the_robot_within_its_contract(
    name, value, ptype, y, z, index, param1
):
    limits = BRIDGE.hal.limits
    packets = [
        M.MAVLink_param_set_message(1, 1, name, value, ptype),
        M.MAVLink_param_set_message(1, 1, b"DEADMAN_S", value, ptype),
        M.MAVLink_param_request_read_message(1, 1, name, index),
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, param1, 0, 0, 0, 0, 0, 0
        ),
        M.MAVLink_manual_control_message(1, 0, y, z, 0, 0),
    ]
    for p in packets:
        for m in through_the_wire(p, src=255, comp=191):
            BRIDGE._take(m)
    for spec in c.PARAMS:
        v = BRIDGE.params[spec.name]
        assert math.isfinite(v)
        if spec.writable:
            assert spec.lo <= v <= spec.hi, spec.name
    cmd: ActuatorCommand = BRIDGE.cmd
    assert abs(cmd.steering_rad) <= limits.steering_limit_rad + 1e-9
    assert abs(cmd.drive_force_n) <= limits.max_drive_force_n + 1e-9


def _ardupilot_rover():
    from firmware_bridge.ardupilot.rover import ArduPilotRover

    robot = open_fake(FakeHALConfig(), RobotContext("t", 0, 1))
    rover = ArduPilotRover(robot, 0, BridgeConfig(device=f"udpin:127.0.0.1:{free_udp_port()}"))
    rover.hal.activate()
    return rover


@SETTINGS
@given(
    st.binary(min_size=1, max_size=16),
    floats,
    st.integers(0, 20),
    i16,
    i16,
    i16,
    st.sampled_from([400, 176, 511, 512, 0, 65535]),
    floats,
    floats,
    st.sampled_from([255, 250, 7]),
)
def test_any_packet_leaves_the_ardupilot_profile_within_rovers_behaviour(
    name, value, ptype, y, z, index, command, param1, param2, src
):
    """The profile's own handlers (modes, message intervals, typed parameters, RC overrides):
    nothing raises, nothing outside a Rover's modes, streams or limits is kept."""
    rover = ARDUPILOT
    packets = [
        M.MAVLink_param_set_message(1, 1, name, value, ptype),
        M.MAVLink_param_set_message(1, 1, b"FS_ACTION", value, ptype),
        M.MAVLink_param_request_read_message(1, 1, name, index),
        M.MAVLink_command_long_message(1, 1, command, 0, param1, param2, 0, 0, 0, 0, 0),
        M.MAVLink_manual_control_message(1, 0, y, z, 0, 0),
    ]
    for p in packets:
        for m in through_the_wire(p, src=src, comp=191):
            rover._take(m)
    assert all(math.isfinite(v) for v in rover.params.values())
    assert rover.params["FS_ACTION"] == round(rover.params["FS_ACTION"])  # an INT8 stays whole
    from firmware_bridge.ardupilot.vehicle import MODES

    assert rover.mode in MODES
    assert len(rover.intervals) == 4 and all(
        math.isfinite(hz) and hz >= 0 for hz in rover.intervals.values()
    )
    limits = rover.hal.limits
    assert abs(rover.cmd.steering_rad) <= limits.steering_limit_rad + 1e-9
    assert abs(rover.cmd.drive_force_n) <= limits.max_drive_force_n + 1e-9
    assert len(rover._read_queue) <= 20


ARDUPILOT = _ardupilot_rover()
