"""The mavlink backend against a real firmware-bridge process (fake HAL) over UDP."""

from __future__ import annotations

import math
import signal
import threading
import time
from typing import Any

import numpy as np
import pytest

from coopnav.core.types import ActuatorCommand
from coopnav.hal.base import LinkLostError
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.mavlink import MavlinkHAL
from coopnav.hal.mavlink.robot import open_robot
from coopnav.hal.registry import RobotContext
from tests.mavlink.link import (
    broken_robot,
    fake_robot_config,
    free_udp_port,
    start_bridge,
    wait_heartbeat,
    write_key,
)

M = c.M


@pytest.fixture
def fake_config(tmp_path):
    return fake_robot_config(tmp_path / "fake.toml")


@pytest.fixture
def bridge(tmp_path, fake_config):
    b = start_bridge(tmp_path, hal_config=fake_config)
    wait_heartbeat(b)
    yield b
    if b.popen.poll() is None:
        b.stop()


def hal_for(device: str, **kw) -> MavlinkHAL:
    return MavlinkHAL(MavlinkHALConfig(device=device, **({"connect_timeout_s": 5.0} | kw)))


def test_the_agent_learns_the_robot_from_its_parameters_and_drives_it(bridge):
    robot = open_robot(MavlinkHALConfig(device=bridge.agent_device), RobotContext("t", 0, 1))
    hal = robot.hal
    try:
        assert robot.mounting.x_m == pytest.approx(0.4)
        assert robot.mounting.yaw_rad == pytest.approx(math.pi / 2)
        assert hal.limits.steering_limit_rad == pytest.approx(math.radians(35.0), rel=1e-6)
        assert hal.range_reach_m == pytest.approx(1.5)
        assert robot.paced and robot.period_s == pytest.approx(0.05)
        # The first heading is the robot's (30°) less its yaw on the payload (90°).
        assert robot.initial_heading_rad == pytest.approx(math.radians(-60.0), abs=1e-3)
        hal.activate()
        first = hal.read()
        assert first.light is not None  # the light at (5, 5) is 15° to the left of 30°
        assert first.light.bearing_rad == pytest.approx(math.radians(15.0), abs=1e-3)
        assert np.isfinite(first.scan.ranges_m).any()  # the obstacle ahead and to the left
        for _ in range(40):
            frame = hal.read()
            hal.write(ActuatorCommand(0.0, 10.0))
        moved = math.dist(first.position_m, frame.position_m)
        assert moved > 0.3  # 0.3 m/s for about 2 s
        assert frame.yaw_rad == pytest.approx(math.radians(30.0), abs=1e-3)
        assert hal.counters()["mavlink"]["dropped"] == {}
    finally:
        hal.close()
    time.sleep(0.5)  # the disarm command reaches the bridge before it is stopped
    status = bridge.stop()
    assert status["events"]["commands"] >= 40
    assert status["events"]["armed"] == 1 and status["armed"] is False  # disarmed on close


def test_a_tlog_replays_to_the_same_readings_as_live(bridge, tmp_path):
    tlog = tmp_path / "agent.tlog"
    hal = hal_for(bridge.agent_device, tlog=tlog)
    live = []
    with hal:
        hal.activate()
        for k in range(30):
            live.append(hal.read())
            hal.write(ActuatorCommand(0.2, 8.0 if k < 20 else 0.0))
    replay = hal_for(str(tlog))
    with replay:
        replay.activate()
        again = [replay.read() for _ in live]
        assert replay.params["MNT_HLEN_M"] == pytest.approx(0.5)
    for a, b in zip(live, again, strict=True):
        assert b.yaw_rad == a.yaw_rad
        np.testing.assert_array_equal(b.scan.angles_rad, a.scan.angles_rad)
        np.testing.assert_array_equal(b.scan.ranges_m, a.scan.ranges_m)
        assert b.light == a.light
        assert b.position_m == a.position_m
    stamps = np.array([f.stamp_s for f in again])
    assert np.all(np.diff(stamps) > 0)  # the log's own clock


def test_a_killed_robot_is_a_lost_link(bridge):
    hal = hal_for(bridge.agent_device, link_timeout_s=0.5)
    with hal:
        hal.activate()
        hal.read()
        bridge.popen.send_signal(signal.SIGKILL)
        bridge.popen.wait()
        t = time.monotonic()
        with pytest.raises(LinkLostError, match=r"no sensor frame from robot 1 in 0\.5 s"):
            for _ in range(100):
                hal.read()
        assert time.monotonic() - t < 1.5


def test_a_robot_that_restarts_is_reconnected_but_not_rearmed(bridge, tmp_path, fake_config):
    """A robot that rebooted comes back disarmed: the agent reads it again, but arming it is
    the operator's call, so no command goes to it."""
    hal = hal_for(bridge.agent_device, link_timeout_s=10.0)
    with hal:
        hal.activate()
        hal.read()
        bridge.popen.send_signal(signal.SIGKILL)
        bridge.popen.wait()
        again = start_bridge(tmp_path, hal_config=fake_config, port=bridge.port, name="again")
        try:
            for _ in range(60):  # the link comes back
                hal.read()
                hal.write(ActuatorCommand(0.0, 5.0))
            assert hal.hold is not None and "was disarmed by someone other" in hal.hold
            assert hal.counters()["mavlink"]["events"]["commands_held"] > 10
        finally:
            status = again.stop()
    assert status["events"].get("armed", 0) == 0
    assert status["events"].get("commands", 0) == 0


def operator(port: int) -> Any:
    """A ground station on the robot's link (the operator's), as system 255."""
    return c.open_connection(
        f"udpout:127.0.0.1:{port}", source_system=255, source_component=M.MAV_COMP_ID_MISSIONPLANNER
    )


def _disarm(conn: Any, target: int, arm: bool = False) -> None:
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    conn.mav.command_long_send(
        target, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0
    )


def test_an_operators_disarm_mid_run_is_not_undone(bridge):
    """The operator disarms the robot while the agent drives it: the robot stays stopped, the
    agent says why and sends no command until the operator arms it again."""
    hal = hal_for(bridge.agent_device)
    gcs = operator(bridge.port)
    try:
        with hal:
            hal.activate()
            for _ in range(20):
                hal.read()
                hal.write(ActuatorCommand(0.0, 8.0))
            assert hal.hold is None
            _disarm(gcs, hal.target)
            for _ in range(60):  # 3 s: the agent never arms it again
                hal.read()
                hal.write(ActuatorCommand(0.0, 8.0))
            held = hal.counters()["mavlink"]
            assert hal.hold == (
                "robot 1 was disarmed by someone other than this agent (an operator, or the "
                "firmware's own checks)"
            )
            assert held["events"]["held"] == 1 and held["events"]["commands_held"] >= 50
            assert not hal._robot_hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            _disarm(gcs, hal.target, arm=True)  # the operator arms it again
            for _ in range(20):
                hal.read()
                hal.write(ActuatorCommand(0.0, 8.0))
            assert hal.hold is None and hal.events["resumed"] == 1
    finally:
        gcs.close()
    time.sleep(0.3)
    status = bridge.stop()
    # One arm by the agent (at start) and one by the operator; the disarm at close is ours.
    assert status["events"]["armed"] == 2 and status["events"]["disarmed"] == 2


@pytest.mark.parametrize("rearm", [False, True])
def test_after_the_robots_link_failsafe_the_agent_rearms_only_if_configured(bridge, rearm):
    """The agent goes silent for longer than HB_LOSS_S (1.5 s): the robot's failsafe stops and
    disarms it. When heartbeats reach it again, the agent arms it only with
    rearm_after_failsafe."""
    hal = hal_for(bridge.agent_device, link_timeout_s=5.0, rearm_after_failsafe=rearm)
    with hal:
        hal.activate()
        for _ in range(10):
            hal.read()
            hal.write(ActuatorCommand(0.0, 8.0))
        time.sleep(2.5)  # no reads, no heartbeats
        for _ in range(80):
            hal.read()
            hal.write(ActuatorCommand(0.0, 8.0))
        assert hal.events["held"] == 1
        if rearm:
            assert hal.hold is None and hal.events["rearm_after_failsafe"] >= 1
        else:
            assert "by its link failsafe" in (hal.hold or "")
    status = bridge.stop()
    assert status["events"]["heartbeat_failsafe"] == 1
    assert status["events"]["armed"] == (2 if rearm else 1)


def test_a_robot_that_restarts_streaming_without_heartbeats_is_a_lost_link(
    bridge, tmp_path, fake_config
):
    """Back after a silence, the robot's heartbeat has heartbeat_timeout_s from its first
    packet (a restarted robot streams before its first heartbeat arrives); one that never
    sends it is a lost link then."""
    hal = hal_for(bridge.agent_device, link_timeout_s=10.0, heartbeat_timeout_s=2.0)
    with hal:
        hal.activate()
        hal.read()
        bridge.popen.send_signal(signal.SIGKILL)
        bridge.popen.wait()
        time.sleep(2.5)  # silent for longer than the heartbeat timeout
        again = start_bridge(
            tmp_path,
            hal_config=fake_config,
            port=bridge.port,
            name="again",
            script=broken_robot("no-heartbeat"),
        )
        try:
            # Frames again, the last heartbeat over 2.5 s old: not a lost link yet.
            hal.read()
            back = time.monotonic()
            with pytest.raises(LinkLostError, match=r"no heartbeat from robot 1 in 2 s"):
                for _ in range(1000):
                    hal.read()
            # 2 s from the robot's first packet again (which can come before its frames).
            assert time.monotonic() - back < 4.0
        finally:
            again.stop()


def test_no_heartbeat_is_reported_with_what_to_check():
    port = free_udp_port()
    hal = MavlinkHAL(MavlinkHALConfig(device=f"udpout:127.0.0.1:{port}", connect_timeout_s=0.5))
    with pytest.raises(c.NoHeartbeatError, match=r"no heartbeat from robot system 1 within 0\.5 s"):
        hal.configure()


def test_another_vehicle_type_is_refused():
    port = free_udp_port()
    quad = c.open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    stop = threading.Event()

    def pose_as_a_quadrotor() -> None:
        while not stop.is_set():
            quad.recv_match(blocking=True, timeout=0.05)  # learns where the agent is
            quad.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)

    t = threading.Thread(target=pose_as_a_quadrotor, daemon=True)
    t.start()
    try:
        hal = MavlinkHAL(MavlinkHALConfig(device=f"udpout:127.0.0.1:{port}", connect_timeout_s=3))
        with pytest.raises(c.WrongVehicleError, match="MAV_TYPE 2, not a ground rover"):
            hal.configure()
    finally:
        stop.set()
        t.join()
        quad.close()


def test_a_robot_signing_with_another_key_is_named(tmp_path, fake_config):
    b = start_bridge(tmp_path, "--signing-key", str(write_key(tmp_path / "robot.key")))
    wait_heartbeat(b)  # its heartbeats go out signed; this end does not check them
    hal = hal_for(
        b.agent_device, signing_key=write_key(tmp_path / "agent.key"), connect_timeout_s=2.0
    )
    try:
        with pytest.raises(c.SignatureRejectedError, match="does not verify with --signing-key"):
            hal.configure()
    finally:
        b.stop()


def test_a_missing_serial_port_is_named():
    hal = MavlinkHAL(MavlinkHALConfig(device="/dev/ttyNOPE7"))
    with pytest.raises(c.NoSuchDeviceError, match="no such port"):
        hal.configure()


def test_fixed_rangers_arrive_as_distance_sensors_and_make_the_same_scan(tmp_path):
    cfg = tmp_path / "rangers.toml"
    cfg.write_text(
        "rays = 5\nfov_deg = 180.0\nobstacles = [{x_m = 0.0, y_m = 0.9, radius_m = 0.3}]\n"
    )
    b = start_bridge(tmp_path, hal_config=cfg)
    wait_heartbeat(b)
    hal = hal_for(b.agent_device)
    try:
        with hal:
            hal.activate()
            for _ in range(5):
                frame = hal.read()
    finally:
        b.stop()
    np.testing.assert_allclose(frame.scan.angles_rad, np.radians([-90, -45, 0, 45, 90]))
    # The obstacle 0.6 m to the left (+90°); nothing within reach elsewhere.
    np.testing.assert_allclose(frame.scan.ranges_m, [np.inf, np.inf, np.inf, np.inf, 0.6])
    assert hal._scan is None  # no OBSTACLE_DISTANCE was sent
