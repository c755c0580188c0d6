"""The conformance suite passes against firmware-bridge and fails, naming the check,
against deliberately broken robots."""

from __future__ import annotations

import subprocess
import sys

from tests.mavlink.link import broken_robot, start_bridge, wait_heartbeat, write_key


def conformance(port: int, *extra: str) -> tuple[int, str]:
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "firmware_bridge.conformance",
            "--device",
            f"udpout:127.0.0.1:{port}",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return p.returncode, p.stdout + p.stderr


def check(tmp_path, *bridge_args: str, script: list[str] | None = None, key=None):
    """The suite against a firmware-bridge (``script``: a broken robot) started with
    ``bridge_args``, signed with ``key`` when given: (exit status, output, verdicts)."""
    signing = ["--signing-key", str(key)] if key is not None else []
    b = start_bridge(tmp_path, *bridge_args, *signing, script=script)
    try:
        wait_heartbeat(b)
        code, out = conformance(b.port, *signing)
    finally:
        b.stop()
    return code, out, verdicts(out)


def verdicts(out: str) -> dict[str, str]:
    rows = {}
    for line in out.splitlines():
        for verdict in ("PASS", "FAIL", "skip", "UNJUDGED"):
            name, sep, _ = line.partition(f"  {verdict}  ")
            if sep:
                rows[name.strip()] = verdict
    return rows


def test_the_bridge_passes_every_check_signed(tmp_path):
    code, out, v = check(tmp_path, key=write_key(tmp_path / "k"))
    assert code == 0, out
    assert len(v) == 10 and set(v.values()) == {"PASS"}, out


def test_a_robot_without_a_heartbeat_fails_the_heartbeat_check(tmp_path):
    b = start_bridge(tmp_path, script=broken_robot("no-heartbeat"))
    try:
        code, out = conformance(b.port)
    finally:
        b.stop()
    assert code == 1
    assert verdicts(out)["heartbeat"] == "FAIL", out
    assert "no heartbeat from any ground rover" in out


def test_a_robot_that_ignores_the_deadman_fails_the_deadman_check_only(tmp_path):
    code, out, v = check(tmp_path, script=broken_robot("no-deadman"))
    assert code == 1
    assert v["deadman"] == "FAIL", out
    assert "still driving" in out
    assert [n for n, x in v.items() if x == "FAIL"] == ["deadman"], out


def test_a_robot_that_never_says_what_it_applies_is_not_judged_rather_than_passed(tmp_path):
    code, out, v = check(tmp_path, script=broken_robot("no-applied"))
    assert code == 1, out
    for name in ("command response", "deadman", "foreign commands"):
        assert v[name] == "UNJUDGED", out
    assert "neither DEBUG_VECT APPLIED nor SERVO_OUTPUT_RAW" in out
    assert "INCOMPLETE: " in out and "not judged: command response, deadman" in out


def test_stock_ardupilot_with_the_script_passes_judged_by_servo_output_raw(tmp_path):
    code, out, v = check(tmp_path, "--profile", "ardupilot", key=write_key(tmp_path / "k"))
    assert code == 0, out
    assert len(v) == 11 and set(v.values()) == {"PASS"}, out
    assert "(SERVO_OUTPUT_RAW)" in out and "; SERVO_OUTPUT_RAW)" in out  # command, deadman


def test_stock_ardupilot_without_the_script_fails_on_one_line(tmp_path):
    code, out, v = check(tmp_path, "--profile", "ardupilot", "--no-script")
    assert code == 1
    assert v["coopnav script"] == "FAIL"
    errors = [ln for ln in out.splitlines() if ln.startswith("error: ")]
    assert errors == [
        "error: the coopnav script is not running on this ArduPilot robot: no CN_* parameters "
        "and no LIGHT stream (copy coopnav.lua to APM/scripts, set SCR_ENABLE = 1, reboot: "
        "docs/ardupilot.md)"
    ]
