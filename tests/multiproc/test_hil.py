"""Hardware-in-the-loop: ``coopnav-sim hil`` runs the world, a firmware bridge and a MAVLink
agent per robot as separate processes (signed MAVLink over UDP on loopback, Zenoh between
the agents), and the team reaches the goal."""

from __future__ import annotations

import json
import os
import subprocess
import threading
from pathlib import Path
from typing import Any

from sim_harness.serve.processes import free_tcp_port
from sim_harness.view.watch import Watched, watch
from tests.multiproc.team import BIN, ROOT, short_arena


def run_hil(tmp_path: Path, *options: str) -> tuple[dict[str, Any], Path]:
    """``coopnav-sim hil`` on the short course, signed, three robots: its result (the run
    exited 0, reached the goal without a major collision, every process exited 0) and
    its --out folder."""
    key = tmp_path / "link.key"
    key.write_text(os.urandom(32).hex())
    out = tmp_path / "out"
    argv = [str(BIN / "coopnav-sim"), "hil", "--arena", str(short_arena(tmp_path / "short.json"))]
    argv += ["--robots", "3", "--signing-key", str(key), "--out", str(out), "--json", *options]
    p = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert lines, p.stderr[-3000:]
    result = json.loads(lines[-1])
    hil = result["hil"]
    assert p.returncode == 0, json.dumps(hil, indent=1)[-4000:]
    assert result["reached"] and result["collisions"]["major"] == 0
    assert set(hil["exit_status"].values()) == {0}
    return result, out


def test_a_team_of_three_reaches_the_goal_hardware_in_the_loop(tmp_path):
    """The agents start 2.5 s apart, as robots that boot apart: the first ones' robots
    keep streaming while the world waits for the last controller. Watched live: the
    world process serves the scene."""
    port = free_tcp_port()
    seen: list[Watched] = []
    client = threading.Thread(
        target=lambda: seen.append(watch(f"ws://127.0.0.1:{port}", None, connect_timeout_s=120))
    )
    client.start()
    result, out = run_hil(tmp_path, "--agent-gap-s", "2.5", "--live", f"127.0.0.1:{port}")
    client.join(timeout=30)
    assert seen and seen[0].counts["/tf"] > 20 and seen[0].counts["/scene/team"] >= 1
    hil = result["hil"]
    for k in ("0", "1", "2"):
        link = hil["links"][k]
        assert link["agent"]["stopped"] == "robot 1 is powering off".replace("1", str(int(k) + 1))
        assert link["agent"]["frames"] > 100 and link["bridge"]["events"]["commands"] > 100
        signing = link["bridge"]["signing"]
        assert signing["good"] > 100 and signing["forged"] == 0 and signing["unsigned"] == 0
        assert link["bridge"]["max_tx_utilisation"] <= 0.7
    # Each robot's negotiation went over Zenoh between the agents.
    assert (out / "record.mcap").exists() and (out / "bridge0.tlog").stat().st_size > 10_000
    assert result["convergence_error_deg"] < 10.0


def test_stock_ardupilot_rovers_reach_the_goal_over_57600_baud_serial_signed(tmp_path):
    """``--profile ardupilot``: each robot behaves as stock Rover with the shipped script; the
    agents take their ArduPilot path (MANUAL mode, rates asked, parameters read by name),
    over pseudo-terminal serial lines at 57600 baud, signed."""
    from coopnav.hal.mavlink import contract as c
    from tests.mavlink.link import read_tlog

    result, out = run_hil(tmp_path, "--profile", "ardupilot", "--serial", "--baud", "57600")
    hil = result["hil"]
    assert hil["transport"] == "serial"
    for k in ("0", "1", "2"):
        link = hil["links"][k]
        assert (
            link["bridge"]["profile"] == "ardupilot" and link["agent"]["autopilot"] == "ardupilot"
        )
        assert link["agent"]["hold"] is None and link["bridge"]["max_tx_utilisation"] <= 0.7
        assert link["bridge"]["signing"]["forged"] == 0 and link["bridge"]["signing"]["good"] > 100
        sent = [m for _, m in read_tlog(out / f"agent{k}.tlog") if m.get_srcSystem() == 255]
        commands = [m for m in sent if m.get_type() == "COMMAND_LONG"]
        assert any(m.command == c.M.MAV_CMD_DO_SET_MODE and m.param2 == 0 for m in commands)
        assert {int(m.param1) for m in commands if m.command == 511} >= {30, 132}
        reads = {c.param_id(m) for m in sent if m.get_type() == "PARAM_REQUEST_READ"}
        assert "CN_MNT_HLEN_M" in reads and "SYSID_MYGCS" in reads
        assert not any(m.get_type() == "PARAM_REQUEST_LIST" for m in sent)
