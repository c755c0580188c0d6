"""Real MAVLink ends for the tests: firmware-bridge processes and broken robots on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav.hal.mavlink import contract as c
from sim_harness.serve.processes import free_udp_port

BIN = Path(sys.executable).parent
HERE = Path(__file__).resolve().parent
M = c.M


def fake_robot_config(path: Path) -> Path:
    """A fake robot facing 30°, the light 15° to its left, an obstacle ahead and to the left,
    at (0.4, -0.2) on a payload of half length 0.5 m, turned 90° on it."""
    path.write_text(
        "start_yaw_deg = 30.0\nlight_x_m = 5.0\nlight_y_m = 5.0\n"
        "mounting = [0.4, -0.2, 0.5, 90.0]\n"
        "obstacles = [{x_m = 1.0, y_m = 0.6, radius_m = 0.3}]\n"
    )
    return path


def write_key(path: Path) -> Path:
    path.write_text(os.urandom(32).hex() + "\n")
    return path


@dataclass
class BridgeProc:
    popen: subprocess.Popen[str]
    port: int
    tlog: Path
    err: Path

    @property
    def agent_device(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> dict[str, Any]:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        out, _ = self.popen.communicate(timeout=timeout_s)
        lines = [ln for ln in out.splitlines() if ln.strip()]
        assert lines, f"the bridge printed nothing; stderr: {self.err.read_text()[-2000:]}"
        return json.loads(lines[-1])


def start_bridge(
    tmp: Path,
    *extra: str,
    hal_config: Path | None = None,
    port: int | None = None,
    script: list[str] | None = None,
    name: str = "bridge",
) -> BridgeProc:
    """``firmware-bridge --hal fake`` listening on a loopback UDP port, recording a tlog
    (``script``: another program with the same options, e.g. a broken robot)."""
    port = port or free_udp_port()
    tlog = tmp / f"{name}-{port}.tlog"
    err = tmp / f"{name}-{port}.err"
    argv = script or [str(BIN / "firmware-bridge")]
    argv = [
        *argv,
        "--hal",
        "fake",
        "--team",
        "t",
        "--robot",
        "0",
        "--device",
        f"udpin:127.0.0.1:{port}",
        "--tlog",
        str(tlog),
        *(["--hal-config", str(hal_config)] if hal_config else []),
        *extra,
    ]
    p = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=open(err, "w"),  # noqa: SIM115 - the child holds it
        text=True,
    )
    return BridgeProc(p, port, tlog, err)


def broken_robot(fault: str) -> list[str]:
    return [sys.executable, str(HERE / "broken_robot.py"), "--fault", fault]


def wait_heartbeat(bridge: BridgeProc, timeout_s: float = 30.0) -> None:
    """Block until ``bridge`` answers a heartbeat (it has started); on failure, say whether
    it is still running and what it printed."""
    from coopnav.hal.mavlink.signing_setup import wait_rover

    conn = c.open_connection(
        f"udpout:127.0.0.1:{bridge.port}", source_system=200, source_component=c.AGENT_COMPONENT
    )
    try:
        if wait_rover(conn, None, timeout_s) is None:
            code = bridge.popen.poll()
            state = "still running" if code is None else f"exited with {code}"
            raise AssertionError(
                f"no heartbeat from a bridge on UDP port {bridge.port} in {timeout_s} s "
                f"({state}); its stderr: {bridge.err.read_text()[-2000:]!r}"
            )
    finally:
        conn.close()


def read_tlog(path: Path) -> list[tuple[float, Any]]:
    """Every packet of a .tlog with its timestamp (s since the epoch)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        if msg.get_type() != "BAD_DATA":
            out.append((msg._timestamp, msg))
    log.close()
    return out
