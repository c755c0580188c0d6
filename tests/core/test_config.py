import json

import pytest

from coopnav.config_files import load_config
from coopnav.core.config import ControllerConfig
from coopnav.core.model import ConfigError


def test_defaults_are_valid_and_documented_units():
    cfg = ControllerConfig()
    assert cfg.sensing.d_safe_m < cfg.sensing.d_max_m
    assert cfg.negotiation.max_neighbours == 2
    assert cfg.control_period_s == pytest.approx(1 / 60)


def test_load_toml(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[negotiation]\nscheme = "ferrante"\nbeta = 0.3\n[sensing]\nd_max_m = 2.0\n')
    cfg = load_config(f)
    assert cfg.negotiation.scheme == "ferrante"
    assert cfg.negotiation.beta == 0.3
    assert cfg.sensing.d_max_m == 2.0


def test_load_json(tmp_path):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"cooperative": {"alpha": 0.5}}))
    assert load_config(f).cooperative.alpha == 0.5


@pytest.mark.parametrize(
    ("text", "field", "problem"),
    [
        ("[negotiation]\nbeta = 1.5\n", "negotiation.beta", "less than or equal to 1"),
        ("[sensing]\nd_safe_m = 2.0\nd_max_m = 1.0\n", "sensing", "smaller than d_max_m"),
        ('[negotiation]\nscheme = "vote"\n', "negotiation.scheme", "paper"),
        ("[cooperative]\nalfa = 0.2\n", "cooperative.alfa", "Extra inputs"),
        ('[motion.fuzzy.force_rules]\nZ = "XF"\n', "motion.fuzzy", "unknown force set 'XF'"),
    ],
)
def test_errors_name_file_field_and_problem(tmp_path, text, field, problem):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_config(f)
    msg = str(exc.value)
    assert str(f) in msg
    assert field in msg
    assert problem in msg


def test_unparseable_and_missing_files(tmp_path):
    f = tmp_path / "x.toml"
    f.write_text("[[[")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(f)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.json")


def test_membership_function_points_validated():
    with pytest.raises(ValueError, match="must not decrease"):
        ControllerConfig.model_validate(
            {"motion": {"fuzzy": {"force": {"S": {"points": [0.5, 0.1, 0.9]}}}}}
        )


def test_rule_tables_merge_with_the_defaults(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(
        '[motion.fuzzy.steering_rules.TRAIL]\nPL = "SR"\n'
        '[motion.fuzzy.force_rules]\nPL = "M"\n'
        "[motion.fuzzy.force.S]\npoints = [0.1, 0.3, 0.5]\n"
    )
    cfg = load_config(f)
    fz = cfg.motion.fuzzy
    default = ControllerConfig().motion.fuzzy
    assert fz.steering_rules["TRAIL"]["PL"] == "SR"
    assert fz.steering_rules["TRAIL"]["NL"] == default.steering_rules["TRAIL"]["NL"]
    assert fz.steering_rules["LEAD"] == default.steering_rules["LEAD"]
    assert fz.force_rules["PL"] == "M" and fz.force_rules["Z"] == default.force_rules["Z"]
    assert fz.force["S"].points == (0.1, 0.3, 0.5) and fz.force["F"] == default.force["F"]


def test_every_configuration_shipped_loads() -> None:
    """Each TOML under configs/ is a valid controller configuration (a misspelt field is
    an error, not a silent default)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "configs"
    files = sorted(root.rglob("*.toml"))
    assert root / "paper.toml" in files and root / "large_team.toml" in files
    loaded = {f.name: load_config(f) for f in files}
    large = loaded["large_team.toml"]
    assert large.negotiation.max_neighbours == 16 and large.negotiation.rounds == 4
    assert large.cooperative.goal_from_centre
    assert loaded["paper.toml"].negotiation.max_neighbours == 2  # the paper's two
