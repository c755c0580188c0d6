"""firmware-bridge as the robot: the deadman measured from its own record when its agent
process is killed, signing under attack, and the default streams on a 57600-baud line."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import pytest

from coopnav.core.types import ActuatorCommand
from coopnav.hal.fake.config_fake import FakeHALConfig
from coopnav.hal.fake.fake import open_robot as open_fake
from coopnav.hal.mavlink import contract as c
from coopnav.hal.mavlink.config_mavlink import MavlinkHALConfig
from coopnav.hal.mavlink.mavlink import MavlinkHAL
from coopnav.hal.mavlink.serial_line import SerialLine
from coopnav.hal.registry import RobotContext
from firmware_bridge.bridge import Bridge, BridgeConfig
from tests.mavlink.link import BIN, free_udp_port, read_tlog, start_bridge, wait_heartbeat

M = c.M


def test_killing_the_agent_stops_the_robot_within_the_deadman(tmp_path):
    bridge = start_bridge(tmp_path)
    wait_heartbeat(bridge)
    agent = subprocess.Popen(
        [
            str(BIN / "coopnav-agent"),
            "--hal",
            "mavlink",
            "--device",
            bridge.agent_device,
            "--team",
            "t",
            "--robot",
            "0",
            "--hal-config",
            str(_mounted(tmp_path)),
            "--zenoh-config",
            str(_no_zenoh_peers(tmp_path)),
            "--insecure",  # a robot of its own: no teammate to forge
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp_path / "agent.err", "w"),  # noqa: SIM115
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and _commands(bridge.tlog) < 40:
            time.sleep(0.2)
        assert _commands(bridge.tlog) >= 40, (tmp_path / "agent.err").read_text()[-2000:]
        agent.send_signal(signal.SIGKILL)
        agent.wait(timeout=10)
        time.sleep(1.0)
    finally:
        if agent.poll() is None:
            agent.kill()
    bridge.stop()
    record = read_tlog(bridge.tlog)
    last_cmd = max(t for t, m in record if m.get_type() == "MANUAL_CONTROL")
    driving_at_kill = [
        m.y for t, m in record if _applied(m) and t <= last_cmd and m.z == c.APPLIED_COMMAND
    ]
    assert driving_at_kill[-1] > 0, "the agent was driving when it was killed"
    stop = min(t for t, m in record if _applied(m) and t > last_cmd and m.y == 0.0)
    why = next(m.z for t, m in record if _applied(m) and t == stop)
    # The bridge checks its deadman every HAL period (1/60 s here).
    assert c.DEFAULT_DEADMAN_S - 0.02 <= stop - last_cmd <= c.DEFAULT_DEADMAN_S + 0.05
    assert why == c.APPLIED_DEADMAN


def _applied(m) -> bool:
    return m.get_type() == "DEBUG_VECT" and c.debug_name(m) == c.APPLIED_NAME


def _commands(tlog) -> int:
    try:
        return sum(m.get_type() == "MANUAL_CONTROL" for _, m in read_tlog(tlog))
    except Exception:  # the file is being written
        return 0


def _mounted(tmp_path):
    path = tmp_path / "mavlink.toml"
    path.write_text("connect_timeout_s = 20.0\n")
    return path


def _no_zenoh_peers(tmp_path):
    from coopnav.transport.zenoh_session import loopback_config_text

    path = tmp_path / "zenoh.json5"
    path.write_text(loopback_config_text(0, []))
    return path


class InProcessBridge:
    """A Bridge over the fake HAL on a loopback UDP port, run in a thread."""

    def __init__(self, key: bytes | None = None, tmp=None) -> None:
        self.port = free_udp_port()
        key_file = None
        if key is not None:
            key_file = tmp / "bridge.key"
            key_file.write_text(key.hex())
        robot = open_fake(FakeHALConfig(clock="wall"), RobotContext("t", 0, 1))
        self.bridge = Bridge(
            robot,
            0,
            BridgeConfig(device=f"udpin:127.0.0.1:{self.port}", signing_key=key_file),
        )
        self.thread = threading.Thread(target=self.bridge.run, daemon=True)
        self.thread.start()

    def close(self) -> dict:
        self.bridge.stop()
        self.thread.join(timeout=5)
        status = self.bridge.status()
        self.bridge.close()
        return status


def test_forged_unsigned_and_replayed_commands_are_refused_and_the_signed_agent_drives(tmp_path):
    key = os.urandom(32)
    ib = InProcessBridge(key, tmp_path)
    agent = c.open_connection(
        f"udpout:127.0.0.1:{ib.port}", source_system=255, source_component=191
    )
    c.harden_signing(agent, key, c.SigningCounters())
    attacker = c.open_connection(
        f"udpout:127.0.0.1:{ib.port}", source_system=255, source_component=191
    )
    fake = ib.bridge.hal
    try:
        arm = M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        agent.mav.send(arm)
        agent.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        time.sleep(0.3)
        assert ib.bridge.armed
        captured = M.MAVLink_manual_control_message(1, 0, 0, 900, 0, 0).pack(agent.mav)
        agent.write(captured)
        time.sleep(0.1)
        applied = ib.bridge.events["commands"]
        assert applied == 1
        link = agent.mav.signing.link_id
        forged = M.MAVLink(None, 255, 191)
        forged.signing.secret_key, forged.signing.sign_outgoing = os.urandom(32), True
        forged.signing.link_id = link
        forged.signing.timestamp = c.signing_now() + 50 * 365 * 86400 * 100_000  # far future
        unsigned = M.MAVLink(None, 255, 191)
        for _ in range(5):
            attacker.write(M.MAVLink_manual_control_message(1, 0, 0, -900, 0, 0).pack(forged))
            attacker.write(M.MAVLink_manual_control_message(1, 0, 0, -900, 0, 0).pack(unsigned))
            attacker.write(captured)  # the agent's own packet, replayed
        time.sleep(0.3)
        assert ib.bridge.events["commands"] == applied  # none of them
        x0 = fake.x_m
        for _ in range(20):  # the real agent still drives: not locked out
            agent.mav.send(M.MAVLink_manual_control_message(1, 0, 0, 900, 0, 0))
            agent.mav.heartbeat_send(
                M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4
            )
            time.sleep(0.05)
        assert ib.bridge.events["commands"] == applied + 20
        assert fake.x_m > x0 + 0.2
    finally:
        status = ib.close()
        agent.close()
        attacker.close()
    signing = status["link"]["signing"]
    assert signing["forged"] >= 5 and signing["unsigned"] >= 5 and signing["replayed"] >= 5


@pytest.mark.parametrize("signed", [False, True])
def test_the_default_streams_fit_a_57600_baud_serial_line_and_the_robot_drives(tmp_path, signed):
    line = SerialLine(57600)
    key_args, key_file = [], None
    if signed:
        key_file = tmp_path / "link.key"
        key_file.write_text(os.urandom(32).hex())
        key_args = ["--signing-key", str(key_file)]
    bridge = subprocess.Popen(
        [
            str(BIN / "firmware-bridge"),
            "--hal",
            "fake",
            "--team",
            "t",
            "--robot",
            "0",
            "--device",
            line.a_path,
            "--baud",
            "57600",
            *key_args,
        ],
        stdout=subprocess.PIPE,
        stderr=open(tmp_path / "bridge.err", "w"),  # noqa: SIM115 - the child holds it
        text=True,
    )
    try:
        hal = MavlinkHAL(
            MavlinkHALConfig(
                device=line.b_path, baud=57600, signing_key=key_file, connect_timeout_s=20
            )
        )
        with hal:
            hal.activate()
            first = hal.read()
            line.restart_counts()  # past the parameter burst of connecting
            t0 = time.monotonic()
            frames = 0
            while time.monotonic() - t0 < 6.0:
                frame = hal.read()
                hal.write(ActuatorCommand(0.1, 10.0))
                hal.telemetry(_Output())
                frames += 1
        moved = abs(frame.position_m[0] - first.position_m[0]) + abs(
            frame.position_m[1] - first.position_m[1]
        )
    finally:
        bridge.send_signal(signal.SIGTERM)
        bridge.communicate(timeout=10)
        counters = line.counters()
        line.close()
    assert moved > 1.0
    assert frames >= 0.9 * 20 * 6  # ATTITUDE at 20 Hz kept its rate
    use = line.utilisation()
    assert use["a→b"] <= 1.0 - c.SPARE, counters  # robot → agent
    assert use["b→a"] <= 1.0 - c.SPARE, counters
    # A line that carries what is offered builds no queue: a packet waits at most for the
    # others of its burst (a 20 Hz frame is under 600 bytes: about 100 ms at 57600 baud).
    assert max(counters["max_delay_ms"].values()) < 120.0, counters


class _Output:
    """A controller output, as the agent's telemetry sends it."""

    theta_social_rad = 0.3
    heading_error_rad = 0.1
    state = "forward"
    obstacle = None

    class message:  # noqa: N801
        backtrack_dir = -1


def test_a_serial_port_that_vanishes_is_a_lost_link_not_a_crash(tmp_path):
    """The line's far end goes (a USB adapter pulled): the backend tries to reopen the
    port, and when it cannot, says the link is lost within its timeout."""
    from coopnav.hal.base import LinkLostError

    line = SerialLine(57600)
    bridge = subprocess.Popen(
        [str(BIN / "firmware-bridge"), "--hal", "fake", "--team", "t", "--robot", "0",
         "--device", line.a_path],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    hal = MavlinkHAL(MavlinkHALConfig(device=line.b_path, connect_timeout_s=20, link_timeout_s=1))
    try:
        with hal:
            hal.activate()
            hal.read()
            line.close()  # both pseudo-terminals go, as the adapter's device would
            t = time.monotonic()
            with pytest.raises(LinkLostError):
                for _ in range(200):
                    hal.read()
            assert time.monotonic() - t < 3.0
    finally:
        bridge.kill()
        bridge.wait(timeout=10)
