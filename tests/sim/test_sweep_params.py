"""The --param syntax of sweep and tune, checked against the configuration model
before anything runs; the objective; the best configuration file; overrides reach
the runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coopnav.config_files import load_config
from coopnav.core.config import ControllerConfig
from coopnav.core.model import ConfigError
from coopnav.core.overrides import field_value
from sim_harness.cli import main
from sim_harness.experiments import params as pm
from sim_harness.experiments import sweep as sw
from sim_harness.experiments import tune as tn

BASE = ControllerConfig()


def test_lists_and_ranges_give_the_values_a_person_would_write() -> None:
    p = pm.parse_grid_param("negotiation.beta=0.02,0.05,0.1", BASE)
    assert p == pm.GridParam("negotiation.beta", (0.02, 0.05, 0.1))
    assert pm.parse_grid_param("negotiation.gamma=0.1:0.5:5", BASE).values == (
        0.1,
        0.2,
        0.3,
        0.4,
        0.5,
    )
    assert pm.parse_grid_param("negotiation.beta=0.01:1:3:log", BASE).values == (0.01, 0.1, 1.0)
    # An integer field's points are whole numbers, each once.
    assert pm.parse_grid_param("negotiation.max_neighbours=1:3:5", BASE).values == (1, 2, 3)
    assert pm.parse_grid_param("negotiation.scheme=paper,average", BASE).values == (
        "paper",
        "average",
    )
    assert pm.parse_grid_param("sensing.footprint_clearance=true,false", BASE).values == (
        True,
        False,
    )
    assert pm.split_values('a,[1,2],"x,y"') == ["a", "[1,2]", '"x,y"']


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("negotiation.betta=0.1", "unknown field 'betta' in negotiation"),
        ("negotiation.betta=0.1", "did you mean negotiation.beta?"),
        ("negotiation=0.1", "negotiation is a section"),
        ("negotiation.beta.x=1", "negotiation.beta is a value, it has no field 'x'"),
        ("negotiation.beta=2", "--param negotiation.beta=2: negotiation.beta: Input should be"),
        ("negotiation.beta=0.1,x", "negotiation.beta: Input should be a valid number"),
        ("negotiation.scheme=paper,bogus", "negotiation.scheme: Input should be"),
        ("negotiation.beta", "give FIELD=VALUES"),
        ("negotiation.beta=", "give FIELD=VALUES"),
        ("negotiation.beta=0.1:0.5:1", "needs N >= 2 points"),
        ("negotiation.beta=0.5:0.1:3", "HI (0.1) must be greater than LO (0.5)"),
        ("negotiation.beta=0.1:x:3", "HI 'x' is not a number"),
        ("negotiation.beta=0.1:0.5:3:lin", "may only be 'log'"),
        ("negotiation.beta=0:0.5:3:log", "a log range needs LO > 0"),
        ("negotiation.beta=0.1,0.1", "a value given twice"),
        ("negotiation.beta=0.1,,0.2", "an empty value"),
    ],
)
def test_a_bad_grid_param_is_named(spec: str, says: str) -> None:
    with pytest.raises(pm.ParamError, match=None) as exc:
        pm.parse_grid_param(spec, BASE)
    assert says in str(exc.value), str(exc.value)


def test_every_combination_is_checked_as_a_whole_configuration() -> None:
    # Each value is valid alone; d_safe_m 1.5 with d_max_m 1.0 is not.
    params = [
        pm.parse_grid_param("sensing.d_max_m=1.0,2.0", BASE),
        pm.parse_grid_param("sensing.d_safe_m=0.3,1.5", BASE),
    ]
    with pytest.raises(pm.ParamError) as exc:
        pm.grid(params, BASE)
    assert "sensing.d_max_m=1.0,sensing.d_safe_m=1.5" in str(exc.value)
    assert "must be smaller than d_max_m" in str(exc.value)
    ok = pm.grid([*params[:1], pm.parse_grid_param("sensing.d_safe_m=0.2,0.3", BASE)], BASE)
    assert ok[0] == {"sensing.d_max_m": 1.0, "sensing.d_safe_m": 0.2}
    assert len(ok) == 4
    with pytest.raises(pm.ParamError, match="given twice"):
        pm.grid(params[:1] * 2, BASE)


def test_tune_spaces() -> None:
    assert tn.parse_space_param("negotiation.beta=0.01:0.3", BASE) == tn.SpaceParam(
        "negotiation.beta", 0.01, 0.3
    )
    p = tn.parse_space_param("negotiation.max_neighbours=1:4", BASE)
    assert p.integer and p.distribution().low == 1 and p.distribution().high == 4
    assert tn.parse_space_param("negotiation.beta=0.01:0.3:log", BASE).distribution().log
    assert tn.parse_space_param("negotiation.scheme=paper,average", BASE).choices == (
        "paper",
        "average",
    )
    for spec, says in [
        ("negotiation.beta=0.01:3", "negotiation.beta: Input should be less than or equal to 1"),
        ("negotiation.max_neighbours=1:2.5", "is a whole number"),
        ("negotiation.scheme=0:1", "is not a number"),
        ("negotiation.gama=0.1:0.2", "did you mean negotiation.gamma?"),
        ("negotiation.influence.low=[1,2]", "Optuna's choices are numbers"),
    ]:
        with pytest.raises(pm.ParamError) as exc:
            tn.parse_space_param(spec, BASE)
        assert says in str(exc.value), (spec, str(exc.value))


def test_tune_warns_of_ends_the_rules_between_fields_always_refuse() -> None:
    def warnings(*specs: str) -> list[str]:
        return tn.space_warnings([tn.parse_space_param(s, BASE) for s in specs], BASE)

    # d_max_m is 1.5 in the defaults: the high end is refused, the low end is not.
    (note,) = warnings("sensing.d_safe_m=0.1:9")
    assert "sensing.d_safe_m=9.0 is refused" in note and "d_max_m (1.5)" in note
    # Tuned together, d_max_m's upper end lets every d_safe_m run: nothing to say.
    assert warnings("sensing.d_safe_m=0.1:9", "sensing.d_max_m=1:10") == []
    assert warnings("negotiation.beta=0.01:0.3", "negotiation.scheme=paper,average") == []


def test_field_value_and_overrides() -> None:
    assert field_value(BASE, "negotiation.influence.high") == BASE.negotiation.influence.high
    cfg = sw.with_overrides(BASE, {"negotiation.beta": 0.1, "backtrack.duration_s": 2.0})
    assert cfg.negotiation.beta == 0.1 and cfg.backtrack.duration_s == 2.0
    assert cfg.negotiation.gamma == BASE.negotiation.gamma
    with pytest.raises(ConfigError, match="unknown field"):
        sw.with_overrides(BASE, {"nope": 1})


def _row(key: str, reached: bool, major: int = 0, minor: int = 0) -> dict:
    return {
        "key": key,
        "result": {
            "reached": reached,
            "collisions": {"major": major, "minor": minor},
            "completion_time_s": 10.0 if reached else None,
        },
    }


def test_the_score_rewards_arrival_and_penalises_collisions() -> None:
    rows = [_row("a", True), _row("b", True, minor=2), _row("c", True, major=1), _row("d", False)]
    # 1 + (1 - 0.25) + (1 - 1) + 0, over 4 runs.
    assert sw.score(rows, 1.0, 0.25) == pytest.approx(1.75 / 4)
    assert sw.score(rows, 0.0, 0.0) == pytest.approx(3 / 4)
    o = sw.Objective("min:collisions_major")
    o.check("success")
    with pytest.raises(pm.ParamError, match="a metric of success"):
        sw.Objective("max:cooperation").check("success")
    with pytest.raises(pm.ParamError, match="--penalty-major"):
        sw.Objective(penalty_major=-1).check("success")


def test_the_best_config_file_reads_back_as_the_same_configuration(tmp_path: Path) -> None:
    cfg = sw.with_overrides(load_config("configs/paper.toml"), {"negotiation.gamma": 0.35})
    sw.write_config(cfg, tmp_path / "best.toml", ["a header line"])
    assert (tmp_path / "best.toml").read_text().startswith("# a header line\n")
    assert load_config(tmp_path / "best.toml") == cfg


def test_a_job_runs_with_its_overrides(monkeypatch: pytest.MonkeyPatch) -> None:
    import sim_harness.episode.run as run_mod
    from sim_harness.experiments.jobs import run_job

    seen = {}

    def fake_run_team(spec, progress=None):  # only what run_job reads back
        seen["config"] = spec.config
        raise RuntimeError("stop here")

    monkeypatch.setattr(run_mod, "run_team", fake_run_team)
    exp = sw.Experiment("convergence", quick=True, repeats=1)
    (job,) = exp.jobs({"negotiation.gamma": 0.35, "negotiation.scheme": "average"})
    assert "negotiation.gamma=0.35" in job.key and job.scheme == "average"
    with pytest.raises(RuntimeError, match="stop here"):
        run_job(job)
    assert seen["config"].negotiation.gamma == 0.35
    assert seen["config"].negotiation.scheme == "average"
    # Without overrides the key and the config are the bench's own.
    (plain,) = exp.jobs({})
    assert plain.overrides == "" and "[" not in plain.key


def test_tune_asks_an_interrupted_trial_again_first(tmp_path: Path) -> None:
    exp = sw.Experiment("success", quick=True, repeats=1)
    space = [tn.parse_space_param("negotiation.beta=0.01:0.3", BASE)]
    url = tn.storage_url(tmp_path, None)
    study = tn.open_study(url, "t", 1, {"x": 1})
    ran: list[str] = []

    def interrupted(jobs: list) -> list:
        ran.extend(j.key for j in jobs)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tn.tune(study, space, exp, sw.Objective(), 2, 1, interrupted)

    def arrives(jobs: list) -> list:
        ran.extend(j.key for j in jobs)
        return [_row(j.key, True) for j in jobs]

    study = tn.open_study(url, "t", 1, {"x": 1})  # another process, later
    tn.tune(study, space, exp, sw.Objective(), 2, 1, arrives)
    per_trial = len(exp.jobs({}))
    assert ran[:per_trial] == ran[per_trial : 2 * per_trial]  # asked again first
    assert len(tn.complete_trials(study)) == 2 and len(set(ran)) == 2 * per_trial
    with pytest.raises(tn.StudyMismatchError, match="differs in: x"):
        tn.open_study(url, "t", 1, {"x": 2})


def test_tune_gives_up_on_a_space_the_rules_between_fields_mostly_refuse(tmp_path: Path) -> None:
    exp = sw.Experiment("success", quick=True, repeats=1)
    # d_max_m is 1.5: all but the bottom 1 % of this range is refused.
    space = [tn.parse_space_param("sensing.d_safe_m=0.01:100", BASE)]
    study = tn.open_study(tn.storage_url(tmp_path, None), "t", 1, {"x": 1})
    ran: list[str] = []

    def arrives(jobs: list) -> list:
        ran.extend(j.key for j in jobs)
        return [_row(j.key, True) for j in jobs]

    with pytest.raises(pm.ParamError, match="rules between fields refuse: narrow the --param"):
        tn.tune(study, space, exp, sw.Objective(), 5, 1, arrives)
    failed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(failed) >= 15 and all("d_max_m" in t.user_attrs["reason"] for t in failed)
    assert len(ran) == len(exp.jobs({})) * (len(study.trials) - len(failed))  # none ran


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["sweep", "--param", "negotiation.betta=0.1"], "did you mean negotiation.beta?"),
        (["sweep", "--param", "negotiation.beta=0.1", "--metric", "nope"], "--metric 'nope'"),
        (["sweep", "--param", "negotiation.beta=0.1", "--objective", "max:x"], "--objective"),
        (["sweep", "--param", "negotiation.beta=0.1", "--repeats", "0"], "--repeats"),
        (["sweep", "--param", "negotiation.beta=0.1", "--jobs", "0"], "--jobs"),
        (["tune", "--param", "negotiation.beta=0.1:2", "--trials", "2"], "less than or equal"),
        (["tune", "--param", "negotiation.beta=0.1:0.2", "--trials", "0"], "--trials"),
    ],
)
def test_bad_search_options_exit_2_naming_them(
    argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and says in err, err
    assert not (tmp_path / "o" / "runs.jsonl").exists()


def test_metrics_named_for_sweeps_are_in_the_summaries() -> None:
    from sim_harness.experiments.bench import summarise

    rows = [
        {
            "key": "k",
            "job": {"robots": 3, "fail": 0},
            "avoidance": {
                "convergence_error_deg": 1.0,
                "convergence_error_max_deg": 2.0,
                "cooperation": 0.9,
                "steps": 3,
            },
            "result": {
                "reached": True,
                "collisions": {"major": 0, "minor": 0},
                "completion_time_s": 10.0,
                "heading_error_deg": 1.0,
                "convergence_error_deg": 1.0,
                "cooperation": 0.9,
            },
        }
    ]
    for bench, metrics in sw.METRICS.items():
        got = summarise(bench, rows)
        assert set(metrics) <= set(got), (bench, set(metrics) - set(got))
    json.dumps(rows)


@pytest.mark.parametrize("n_params", [1, 2, 3])
def test_the_plot_has_a_panel_per_metric_for_any_number_of_parameters(
    n_params: int, tmp_path: Path
) -> None:
    import matplotlib.image

    specs = [
        "negotiation.beta=0.02,0.1",
        "negotiation.gamma=0.1,0.2,0.4",
        "negotiation.scheme=paper,none",
    ]
    params = [pm.parse_grid_param(s, BASE) for s in specs[:n_params]]
    points = pm.grid(params, BASE)
    results = [
        {
            "overrides": pt,
            "runs": 2,
            "objective": k / len(points),
            "summary": {
                "collision_free_rate": 0.5,
                "completion_time_mean_s": None if k == 0 else k,
            },
        }
        for k, pt in enumerate(points)
    ]
    metrics = ["collision_free_rate", "completion_time_mean_s"]
    path = tmp_path / "sweep.png"
    sw.plot(params, results, sw.Objective(), metrics, path, "title")
    height, width = matplotlib.image.imread(path).shape[:2]
    if n_params == 2:  # a heat map per metric, side by side
        assert width > 2.5 * height
    else:  # a row per metric (the objective and the two), a column per parameter
        rows, cols = 1 + len(metrics), n_params
        assert height / width == pytest.approx(2.4 * rows / max(6.0, 4.2 * cols), rel=0.05)
    table = sw.table([p.path for p in params], results, sw.Objective(), metrics, results[-1])
    assert table.count("\n") == 2 + len(points) and table.count("★") == 1


def test_the_best_setting_is_the_highest_objective_then_the_soonest_arrival() -> None:
    def res(obj: float | None, t: float | None) -> dict:
        return {"objective": obj, "completion_time_mean_s": t}

    results = [res(1.0, 95.0), res(0.9, 50.0), res(1.0, 88.0), res(None, None), res(1.0, 88.0)]
    assert sw.best_of(results) is results[2]
    assert sw.best_of([res(0.5, None), res(0.5, 80.0)])["completion_time_mean_s"] == 80.0
    assert sw.best_of([res(None, None)]) is None
