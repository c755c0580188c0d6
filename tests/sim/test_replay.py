"""Replaying a record's commands open loop reproduces its physics (real pybullet)."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest

from sim_harness.episode.record import RunRecorder, load_record
from sim_harness.episode.replay import ReplayError, replay
from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A run that steers round an obstacle with one failed robot, and its record."""
    from tests.sim.conftest import arena

    out = tmp_path_factory.mktemp("replay")
    a = arena(obstacles=[(7.0, 5.2, 0.6)], goal=(12.0, 5.0))
    result = run_team(
        RunSpec(arena=a, robots=4, fail=[2], max_time_s=12.0, plot=False, out_dir=out)
    )
    return result, out / "record.mcap"


def test_a_replay_follows_the_recorded_path_exactly(recorded):
    result, path = recorded
    rec = load_record(path)
    steering = {
        round(r["steering_rad"], 2) for s in rec["/robots"] for r in s["robots"] if not r["failed"]
    }
    assert len(steering) > 3, "the run must steer for the replay to prove anything"
    res = replay(rec)
    assert res.reproduced
    assert res.max_deviation_m == 0.0  # pybullet is deterministic: bit for bit
    assert res.steps == len(rec["/payload"])
    # Up to the last recorded step (the run's final physics step left no record).
    assert res.sim_time_s == pytest.approx(rec["/payload"][-1]["t_s"])
    assert res.sim_time_s == pytest.approx(result["sim_time_s"] - 1.0 / 60)
    assert res.physics_wall_s > 0.0


def test_an_edited_command_shows_as_a_deviation_after_it(recorded):
    _, path = recorded
    rec = load_record(path)
    edited = copy.deepcopy(rec)
    at = 120
    row = next(r for r in edited["/robots"][at]["robots"] if not r["failed"])
    row["steering_rad"] = -row["steering_rad"] if abs(row["steering_rad"]) > 0.1 else 0.5
    res = replay(edited)
    assert not res.reproduced
    assert res.first_deviation_step is not None and res.first_deviation_step > at
    assert res.first_deviation_t_s == pytest.approx(res.first_deviation_step / 60.0)


def test_a_failure_the_replay_leaves_out_changes_the_path(recorded):
    _, path = recorded
    rec = load_record(path)
    edited = copy.deepcopy(rec)
    edited["/run"][0]["failed"] = []
    for step in edited["/robots"]:
        for r in step["robots"]:
            r["failed"] = False  # robot 2 never commanded: its motors stay free, not braked
    assert not replay(edited).reproduced


def test_a_record_that_cannot_be_rebuilt_is_refused_with_what_it_lacks(recorded):
    _, path = recorded
    rec = load_record(path)
    old = copy.deepcopy(rec)
    del old["/run"][0]["physics"]
    with pytest.raises(ReplayError, match="lacks physics"):
        replay(old)
    short = copy.deepcopy(rec)
    short["/robots"] = short["/robots"][:-5]
    with pytest.raises(ReplayError, match="one per control step"):
        replay(short)
    with pytest.raises(ReplayError, match="no /run"):
        replay({"/payload": [], "/robots": []})


def _sim(*args):
    return subprocess.run(
        [sys.executable, "-m", "sim_harness.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_replay_command(recorded, tmp_path):
    _, path = recorded
    p = _sim("replay", str(path), "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["reproduced"] is True and out["max_deviation_m"] == 0.0

    # A record whose commands were changed: exit 1 and where it left the path.
    rec = load_record(path)
    row = rec["/robots"][60]["robots"][0]
    row["drive_force_n"] = -row["drive_force_n"] if row["drive_force_n"] else 10.0
    edited = tmp_path / "edited.mcap"
    with RunRecorder(edited) as w:
        for topic, messages in rec.items():
            for m in messages:
                w.write(topic, m.get("t_s", 0.0), m)
    p = _sim("replay", str(edited))
    assert p.returncode == 1, p.stderr
    assert "left the recorded path at step" in p.stdout

    bad = tmp_path / "not.mcap"
    bad.write_text("hello")
    for args, what in (
        ((str(bad),), "not a readable MCAP record"),
        ((str(tmp_path / "missing.mcap"),), "missing.mcap"),
        ((str(path), "--tolerance-m", "0"), "--tolerance-m must be positive"),
    ):
        p = _sim("replay", *args)
        assert p.returncode == 2, (args, p.stderr)
        assert what in p.stderr and "Traceback" not in p.stderr, p.stderr
