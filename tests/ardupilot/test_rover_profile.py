"""The agent's ArduPilot path against ``firmware-bridge --profile ardupilot`` processes (stock
Rover with the shipped script, fake HAL) over UDP: real MAVLink bytes through pymavlink."""

from __future__ import annotations

import math
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from coopnav.core.types import ActuatorCommand
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.mavlink import MavlinkHAL
from coopnav.hal.mavlink.robot import open_robot
from coopnav.hal.registry import RobotContext
from tests.mavlink.link import (
    BIN,
    fake_robot_config,
    read_tlog,
    start_bridge,
    wait_heartbeat,
    write_key,
)

M = c.M
pytest.importorskip("lupa.lua54")


@pytest.fixture
def fake_config(tmp_path):
    return fake_robot_config(tmp_path / "fake.toml")


def rover(tmp_path, fake_config, *extra: str, name: str = "rover"):
    b = start_bridge(tmp_path, "--profile", "ardupilot", *extra, hal_config=fake_config, name=name)
    wait_heartbeat(b)
    return b


@pytest.fixture
def ardupilot(tmp_path, fake_config):
    b = rover(tmp_path, fake_config)
    yield b
    if b.popen.poll() is None:
        b.stop()


def config(device: str, **kw: Any) -> MavlinkHALConfig:
    return MavlinkHALConfig(device=device, **({"connect_timeout_s": 10.0} | kw))


def test_the_agent_takes_the_ardupilot_path_and_drives(ardupilot, tmp_path):
    tlog = tmp_path / "agent.tlog"
    robot = open_robot(config(ardupilot.agent_device, tlog=tlog), RobotContext("t", 0, 1))
    hal = robot.hal
    try:
        assert hal.autopilot == "ardupilot"
        assert robot.mounting.x_m == pytest.approx(0.4) and robot.mounting.half_length_m == 0.5
        assert hal.limits.steering_limit_rad == pytest.approx(math.radians(35.0), rel=1e-5)
        assert robot.period_s == pytest.approx(0.05)
        hal.activate()
        first = hal.read()
        assert first.light is not None  # 15° left, from four photodiodes through the script
        assert first.light.bearing_rad == pytest.approx(math.radians(15.0), abs=0.01)
        # eight 45° sectors: the obstacle ahead, the empty ones read nothing seen
        assert set(np.round(np.degrees(first.scan.angles_rad))) <= {
            -135,
            -90,
            -45,
            0,
            45,
            90,
            135,
            180,
        }
        assert np.isfinite(first.scan.ranges_m).sum() == 1 and np.isinf(first.scan.ranges_m).any()
        for _ in range(60):
            frame = hal.read()
            hal.write(ActuatorCommand(0.0, 10.0))
        assert math.dist(first.position_m, frame.position_m) > 0.3
        rates = hal.counters()["mavlink"]["rates_hz"]
        assert rates["ATTITUDE"] == pytest.approx(20.0, rel=0.2)  # asked for; 1 Hz before
        assert hal.hold is None
    finally:
        hal.close()
    time.sleep(0.3)
    status = ardupilot.stop()
    assert status["profile"] == "ardupilot" and status["events"]["commands"] > 40
    assert status["link"]["dropped"].get("param_queue_full", 0) == 0
    sent = [m for _, m in read_tlog(tlog) if m.get_srcSystem() == 255]
    kinds = {m.get_type() for m in sent}
    assert "PARAM_REQUEST_LIST" not in kinds  # by name only
    reads = {c.param_id(m) for m in sent if m.get_type() == "PARAM_REQUEST_READ"}
    assert {"SYSID_MYGCS", "CN_MNT_X_M", "CN_DEADMAN_S"} <= reads
    commands = [m for m in sent if m.get_type() == "COMMAND_LONG"]
    intervals = {int(m.param1): m.param2 for m in commands if m.command == 511}
    assert intervals[M.MAVLINK_MSG_ID_ATTITUDE] == 50_000
    assert M.MAVLINK_MSG_ID_DISTANCE_SENSOR in intervals
    modes = [m for m in commands if m.command == M.MAV_CMD_DO_SET_MODE]
    assert modes and modes[0].param2 == c.ROVER_MANUAL
    first_arm = next(i for i, m in enumerate(commands) if m.command == 400)
    assert commands.index(modes[0]) < first_arm  # MANUAL before arming


def test_streams_are_rovers_defaults_until_asked(ardupilot):
    """1 Hz ATTITUDE and proximity sectors (orientation 0-7, ids from 10, an empty sector
    exactly max_distance), no OBSTACLE_DISTANCE, no LOCAL_POSITION_NED."""
    conn = c.open_connection(ardupilot.agent_device, source_system=255, source_component=191)
    seen: dict[str, list[Any]] = {}
    try:
        end = time.monotonic() + 4.0
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() > next_hb:
                next_hb = time.monotonic() + 0.5
                conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = conn.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                seen.setdefault(m.get_type(), []).append(m)
    finally:
        conn.close()
    hb = seen["HEARTBEAT"][-1]
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == c.ROVER_HOLD
    assert 2 <= len(seen["ATTITUDE"]) <= 6
    ds = seen["DISTANCE_SENSOR"]
    assert {m.orientation for m in ds} <= set(range(8)) and {m.id for m in ds} <= set(range(10, 18))
    assert any(m.current_distance == m.max_distance for m in ds)
    assert "OBSTACLE_DISTANCE" not in seen and "LOCAL_POSITION_NED" not in seen
    names = {c.text(m.name) for m in seen.get("NAMED_VALUE_FLOAT", [])}
    assert {"LIGHT", "CN_WHY", "CN_STEER", "CN_THR"} <= names


def test_an_operators_disarm_and_mode_change_are_not_undone(ardupilot):
    hal = MavlinkHAL(config(ardupilot.agent_device))
    gcs = c.open_connection(ardupilot.agent_device, source_system=250, source_component=190)
    try:
        with hal:
            hal.activate()
            for _ in range(20):
                hal.read()
                hal.write(ActuatorCommand(0.0, 8.0))
            # Another ground station (the operator's, system 250) selects HOLD.
            gcs.mav.command_long_send(
                1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, c.ROVER_HOLD, 0, 0, 0, 0, 0
            )
            for _ in range(60):
                hal.read()
                hal.write(ActuatorCommand(0.0, 8.0))
            assert hal.hold == (
                "robot 1 was switched to mode 4 by someone other than this agent (an "
                "operator, or the firmware's own checks)"
            )
            assert hal._robot_hb.custom_mode == c.ROVER_HOLD  # not set back to MANUAL
            assert hal.events["commands_held"] >= 50
    finally:
        gcs.close()
    status = ardupilot.stop()
    assert status["mode"] == c.ROVER_HOLD and status["events"]["mode_0"] == 1


def test_the_scripts_deadman_stops_the_drive_when_the_agent_hangs(ardupilot):
    hal = MavlinkHAL(config(ardupilot.agent_device))
    with hal:
        hal.activate()
        for _ in range(30):
            hal.read()
            hal.write(ActuatorCommand(0.0, 8.0))
        last = time.time()
        time.sleep(1.0)  # the agent hangs: no commands, no heartbeats
    status = ardupilot.stop()
    applied = [
        (t, m.y)
        for t, m in read_tlog(ardupilot.tlog)
        if m.get_type() == "DEBUG_VECT" and c.debug_name(m) == c.APPLIED_NAME and t > last
    ]
    stop = next(t for t, drive in applied if drive == 0.0)
    assert stop - last <= 0.3 + 0.06  # CN_DEADMAN_S and one 20 ms cycle of the script, and one tick
    assert status["events"]["commands"] >= 30


def test_without_the_script_the_agent_says_what_is_missing(tmp_path, fake_config):
    b = rover(tmp_path, fake_config, "--no-script", name="bare")
    try:
        with pytest.raises(c.MavlinkError, match=r"no MNT_HLEN_M parameter.*--hal-config"):
            open_robot(config(b.agent_device), RobotContext("t", 0, 1))
        # With its mounting given, the same robot runs.
        robot = open_robot(
            config(b.agent_device, mounting=(0.4, -0.2, 0.5, 90.0)), RobotContext("t", 0, 1)
        )
        with robot.hal as hal:
            hal.activate()
            assert hal.read().light is None  # no script, no light
    finally:
        b.stop()


def test_a_release_with_the_new_names_and_a_gcs_id_that_is_not_ours(tmp_path, fake_config):
    b = rover(tmp_path, fake_config, "--new-param-names", name="new")
    try:
        robot = open_robot(config(b.agent_device), RobotContext("t", 0, 1))
        assert robot.hal.param_reads["MAV_GCS_SYSID"] == 255.0
        assert robot.hal.param_reads["SYSID_MYGCS"] is None
        robot.hal.close()
        with pytest.raises(c.MavlinkError, match=r"MANUAL_CONTROL only from MAV_GCS_SYSID = 255"):
            open_robot(config(b.agent_device, sysid=254), RobotContext("t", 0, 1))
    finally:
        b.stop()


def test_signing_setup_installs_the_agents_key(ardupilot, tmp_path):
    key = tmp_path / "link.key"
    p = subprocess.run(
        [
            str(BIN / "coopnav-signing-setup"),
            "--device",
            ardupilot.agent_device,
            "--signing-key",
            str(key),
            "--new",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    assert "signs with the key" in p.stdout
    robot = open_robot(config(ardupilot.agent_device, signing_key=key), RobotContext("t", 0, 1))
    with robot.hal as hal:
        hal.activate()
        hal.read()
        assert hal.signing.good > 10 and hal.signing.forged == 0
    with pytest.raises(c.SignatureRejectedError, match="signs its packets"):  # no key: said
        open_robot(config(ardupilot.agent_device, connect_timeout_s=3.0), RobotContext("t", 0, 1))
    status = ardupilot.stop()
    assert status["events"]["setup_signing"] >= 1 and status["link"]["signing"]["unsigned"] > 0


def test_a_passphrase_gives_the_key_mavproxy_installs(tmp_path):
    from coopnav.hal.mavlink.signing_setup import key_from_passphrase

    assert key_from_passphrase("abc") == bytes.fromhex(
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"  # SHA-256("abc")
    )
    key = write_key(tmp_path / "k")  # any agent key file still reads
    assert len(c.read_signing_key(key)) == 32


def test_sigterm_stops_the_rover_while_its_script_runs(tmp_path, fake_config):
    """A signal that lands inside a binding must not be caught by the script's pcall."""
    import signal

    for k in range(3):
        b = rover(tmp_path, fake_config, name=f"sig{k}")
        time.sleep(0.2 + 0.13 * k)
        t = time.monotonic()
        status = b.stop(signal.SIGTERM, timeout_s=5.0)
        assert b.popen.returncode == 0 and status["stopped"] == "signal SIGTERM"
        assert time.monotonic() - t < 3.0


def test_signing_setup_names_what_is_wrong(tmp_path):
    from sim_harness.serve.processes import free_udp_port

    def setup(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(BIN / "coopnav-signing-setup"), *args], capture_output=True, text=True, timeout=30
        )

    nobody = f"udpout:127.0.0.1:{free_udp_port()}"
    p = setup("--device", nobody, "--signing-key", str(tmp_path / "k"), "--new", "--timeout-s", "1")
    assert p.returncode == 1 and "no heartbeat from a ground rover within 1 s" in p.stderr
    assert len(c.read_signing_key(tmp_path / "k")) == 32  # the new key was written
    p = setup("--device", nobody, "--signing-key", str(tmp_path / "none"))
    assert p.returncode == 2 and "--signing-key" in p.stderr and "none" in p.stderr
    p = setup("--device", "/dev/nonexistent", "--signing-key", str(tmp_path / "k"))
    assert p.returncode == 2 and "no such port" in p.stderr
