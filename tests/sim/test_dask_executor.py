"""Benches on a real Dask cluster (a LocalCluster of separate worker processes on
loopback): the same runs as the local pool, run for run; resume; clear errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from coopnav.core import ControllerConfig
from sim_harness.experiments.bench import plan
from sim_harness.experiments.runs import execute
from sim_harness.experiments.sweep import write_config

# What a run's result holds that depends on the machine's speed, not on the run.
TIMING = {"wall_time_s", "rtf", "wall_breakdown_s"}


def comparable(rows: list[dict]) -> dict[str, dict]:
    return {r["key"]: {k: v for k, v in r["result"].items() if k not in TIMING} for r in rows}


def test_a_bench_on_dask_equals_the_same_bench_in_local_processes(
    tmp_path: Path, quick_all: tuple[Path, dict], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The quick success bench on a local cluster of worker processes, with the defaults
    given as a configuration file that only this process may read: the file's contents
    travel with the runs (a worker on another machine has no copy of it)."""
    import coopnav.config_files as config_mod

    cfg_file = tmp_path / "mine.toml"
    write_config(ControllerConfig(), cfg_file)
    here, read = os.getpid(), config_mod.load_config

    def only_here(path: object) -> ControllerConfig:
        if os.getpid() != here:
            raise RuntimeError(f"a worker read {path}")
        return read(path)

    monkeypatch.setattr(config_mod, "load_config", only_here)  # the forked workers' too
    jobs = plan("success", "paper", seed=1, quick=True, config=str(cfg_file))
    # The same runs in local processes (--jobs 2) with the defaults: the quick benches'
    # fixture ran them.
    ran = json.loads((quick_all[0] / "results.json").read_text())["runs"]
    local = {r["key"]: r for r in ran}
    local = [local[j.key.replace("+mine", "")] for j in jobs]
    assert len(local) == len(jobs) == 2
    seen: list[str] = []
    on_dask = execute(
        jobs,
        tmp_path / "dask",
        2,
        resume=False,
        on_done=lambda r: seen.append(r["key"]),
        executor="dask",
    )
    assert list(comparable(on_dask).values()) == list(comparable(local).values())
    assert sorted(seen) == sorted(j.key for j in jobs)  # each reported as it finished
    lines = (tmp_path / "dask" / "runs.jsonl").read_text().splitlines()
    assert sorted(json.loads(ln)["key"] for ln in lines) == sorted(j.key for j in jobs)
    # Resumed, nothing runs again: the rows are those already there.
    again = execute(jobs, tmp_path / "dask", 2, resume=True, executor="dask")
    assert comparable(again) == comparable(on_dask)
    assert (tmp_path / "dask" / "runs.jsonl").read_text().splitlines() == lines


def test_executor_options_are_checked(tmp_path: Path) -> None:
    def bench(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [
                sys.executable,
                "-m",
                "sim_harness.cli",
                "bench",
                "success",
                "--quick",
                "--out",
                str(tmp_path / "b"),
                *args,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            # Nothing listens there: give up after a second instead of Dask's 30.
            env={**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"},
        )

    p = bench("--scheduler", "tcp://127.0.0.1:9")
    assert p.returncode == 2 and "--executor dask" in p.stderr, p.stderr
    p = bench("--executor", "dask", "--scheduler", "tcp://127.0.0.1:9")
    assert p.returncode == 2 and "no Dask scheduler at tcp://127.0.0.1:9" in p.stderr, p.stderr


def test_a_worker_killed_mid_bench_loses_only_its_run_which_is_run_again(tmp_path: Path) -> None:
    """A real scheduler and two real workers (``dask scheduler``, ``dask worker``); one
    worker is killed while it runs a task. The bench finishes every run and reports
    the one run again."""
    import os
    import signal
    import time

    from distributed import Client

    from sim_harness.serve.processes import free_tcp_port

    dask = str(Path(sys.executable).parent / "dask")
    port = free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [
        subprocess.Popen(
            [
                dask,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--dashboard-address",
                ":0",
                "--no-show",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            out = tmp_path / "bench"
            bench = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "sim_harness.cli",
                    "bench",
                    "success",
                    "--quick",
                    "--negotiation",
                    "paper",
                    "--config",
                    "defaults",
                    "--executor",
                    "dask",
                    "--scheduler",
                    address,
                    "--out",
                    str(out),
                    "--json",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
            # Once both workers run a task, kill the process of one of them.
            end = time.monotonic() + 60
            while time.monotonic() < end:
                busy = [w for w, keys in client.processing().items() if keys]
                if len(busy) == 2:
                    break
                time.sleep(0.05)
            assert len(busy) == 2, client.processing()
            pids = client.run(os.getpid)
            os.kill(pids[busy[0]], signal.SIGKILL)
            stdout, _ = bench.communicate(timeout=300)
        assert bench.returncode == 0
        result = json.loads(stdout.splitlines()[-1])
        assert result["meta"]["rerun"] >= 1, result["meta"]
        assert "started again: their worker died" in (out / "summary.md").read_text()
        # Every run once: the defaults on the two goals.
        lines = (out / "runs.jsonl").read_text().splitlines()
        keys = {json.loads(ln)["key"] for ln in lines}
        assert len(keys) == len(lines) == result["meta"]["runs"] == 2, keys
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
