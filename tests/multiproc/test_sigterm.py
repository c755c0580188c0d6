"""Every long-running ``coopnav-sim`` command stops on SIGTERM as on Ctrl-C, keeping what it
finished: a scheduler, ``timeout`` and systemd send SIGTERM. (The agent, the bridge and
the world server have theirs in test_team_processes, tests/mavlink and tests/ardupilot.)

Each command is started as a user runs it, signalled once its first run has finished,
and must exit with status 130 within seconds, with every finished run kept whole in
``runs.jsonl`` and no run started after the signal (the ones queued are dropped, the
ones going are stopped)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_harness.episode.record import load_record
from tests.multiproc.team import BIN, ROOT, short_arena

STOP_S = 20.0  # far less than the runs still queued would take (each ~5-15 s, 2 at a time)


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_harness.cli", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # the signal goes to the command alone, not its workers
    )


def _rows(log: Path) -> list[dict]:
    if not log.exists():
        return []
    return [json.loads(line) for line in log.read_text().splitlines()]


def _terminate_after_first_run(p: subprocess.Popen[str], log: Path) -> tuple[int, str]:
    deadline = time.monotonic() + 240
    while not _rows(log):
        assert p.poll() is None, p.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "no run finished"
        time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    try:
        _, err = p.communicate(timeout=STOP_S)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert time.monotonic() - t0 < STOP_S
    return p.returncode, err


def _terminate_once_recording(
    args: list[str], out: Path, env: dict[str, str] | None = None
) -> tuple[int, str, str]:
    """``coopnav-sim ARGS`` as a user runs it, sent SIGTERM a second after its run's
    record appears in ``out``; its exit status, stdout and stderr (killed, and the test
    failed, if it is not out within STOP_S)."""
    p = subprocess.Popen(
        [str(BIN / "coopnav-sim"), *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=env,
    )
    deadline = time.monotonic() + 120
    while not (out / "record.mcap").exists():  # the run has started
        assert p.poll() is None, p.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "the run never started"
        time.sleep(0.2)
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    try:
        stdout, err = p.communicate(timeout=STOP_S)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    return p.returncode, stdout, err


@pytest.mark.parametrize(
    "command",
    [
        ["bench", "success", "--quick", "--repeats", "12", "--config", "defaults"],
        ["sweep", "--param", "negotiation.beta=0.02,0.05,0.1,0.2", "--quick", "--repeats", "3"],
        [
            "tune",
            "--param",
            "negotiation.beta=0.01:0.3",
            "--trials",
            "8",
            "--quick",
            "--parallel-trials",
            "4",
            "--repeats",
            "3",
        ],
    ],
    ids=["bench", "sweep", "tune"],
)
def test_an_experiment_stops_on_sigterm_keeping_its_finished_runs(
    command: list[str], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    p = _start(*command, "--jobs", "2", "--out", str(out))
    code, err = _terminate_after_first_run(p, out / "runs.jsonl")
    assert code == 130, err[-3000:]
    assert "interrupted" in err
    rows = _rows(out / "runs.jsonl")  # every line whole: json.loads would fail on a torn one
    # 24 runs planned (in one batch); the two going at the signal may finish, no other.
    assert 1 <= len(rows) <= 3, [r["key"] for r in rows]
    assert len({r["key"] for r in rows}) == len(rows)


def test_hardware_in_the_loop_stops_every_process_on_sigterm(tmp_path: Path) -> None:
    out = tmp_path / "out"
    arena = short_arena(tmp_path / "a.json")
    code, stdout, err = _terminate_once_recording(
        ["hil", "--arena", str(arena), "--robots", "2", "--out", str(out), "--json"], out
    )
    assert code == 130, err[-3000:]
    hil = json.loads(stdout.strip().splitlines()[-1])["hil"]
    assert hil["interrupted"] is True
    # Every process was stopped and exited (the world, 2 bridges, 2 agents).
    assert len(hil["exit_status"]) == 5 and None not in hil["exit_status"].values(), hil
    for k in ("0", "1"):  # the agents first, each stopping its robot, then the bridges
        assert hil["links"][k]["agent"]["stopped"] == "signal SIGTERM", hil
        assert hil["links"][k]["bridge"]["stopped"] == "signal SIGTERM", hil
    assert (out / "world.log").exists()  # each process's log is kept


def test_a_command_told_to_stop_does_not_wait_on_its_teardown(tmp_path: Path) -> None:
    """Once an interrupted command has kept what it finished it ends, whatever the
    interpreter's teardown would do: here a handler that never returns stands in for a
    native library's teardown waiting on a thread that will not answer."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import atexit, time\natexit.register(time.sleep, 3600)\n"
    )
    out = tmp_path / "out"
    arena = short_arena(tmp_path / "arena.json")
    code, _, err = _terminate_once_recording(
        ["run", "--arena", str(arena), "--out", str(out), "--json"],
        out,
        {**os.environ, "PYTHONPATH": str(site)},
    )
    assert code == 130, err[-3000:]
    assert "interrupted" in err
    rec = load_record(out / "record.mcap")  # finished before the end: complete, readable
    assert rec["/payload"] and not rec["/result"]
