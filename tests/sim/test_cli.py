"""coopnav-sim as a user runs it: real subprocesses."""

import json
import subprocess
import sys

BIN = [sys.executable, "-m", "sim_harness.cli"]


def sim(*args, cwd=None):
    return subprocess.run([*BIN, *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def test_run_json_and_outputs(tmp_path):
    arena = tmp_path / "a.json"
    arena.write_text(
        json.dumps(
            {
                "name": "cli",
                "size_m": [14, 8],
                "start": {"x_m": 2, "y_m": 4, "yaw_deg": 0},
                "goals": [{"x_m": 9, "y_m": 4}],
                "goal_radius_m": 1.0,
            }
        )
    )
    out = tmp_path / "out"
    p = sim("run", "--arena", str(arena), "--json", "--out", str(out))
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout.strip().splitlines()[-1])
    for key in (
        "reached",
        "completion_time_s",
        "sim_time_s",
        "wall_time_s",
        "collisions",
        "heading_error_deg",
        "convergence_error_deg",
        "cooperation",
        "robots",
        "failed",
    ):
        assert key in result, key
    assert result["reached"] is True and result["robots"] == 3 and result["failed"] == 0
    assert set(result["collisions"]) == {"major", "minor"}
    assert 0.0 <= result["cooperation"] <= 1.0
    for name in ("result.json", "record.mcap", "trajectory.png"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "trajectory.png").read_bytes()[:4] == b"\x89PNG"


def test_user_errors_exit_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        '{"name": "x", "size_m": [10, 10], "start": {"x_m": 1, "y_m": 1},'
        ' "goals": [{"x_m": 5, "y_m": 5}], "goal_radius_m": -1}'
    )
    p = sim("run", "--arena", str(bad))
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    assert f"{bad}: goal_radius_m: Input should be greater than 0" in p.stderr
    cfg = tmp_path / "c.toml"
    cfg.write_text("[sensing]\nd_max_m = -2\n")
    p = sim("run", "--arena-seed", "1", "--config", str(cfg))
    assert p.returncode == 2 and "sensing.d_max_m" in p.stderr and "Traceback" not in p.stderr
    p = sim("run", "--arena-seed", "1", "--goal", "7")
    assert p.returncode == 2 and "goal 7 does not exist" in p.stderr
    # A lone robot cannot move the payload: refused, with the reason.
    p = sim("run", "--robots", "1")
    assert p.returncode == 2 and "at least 2 robots" in p.stderr and "dragging" in p.stderr
    for sizes in ("1,3", "three"):
        p = sim("bench", "scalability", "--sizes", sizes, "--out", str(tmp_path / "b"))
        assert p.returncode == 2 and "--sizes" in p.stderr and "Traceback" not in p.stderr
    # The controller is told the range sensor's reach (1.5 m) and refuses to look further.
    cfg.write_text("[sensing]\nd_max_m = 2.5\n")
    p = sim("run", "--arena-seed", "1", "--config", str(cfg), "--max-time-s", "1")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "sensing.d_max_m (2.5 m) is beyond the reach" in p.stderr and "1.5 m" in p.stderr


def test_arena_command_writes_an_editable_file(tmp_path):
    out = tmp_path / "arena.json"
    p = sim("arena", "--seed", "3", "--out", str(out))
    assert p.returncode == 0, p.stderr
    data = json.loads(out.read_text())
    assert data["name"] == "random-3" and len(data["goals"]) == 5


def test_summary_says_where_the_wall_time_went():
    from sim_harness.cli.options import summary_paragraph

    r = {
        "reached": True,
        "distance_m": 12.0,
        "completion_time_s": 50.0,
        "sim_time_s": 50.0,
        "robots": 3,
        "failed": 0,
        "arena": "a",
        "collisions": {"major": 0, "minor": 1},
        "heading_error_deg": 3.0,
        "convergence_error_deg": 0.5,
        "cooperation": 0.97,
        "wall_time_s": 4.0,
        "rtf": 12.5,
        "wall_breakdown_s": {
            "agents": 1.0,
            "physics": 2.2,
            "collisions": 0.1,
            "record": 0.4,
            "other": 0.3,
        },
    }
    text = summary_paragraph(r, None)
    assert "(real-time factor 12.5; physics 55%, robots 25%, record 10%)" in text
    del r["wall_breakdown_s"]  # a result without the breakdown: the factor alone
    assert "(real-time factor 12.5)." in summary_paragraph(r, None)
