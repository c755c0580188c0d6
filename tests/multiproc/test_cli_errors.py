"""User errors of the multi-process commands: a clear message, exit status 2, no traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from coopnav.agent.cli import main as agent_main
from sim_harness.cli import main as sim_main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--hal", "sim", "--team", "bad team", "--robot", "0"], "--team 'bad team'"),
        (["--hal", "sim", "--team", "t", "--robot", "-1"], "--robot must be >= 0"),
        (["--hal", "sim", "--team", "t", "--robot", "1024"], "--robot must be >= 0 and <= 1023"),
        (["--hal", "fake", "--team", "t", "--robot", "0", "--comm-range-m", "0"], "--comm-range-m"),
        (["--hal", "fake", "--team", "t", "--robot", "0", "--mounting", "1,2"], "--mounting"),
        (
            ["--hal", "fake", "--team", "t", "--robot", "0", "--max-neighbours", "17"],
            "--max-neighbours",
        ),
        (
            ["--hal", "fake", "--team", "t", "--robot", "0", "--round-wait-ms", "-1"],
            "--round-wait-ms must be 0-1000",
        ),
        (
            ["--hal", "fake", "--team", "t", "--robot", "0", "--beacon-period-s", "1"],
            "beacon_period_s (1) must be shorter than stale_after_s (0.5)",
        ),
        (
            ["--hal", "fake", "--team", "t", "--robot", "0", "--beacon-period-s", "-1"],
            "--beacon-period-s",
        ),
        (["--hal", "fake", "--team", "t", "--robot", "0", "--team-key", "/nope"], "/nope"),
        (["--hal", "fake", "--team", "t", "--robot", "0", "--zenoh-config", "/nope"], "/nope"),
    ],
)
def test_agent_option_errors(argv, message, capsys) -> None:
    assert agent_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_agent_refuses_to_look_beyond_its_range_sensor(tmp_path: Path, capsys) -> None:
    # The fake robot's range sensor reaches 1.0 m; the controller is asked for 1.5 m.
    f = tmp_path / "fake.json"
    f.write_text('{"range_m": 1.0}')
    argv = ["--hal", "fake", "--team", "t", "--robot", "0", "--hal-config", str(f)]
    assert agent_main(argv) == 2
    err = capsys.readouterr().err
    assert "sensing.d_max_m (1.5 m) is beyond the reach of robot 0's range sensor (1 m" in err
    assert "Traceback" not in err


def test_agent_fake_config_errors_name_the_field(tmp_path: Path, capsys) -> None:
    f = tmp_path / "fake.json"
    f.write_text('{"rays": 0}')
    assert (
        agent_main(["--hal", "fake", "--team", "t", "--robot", "0", "--fake-config", str(f)]) == 2
    )
    err = capsys.readouterr().err
    # Reported as the controller's configuration is: the file, the field, the problem.
    assert "fake.json: rays: Input should be greater than or equal to 1" in err


def test_world_option_errors(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{mode: 3")
    argv = ["world", "--robots", "3", "--team", "t", "--zenoh-config", str(bad)]
    assert sim_main(argv) == 2
    assert "zenoh.json5: invalid Zenoh configuration" in capsys.readouterr().err
    assert sim_main(["world", "--robots", "0", "--team", "t"]) == 2
    assert "--robots" in capsys.readouterr().err


def test_agent_footprint_clearance_without_payload_width_is_a_user_error(
    tmp_path: Path, capsys
) -> None:
    cfg = tmp_path / "fp.toml"
    cfg.write_text("[sensing]\nfootprint_clearance = true\n")
    zenoh = tmp_path / "z.json5"
    zenoh.write_text('{mode: "peer", scouting: {multicast: {enabled: false}}}')
    base = ["--hal", "fake", "--team", "t", "--robot", "0", "--config", str(cfg)]
    base += ["--zenoh-config", str(zenoh)]
    assert agent_main(base) == 2
    err = capsys.readouterr().err
    assert "footprint_clearance" in err and "half width" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--hal", "mavlink", "--team", "t", "--robot", "0"], "device: Field required"),
        (
            ["--hal", "mavlink", "--team", "t", "--robot", "0", "--device", "/dev/ttyNOPE3"],
            "serial port /dev/ttyNOPE3: no such port",
        ),
        (
            ["--hal", "fake", "--team", "t", "--robot", "0", "--baud", "9600"],
            "--baud is an option of --hal mavlink, not --hal fake",
        ),
        (
            ["--hal", "mavlink", "--team", "t", "--robot", "0", "--device", "udp:x", "--baud", "0"],
            "--baud",
        ),
    ],
)
def test_agent_mavlink_option_errors(argv, message, capsys) -> None:
    assert agent_main([*argv, "--insecure"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_a_real_robots_agent_refuses_to_start_without_a_team_key(tmp_path: Path, capsys) -> None:
    argv = ["--hal", "mavlink", "--team", "t", "--robot", "0", "--device", "/dev/ttyNOPE5"]
    assert agent_main(argv) == 2
    err = capsys.readouterr().err
    # Why, how to make a key, and how to do without one; before the link is tried.
    assert "drives a real robot" in err and "secrets.token_hex(32)" in err, err
    assert "--insecure" in err and "ttyNOPE5" not in err, err
    # --insecure: it goes on to open the link (here: a port that is not there).
    assert agent_main([*argv, "--insecure"]) == 2
    assert "serial port /dev/ttyNOPE5: no such port" in capsys.readouterr().err
    # A key file that is not one, and both at once, are refused too.
    short = tmp_path / "short.key"
    short.write_text("abc")
    assert agent_main([*argv, "--team-key", str(short)]) == 2
    assert "a team key needs at least 16 bytes" in capsys.readouterr().err
    assert agent_main([*argv, "--team-key", str(short), "--insecure"]) == 2
    assert "not both" in capsys.readouterr().err
    # A simulated robot may run without one (a warning).
    sim = ["--hal", "fake", "--team", "t", "--robot", "0", "--baud", "9600"]
    assert agent_main(sim) == 2  # a later error: the key was not what stopped it
    assert "real robot" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--device", "/dev/ttyNOPE4"], "serial port /dev/ttyNOPE4: no such port"),
        (["--device", "udpin:127.0.0.1:0", "--param", "DEADMAN"], "--param 'DEADMAN': use NAME="),
        (["--device", "udpin:127.0.0.1:0", "--param", "NOPE=1"], "unknown parameter 'NOPE'"),
        (["--device", "udpin:127.0.0.1:0", "--param", "DEADMAN_S=9"], "outside 0.05..5"),
        (["--device", "udpin:127.0.0.1:0", "--signing-key", "/nope"], "--signing-key /nope"),
    ],
)
def test_bridge_option_errors(extra, message, capsys) -> None:
    from firmware_bridge.cli import main as bridge_main

    assert bridge_main(["--hal", "fake", "--team", "t", "--robot", "0", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_hil_refuses_a_bad_signing_key_before_starting_anything(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "k"
    bad.write_text("abcd")
    assert sim_main(["hil", "--robots", "3", "--signing-key", str(bad)]) == 2
    assert "need a 32-byte key" in capsys.readouterr().err


@pytest.mark.parametrize(
    "hal", [["--hal", "fake"], ["--hal", "mavlink", "--device", "udpin:127.0.0.1:14599"]]
)
def test_the_escape_settings_reach_the_agent_on_every_backend(hal, tmp_path: Path, capsys) -> None:
    """The escape's switch and settings are the controller configuration's: the agent
    reads them from --config whatever its HAL (coopnav.core.escape), and names a bad one."""
    cfg = tmp_path / "escape.toml"
    cfg.write_text("[escape]\nfollow_m = 3.0\n")
    assert agent_main([*hal, "--team", "t", "--robot", "0", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "escape.follow_m (3.0) must be smaller than sensing.d_max_m (1.5)" in err
    assert "escape.toml" in err and "Traceback" not in err
