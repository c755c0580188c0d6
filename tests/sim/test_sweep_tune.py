"""``coopnav-sim sweep`` and ``tune`` end to end, with real runs: a 2x2 sweep on a local
Dask cluster writes its table, plot and best configuration; a tuning study is stored
in SQLite and resumed by the same command."""

from __future__ import annotations

import json
from pathlib import Path

from coopnav.config_files import load_config
from coopnav.core.config import ControllerConfig
from sim_harness.experiments.runs import load_done
from sim_harness.experiments.sweep import Experiment, Objective
from tests.sim.sim_cli import sim_cli

QUICK = ["--experiment", "convergence", "--quick", "--repeats", "1"]


def test_a_2x2_sweep_on_dask_writes_the_table_the_plot_and_the_best_config(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sweep"
    p = sim_cli(
        "sweep",
        "--param",
        "negotiation.beta=0.02,0.1",
        "--param",
        "negotiation.gamma=0.1:0.3:2",
        *QUICK,
        "--executor",
        "dask",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--json",
    )
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.splitlines()[-1])
    settings = [r["overrides"] for r in res["results"]]
    assert settings == [
        {"negotiation.beta": b, "negotiation.gamma": g} for b in (0.02, 0.1) for g in (0.1, 0.3)
    ]
    # Every setting's run is in runs.jsonl, and its objective is the score of that run.
    done = load_done(out / "runs.jsonl")
    assert len(done) == 4
    exp = Experiment("convergence", quick=True, repeats=1)
    for r in res["results"]:
        rows = [done[j.key] for j in exp.jobs(r["overrides"])]
        assert r["objective"] == Objective().value("convergence", rows)
        assert r["summary"]["runs"] == 1
    # The table: a row per setting, the best one marked; the plot; the best config.
    table = (out / "sweep.md").read_text()
    assert (
        table.count("★") == 1
        and len([ln for ln in table.splitlines() if ln.startswith("| 0.")]) == 4
    )
    assert (out / "sweep.png").stat().st_size > 10_000
    best = res["best"]["overrides"]
    cfg = load_config(out / "best.toml")
    assert cfg.negotiation.beta == best["negotiation.beta"]
    assert cfg.negotiation.gamma == best["negotiation.gamma"]
    defaults = ControllerConfig()
    assert (
        cfg.with_negotiation(beta=defaults.negotiation.beta, gamma=defaults.negotiation.gamma)
        == defaults
    )
    assert res["best"]["objective"] == max(r["objective"] for r in res["results"])


def test_tune_stores_a_study_that_the_same_command_resumes(tmp_path: Path) -> None:
    import optuna

    out = tmp_path / "tune"
    args = [
        "tune",
        "--param",
        "negotiation.beta=0.01:0.3",
        "--param",
        "negotiation.scheme=paper,average",
        *QUICK,
        "--jobs",
        "2",
        "--parallel-trials",
        "2",
        "--out",
        str(out),
        "--json",
    ]
    p = sim_cli(*args, "--trials", "2")
    assert p.returncode == 0, p.stderr[-3000:]
    first = json.loads(p.stdout.splitlines()[-1])
    assert first["trials"] == 2 and first["new_trials"] == 2
    url = f"sqlite:///{(out / 'study.db').resolve()}"
    assert first["storage"] == url
    study = optuna.load_study(study_name="coopnav-convergence", storage=url)
    assert len(study.trials) == 2
    # Resumed: one more trial; the first two are not run again.
    p = sim_cli(*args, "--trials", "3")
    assert p.returncode == 0, p.stderr[-3000:]
    again = json.loads(p.stdout.splitlines()[-1])
    assert again["trials"] == 3 and again["new_trials"] == 1
    study = optuna.load_study(study_name="coopnav-convergence", storage=url)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 3
    assert len(load_done(out / "runs.jsonl")) == len({json.dumps(t.params) for t in complete})
    for t in complete:
        assert 0.01 <= t.params["negotiation.beta"] <= 0.3
        assert t.user_attrs["runs"] == 1
    # The best config is the best trial's setting; the table lists every trial.
    best = study.best_trial
    cfg = load_config(out / "best.toml")
    assert cfg.negotiation.beta == best.params["negotiation.beta"]
    assert cfg.negotiation.scheme == best.params["negotiation.scheme"]
    assert again["best"]["trial"] == best.number
    rows = [ln for ln in (out / "tune.md").read_text().splitlines() if ln[:3].strip("| ").isdigit()]
    assert len(rows) == 3 and sum("★" in r for r in rows) == 1
    # Another space on the same study is refused before anything runs.
    p = sim_cli(*args[:2], "negotiation.beta=0.01:0.2", *args[3:], "--trials", "4")
    assert p.returncode == 2 and "differs in: space" in p.stderr, p.stderr
