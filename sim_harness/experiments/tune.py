"""Tuning the controller with Optuna (``coopnav-sim tune``).

Each trial is one setting of the ``--param`` fields (Optuna's TPE sampler picks
it), run as the experiment's bench with every run on the executor; its value is
the objective of sim_harness.experiments.sweep (the success rate with collisions
penalised, by default). The study lives in Optuna's RDB storage (SQLite in the
output folder by default), so it can be resumed and inspected with Optuna's own
tools (``optuna trials --study-name ... --storage ...``, optuna-dashboard):

- ``--trials N`` asks for a study of N finished trials: run again, the command
  carries on from the trials already stored;
- the runs of every trial are kept in ``runs.jsonl``, so a trial interrupted
  part-way is asked again with the same setting and reruns only its unfinished
  runs;
- a trial left running by a process that died without a word (no heartbeat for
  ``GRACE_S``) is failed and asked again (Optuna's RetryHeartbeatStaleTrialCallback).

Space syntax per ``--param``: ``PATH=LO:HI`` (uniform; an integer field gives
integers), ``PATH=LO:HI:log`` (log-uniform), ``PATH=V1,V2,...`` (one of these).
"""

from __future__ import annotations

import itertools
import json
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coopnav.core.config import ControllerConfig
from coopnav.core.model import ConfigError
from coopnav.core.overrides import with_overrides
from sim_harness.experiments.params import (
    ParamError,
    check_value,
    is_int_field,
    label,
    parse_number,
    parse_value,
    split_spec,
    split_values,
)
from sim_harness.experiments.sweep import Experiment, Objective

HEARTBEAT_S = 10.0  # a running trial's heartbeat in the storage
GRACE_S = 60.0  # a running trial without a heartbeat this long is failed and asked again
MAX_TRIALS = 100_000


@dataclass(frozen=True)
class SpaceParam:
    """One tuned field: a range (``low``..``high``, ``log``) or ``choices``."""

    path: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def distribution(self) -> Any:
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.choices:
            return CategoricalDistribution(self.choices)
        if self.integer:
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return FloatDistribution(self.low, self.high, log=self.log)

    def as_text(self) -> str:
        if self.choices:
            return f"{self.path}=" + ",".join(json.dumps(c) for c in self.choices)
        return f"{self.path}={self.low:g}:{self.high:g}" + (":log" if self.log else "")


def parse_space_param(spec: str, base: ControllerConfig) -> SpaceParam:
    """``PATH=LO:HI[:log]`` or ``PATH=V1,V2,...``, both ends of a range (and every
    choice) checked against the configuration model."""
    path, text, current = split_spec(spec, base)
    parts = text.split(":")
    if len(parts) in (2, 3) and "," not in text and not text.startswith(("[", '"')):
        lo, hi = parse_number(parts[0], "LO", spec), parse_number(parts[1], "HI", spec)
        log = len(parts) == 3
        if log and parts[2] != "log":
            raise ParamError(f"--param {spec}: the 3rd part may only be 'log', got {parts[2]!r}")
        if hi <= lo:
            raise ParamError(f"--param {spec}: HI ({hi:g}) must be greater than LO ({lo:g})")
        if log and lo <= 0:
            raise ParamError(f"--param {spec}: a log range needs LO > 0, got {lo:g}")
        integer = is_int_field(current)
        if integer and (lo != int(lo) or hi != int(hi)):
            raise ParamError(f"--param {spec}: {path} is a whole number; give whole LO and HI")
        if not (isinstance(current, int | float) and not isinstance(current, bool)):
            raise ParamError(
                f"--param {spec}: {path} is not a number (it is {current!r}); "
                "give its choices: V1,V2,..."
            )
        for end in (lo, hi):
            check_value(base, path, int(end) if integer else end, spec)
        return SpaceParam(path, lo, hi, log=log, integer=integer)
    tokens = split_values(text)
    if any(t == "" for t in tokens):
        raise ParamError(f"--param {spec}: an empty value in the list")
    choices = tuple(parse_value(t) for t in tokens)
    for c in choices:
        if not (c is None or isinstance(c, bool | int | float | str)):
            raise ParamError(
                f"--param {spec}: Optuna's choices are numbers, true/false or text, got {c!r}"
            )
        check_value(base, path, c, spec)
    if len(set(map(json.dumps, choices))) != len(choices):
        raise ParamError(f"--param {spec}: a value given twice")
    return SpaceParam(path, choices=choices)


def _extremes(p: SpaceParam) -> tuple[Any, ...]:
    if p.choices:
        return p.choices
    return (int(p.low), int(p.high)) if p.integer else (p.low, p.high)


def space_warnings(space: Sequence[SpaceParam], base: ControllerConfig) -> list[str]:
    """The ends and choices that the rules between fields (``d_safe_m`` below
    ``d_max_m``) refuse whatever the other parameters' ends or choices are: the
    trials drawn there fail. Not an error: a range's other part may be fine."""
    notes: list[str] = []
    for i, p in enumerate(space):
        others = [q for j, q in enumerate(space) if j != i]
        if math.prod(len(_extremes(q)) for q in others) > 256:
            continue
        for v in _extremes(p):
            problem = ""
            for combo in itertools.product(*(_extremes(q) for q in others)):
                overrides = {q.path: c for q, c in zip(others, combo, strict=True)}
                overrides[p.path] = v
                try:
                    with_overrides(base, overrides, source="--param")
                except ConfigError as exc:
                    problem = problem or str(exc).splitlines()[0].removeprefix("--param: ")
                    continue
                break
            else:
                notes.append(
                    f"--param {p.as_text()}: {p.path}={json.dumps(v)} is refused ({problem}); "
                    "the trials drawn there will fail"
                )
    return notes


def storage_url(out: Path, storage: str | None) -> str:
    return storage if storage else f"sqlite:///{(out / 'study.db').resolve()}"


class StudyMismatchError(ParamError):
    """The stored study was made for other runs (experiment, space, objective)."""


def open_study(
    url: str,
    name: str,
    seed: int,
    identity: dict[str, Any],
) -> Any:
    """The study ``name`` in ``url``, made if new; one made for other runs is refused."""
    import optuna
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    _quiet_optuna()
    try:
        storage = RDBStorage(
            url,
            heartbeat_interval=int(HEARTBEAT_S),
            grace_period=int(GRACE_S),
            heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3),
        )
    except Exception as exc:  # SQLAlchemy's errors for a bad URL or an unreachable database
        raise ParamError(f"--storage {url}: cannot open the study storage: {exc}") from None
    study = optuna.create_study(
        storage=storage, study_name=name, direction="maximize", load_if_exists=True
    )
    # Seeded by the trials already stored too: a resumed study's sampler would otherwise
    # draw again the settings its first process drew (deterministic all the same).
    study.sampler = optuna.samplers.TPESampler(seed=seed + len(study.get_trials(deepcopy=False)))
    stored = study.user_attrs.get("coopnav")
    if stored is None:
        study.set_user_attr("coopnav", identity)
    elif stored != identity:
        diff = sorted(k for k in set(stored) | set(identity) if stored.get(k) != identity.get(k))
        raise StudyMismatchError(
            f"study {name!r} in {url} was made for other runs (it differs in: "
            f"{', '.join(diff)}); give another --study or --out, or the same options"
        )
    return study


def _quiet_optuna() -> None:
    """Optuna marks the heartbeat API experimental, and warns that heartbeats are meant for
    ``Study.optimize``: this ask-and-tell loop records them itself (``_Heartbeat``)."""
    import warnings

    from optuna.exceptions import ExperimentalWarning

    warnings.filterwarnings("ignore", category=ExperimentalWarning)
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used")


class _Heartbeat:
    """Records the running trials' heartbeats while their runs go (ask/tell trials get
    none from Optuna itself), so another process does not take them for dead."""

    def __init__(self, study: Any, trial_ids: Sequence[int]):
        self._storage = study._storage
        self._ids = list(trial_ids)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="coopnav-heartbeat", daemon=True)

    def _beat(self) -> None:
        while True:
            for tid in self._ids:
                self._storage.record_heartbeat(tid)
            if self._stop.wait(HEARTBEAT_S):
                return

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def complete_trials(study: Any) -> list[Any]:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def check_budget(trials: int, parallel: int) -> None:
    """ParamError unless the study may have ``trials`` trials, ``parallel`` at a time."""
    if not 1 <= trials <= MAX_TRIALS:
        raise ParamError(f"--trials must be between 1 and {MAX_TRIALS}, got {trials}")
    if parallel < 1:
        raise ParamError(f"--parallel-trials must be at least 1, got {parallel}")


def tune(
    study: Any,
    space: Sequence[SpaceParam],
    experiment: Experiment,
    objective: Objective,
    trials: int,
    parallel: int,
    run_batch: Callable[[list], list[dict[str, Any]]],
    on_trial: Callable[[Any], None] | None = None,
) -> None:
    """Ask and tell trials until the study has ``trials`` finished ones, ``parallel`` at a
    time (their runs together in one batch of ``run_batch``). On an interrupt the
    unfinished trials are failed and their settings queued to be asked again first."""
    import optuna
    from optuna.trial import TrialState

    check_budget(trials, parallel)
    dists = {p.path: p.distribution() for p in space}
    asked, refused, most = 0, 0, 2 * trials + 10  # failed trials do not count
    while (left := trials - len(complete_trials(study))) > 0:
        if asked >= most:
            why = (
                f"{refused} of them settings the rules between fields refuse: narrow the "
                "--param ranges"
                if refused > asked // 2
                else "is the objective right for these runs?"
            )
            raise ParamError(
                f"{asked} trials asked and still fewer than {trials} with a defined "
                f"{objective.name}; {why}"
            )
        asked += min(parallel, left)
        optuna.storages.fail_stale_trials(study)
        batch = [study.ask(dists) for _ in range(min(parallel, left))]
        jobs: dict[int, list] = {}
        for t in list(batch):
            try:
                jobs[t.number] = experiment.jobs(t.params)
            except ConfigError as exc:  # a combination the rules between fields refuse
                t.set_user_attr("reason", str(exc))
                refused += 1
                batch.remove(t)
                frozen = study.tell(t, state=TrialState.FAIL)
                if on_trial is not None:
                    on_trial(frozen)
        try:
            with _Heartbeat(study, [t._trial_id for t in batch]):
                rows = run_batch([j for js in jobs.values() for j in js])
        except BaseException:
            for t in batch:
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
                study.tell(t, state=TrialState.FAIL)
            raise
        by_key = {r["key"]: r for r in rows}
        for t in batch:
            mine = [by_key[j.key] for j in jobs[t.number]]
            value = objective.value(experiment.bench, mine)
            from sim_harness.experiments.bench import summarise

            t.set_user_attr("setting", label(t.params))
            t.set_user_attr("runs", len(mine))
            t.set_user_attr("summary", _jsonable(summarise(experiment.bench, mine)))
            if value is None or math.isnan(value):
                t.set_user_attr("reason", f"{objective.name} is undefined for these runs")
                frozen = study.tell(t, state=TrialState.FAIL)
            else:
                frozen = study.tell(t, value)
            if on_trial is not None:
                on_trial(frozen)


def _jsonable(x: Any) -> Any:
    return json.loads(json.dumps(x))
