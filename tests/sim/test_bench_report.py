"""The bench's report draws each column's runs (no runs needed: rows made here)."""

from __future__ import annotations

from sim_harness.experiments.bench_report import series_figure


def _row(scheme: str, config: str, level: float) -> dict:
    return {
        "job": {"bench": "convergence", "scheme": scheme, "config": config},
        "series": {
            "t_s": [0.0, 0.1, 0.2],
            "convergence_error_deg": [level, level + 1.0, level],
            "cooperation": [1.0, 0.5, 1.0],
            "avoiding": [False, True, False],
        },
    }


def test_the_convergence_figures_draw_a_line_per_column_named_by_configuration() -> None:
    columns = {
        "configs/paper.toml": {"config": "/x/configs/paper.toml", "scheme": "paper"},
        "defaults": {"config": None, "scheme": "paper"},
    }
    rows = [_row("paper", "/x/configs/paper.toml", 5.0), _row("paper", "", 1.0)]
    fig = series_figure(rows, list(columns), columns, "convergence_error_deg", "deg")
    lines = {ln.get_label(): list(ln.get_ydata()) for ln in fig.axes[0].lines}
    assert set(lines) == {"configs/paper.toml", "defaults"}
    assert lines["configs/paper.toml"][:2] == [5.0, 6.0] and lines["defaults"][:2] == [1.0, 2.0]


def test_a_step_no_run_has_a_value_for_is_a_gap_and_no_warning() -> None:
    import math
    import warnings

    row = _row("paper", "", 1.0)
    row["series"]["convergence_error_deg"][1] = None  # e.g. a step no pair of robots saw
    columns = {"defaults": {"config": None, "scheme": "paper"}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = series_figure([row], ["defaults"], columns, "convergence_error_deg", "deg")
    (line,) = fig.axes[0].lines
    y = list(line.get_ydata())
    assert y[0] == 1.0 and math.isnan(y[1]) and y[2] == 1.0
