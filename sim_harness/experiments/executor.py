"""Where a bench's runs run: local processes, or tasks on a Dask cluster.

A :class:`Runner` is opened once and given batches of runs (a bench, a sweep's
grid, each of a tuning study's trials); the process pool or the cluster it
uses is kept until the runner closes, so a study of many small trials pays the
start-up once: a Dask cluster starts (or connects) in the background as soon as
the command knows it has runs to do (``start``), the local pool with the first
batch. On an interrupt the runs still queued are dropped, not started.
Each run is deterministic given its job, so the rows do not depend on the
executor.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from coopnav.core import ControllerConfig
    from sim_harness.experiments.jobs import Job

EXECUTORS = ("local", "dask")

# The local pool restarts a worker process after this many runs (pybullet's memory).
TASKS_PER_CHILD = 8

# Settings of the local Dask cluster. The scheduler hands a worker its next run only
# when it is free (runs differ in length by several times: a run queued behind a long
# one on a busy worker would wait while another worker idles). On Linux the workers
# are forked from this process, which has Dask imported and no simulation open:
# spawned, each would start an interpreter and import Dask again, a second per
# bench command (fork is unsafe on macOS, which keeps spawn). A run is one CPU-bound
# task, and on a machine with as many workers as cores whatever else the cluster does
# comes out of the runs' time: so no statistical profiler (a thread sampling every
# 10 ms) and no memory spilling, and the event loops' self-checks (every 20 ms in the
# scheduler, each nanny and each worker), their system monitors (every 0.5 s) and the
# nannies' memory checks (every 0.1 s) run once a second. Together these took about
# a second of CPU per 16 s of a 2-worker bench in the submitting process alone.
# docs/experiments.md gives the settings for a cluster started by hand.
LOCAL_CLUSTER_CONFIG = {
    "distributed.scheduler.worker-saturation": 1.0,
    "distributed.worker.multiprocessing-method": "fork" if sys.platform == "linux" else "spawn",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.spill": False,
    "distributed.worker.memory.target": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class ExecutorError(ValueError):
    """An executor that cannot run: unknown, Dask missing, or no scheduler there."""


Keep = Callable[[dict[str, Any]], None]


class Runner:
    """Runs batches of jobs with one executor; a context manager.

    ``executor``: ``local``, a pool of ``n_jobs`` processes on this machine (none for
    one job at a time: the runs go in this process); ``dask``, tasks on the Dask
    scheduler at ``scheduler`` (such as ``tcp://host:8786``), or on a local cluster of
    ``n_jobs`` single-threaded worker processes when none is given. ``rerun`` counts
    the runs started again because the worker running them died (dask)."""

    def __init__(self, executor: str = "local", n_jobs: int = 1, scheduler: str | None = None):
        if executor not in EXECUTORS:
            raise ExecutorError(
                f"unknown executor {executor!r}; choose from {', '.join(EXECUTORS)}"
            )
        if scheduler is not None and executor != "dask":
            raise ExecutorError("a scheduler address is for the dask executor")
        if n_jobs < 1:
            raise ExecutorError(f"the number of workers must be at least 1, got {n_jobs}")
        self.executor = executor
        self.n_jobs = n_jobs
        self.scheduler = scheduler
        self.rerun = 0
        self._pool: Any = None
        self._client: Any = None
        self._cluster: Any = None
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(abort=exc_type is not None)

    def start(self) -> None:
        """Begin starting the Dask cluster (or connecting) in the background, so it comes
        up while the caller prepares its runs; ``run`` waits for it. Nothing for local."""
        if self.executor != "dask" or self._client is not None or self._starting is not None:
            return
        _import_dask()  # a missing Dask is reported here, in the caller's thread

        def connect() -> None:
            try:
                self._connect()
            except BaseException as exc:  # re-raised by run() in the caller's thread
                self._start_error = exc

        self._starting = threading.Thread(target=connect, name="coopnav-dask-start", daemon=True)
        self._starting.start()

    def run(self, jobs: Sequence[Job], keep: Keep) -> None:
        """Run the jobs; ``keep(row)`` for each as it finishes (in finishing order)."""
        if not jobs:
            return
        if self.executor == "dask":
            self._run_dask(jobs, keep)
        elif self.n_jobs <= 1 or len(jobs) <= 1:
            from sim_harness.experiments.jobs import run_job

            for j in jobs:
                keep(run_job(j))
        else:
            self._run_pool(jobs, keep)

    def close(self, abort: bool = False) -> None:
        """Release the pool or the cluster. ``abort`` (an interrupt, an error): stop the
        runs still going or queued instead of waiting for them; the finished ones are
        kept already."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self._pool is not None:
            if abort:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    # -- local processes --------------------------------------------------------------

    def _run_pool(self, jobs: Sequence[Job], keep: Keep) -> None:
        import multiprocessing as mp

        from sim_harness.experiments.jobs import run_job

        if self._pool is None:
            # spawn: a fresh interpreter per worker, nothing of this process's state.
            ctx = mp.get_context("spawn")
            self._pool = ctx.Pool(self.n_jobs, maxtasksperchild=TASKS_PER_CHILD)
        for row in self._pool.imap_unordered(run_job, jobs):
            keep(row)

    # -- Dask -------------------------------------------------------------------------

    def _connect(self) -> None:
        dd = _import_dask()
        logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO is per worker
        if self.scheduler is None:
            import dask

            # Forked workers would write again what these buffers still hold.
            sys.stdout.flush()
            sys.stderr.flush()

            with dask.config.set(LOCAL_CLUSTER_CONFIG):
                self._cluster = dd.LocalCluster(
                    n_workers=self.n_jobs,
                    threads_per_worker=1,  # pybullet: one simulation per process at a time
                    processes=True,
                    dashboard_address=None,
                )
            self._client = dd.Client(self._cluster)
        else:
            try:
                # Waits up to Dask's connect timeout (distributed.comm.timeouts.connect,
                # 30 s; DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT in the environment).
                self._client = dd.Client(self.scheduler)
            except OSError as exc:
                raise ExecutorError(f"no Dask scheduler at {self.scheduler}: {exc}") from None

    def _run_dask(self, jobs: Sequence[Job], keep: Keep) -> None:
        from sim_harness.experiments.jobs import run_job

        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self._start_error is not None:
            err, self._start_error = self._start_error, None
            raise err
        if self._client is None:
            self._connect()
        dd = _import_dask()
        client = self._client
        configs = configs_of(jobs)
        futures = [
            client.submit(run_job, j, configs.get(j.config), key=f"coopnav-run-{j.key}")
            for j in jobs
        ]
        try:
            for fut in dd.as_completed(futures):
                keep(fut.result())
        except BaseException:
            client.cancel(futures)  # an interrupt: no queued run starts after it
            raise
        keys = {f.key for f in futures}
        # The scheduler counts, per task, the workers that died while running it
        # (a task is run again elsewhere up to ``allowed-failures`` times).
        died = client.run_on_scheduler(
            lambda dask_scheduler: {
                k: ts.suspicious for k, ts in dask_scheduler.tasks.items() if k in keys
            }
        )
        self.rerun += sum(died.values())


def configs_of(jobs: Sequence[Job]) -> dict[str, ControllerConfig]:
    """Each configuration file the jobs name, loaded once here: its contents travel to
    the workers with the runs, so a worker needs no copy of the file."""
    from coopnav.config_files import load_config

    return {c: load_config(c) for c in sorted({j.config for j in jobs if j.config})}


def _import_dask() -> Any:
    try:
        import dask.distributed as dd
    except ImportError:
        raise ExecutorError(
            "the dask executor needs Dask: pip install 'coopnav[cluster]'"
        ) from None
    return dd
