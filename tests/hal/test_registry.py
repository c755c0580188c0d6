"""Backends through the registry: their names, configurations, options and limits."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from coopnav.agent import Agent
from coopnav.agent.cli import build_parser
from coopnav.agent.cli import main as agent_main
from coopnav.config_files import load_config
from coopnav.core import ControllerConfig, Mounting, RobotController
from coopnav.core.controller import NotConfiguredError
from coopnav.core.model import ConfigError
from coopnav.core.types import ActuatorLimits, LightReading, Perception, RangeScan
from coopnav.hal.fake import FakeHAL, FakeHALConfig
from coopnav.hal.registry import (
    RobotContext,
    backend_names,
    load_backend_config,
    make_hal,
    open_robot,
)
from coopnav.hal.sim import SimHAL, SimHALConfig
from coopnav.transport.memory import InMemoryNetwork


def test_agent_hal_choices_are_the_registered_backends() -> None:
    hal = next(a for a in build_parser()._actions if a.dest == "hal")
    assert list(hal.choices) == backend_names() == ["fake", "mavlink", "sim"]


def test_backend_config_file_and_options_are_validated_and_named(tmp_path: Path) -> None:
    f = tmp_path / "sim.toml"
    f.write_text("frame_timeout_s = 2.5\n")
    cfg = load_backend_config("sim", f, {"connect_timeout_s": 4.0})
    assert isinstance(cfg, SimHALConfig)
    assert (cfg.frame_timeout_s, cfg.connect_timeout_s) == (2.5, 4.0)
    f.write_text("frame_timeout_s = -1\n")
    with pytest.raises(ConfigError, match=r"sim.toml: frame_timeout_s: Input should be greater"):
        load_backend_config("sim", f)
    with pytest.raises(ConfigError, match=r"--connect-timeout-s 0.0: Input should be greater"):
        load_backend_config("sim", None, {"connect_timeout_s": 0.0})
    f.write_text('type = "fake"\n')
    with pytest.raises(ConfigError, match="is not the 'sim' backend's"):
        load_backend_config("sim", f)
    # A robot process keeps the wall clock unless its file says otherwise.
    assert load_backend_config("fake", None, for_process=True).clock == "wall"
    assert load_backend_config("fake").clock == "steps"


def test_an_option_of_another_backend_is_a_user_error(capsys) -> None:
    code = agent_main(["--hal", "fake", "--team", "t", "--robot", "0", "--frame-timeout-s", "2"])
    assert code == 2
    assert "--frame-timeout-s is an option of --hal sim, not --hal fake" in capsys.readouterr().err


def test_make_hal_builds_the_backend_its_config_names() -> None:
    class Port:
        limits = ActuatorLimits(0.5, 7.0)
        range_reach_m = 2.0
        t_s = 10.0

        def clock(self) -> float:
            return self.t_s

    hal = make_hal(SimHALConfig(robot_id=2), port=Port())
    assert isinstance(hal, SimHAL) and hal.index == 2
    assert hal.range_reach_m == 2.0 and hal.now_s() == 10.0
    # Its own clock: started 1000 s earlier than the world's and 100 ppm fast.
    own = make_hal(SimHALConfig(clock_offset_s=1000.0, clock_drift_ppm=100.0), port=Port())
    assert own.now_s() == pytest.approx(1000.0 + 10.0 * 1.0001, abs=1e-12)
    fake = make_hal(FakeHALConfig(range_m=1.2))
    assert isinstance(fake, FakeHAL) and fake.range_reach_m == 1.2


def test_fake_opener_reads_the_mounting() -> None:
    cfg = load_backend_config("fake", None, {"mounting": "0.4,-0.2,0.5,90,0.3"})
    robot = open_robot(cfg, RobotContext("t", 0, 1))
    m = robot.mounting
    assert (m.x_m, m.y_m, m.half_length_m, m.half_width_m) == (0.4, -0.2, 0.5, 0.3)
    assert m.yaw_rad == pytest.approx(math.pi / 2)
    assert robot.initial_heading_rad == pytest.approx(-math.pi / 2)
    assert not robot.paced and robot.hal.limits.max_drive_force_n == 20.0
    with pytest.raises(ConfigError, match="--mounting '1,2': need 3, 4 or 5"):
        load_backend_config("fake", None, {"mounting": "1,2"})


def _max_command(steering_limit_deg: float, max_drive_force_n: float) -> tuple[float, float]:
    """The largest steering and force an agent commands on a fake robot with these
    limits, turning toward a light 90° to its left."""
    hal = FakeHAL(
        FakeHALConfig(
            light_x_m=0.0,
            light_y_m=10.0,
            steering_limit_deg=steering_limit_deg,
            max_drive_force_n=max_drive_force_n,
        )
    )
    ctrl = RobotController(0, Mounting(0.5, 0.0, 0.5), ControllerConfig(), 0.0)
    agent = Agent(0, "t", hal, InMemoryNetwork("t", 1).endpoint(0), ctrl, incarnation=1)
    agent.start()
    assert ctrl.limits == hal.limits
    recs = [agent.tick() for _ in range(30)]
    agent.close()
    return (
        max(abs(r.output.command.steering_rad) for r in recs),
        max(abs(r.output.command.drive_force_n) for r in recs),
    )


def test_the_controller_takes_its_limits_from_the_hal() -> None:
    steer_ref, force_ref = _max_command(35.0, 20.0)
    steer, force = _max_command(12.0, 6.0)
    # The same normalised outputs, scaled to the HAL's limits.
    assert steer == pytest.approx(steer_ref * 12.0 / 35.0, rel=1e-9)
    assert force == pytest.approx(force_ref * 6.0 / 20.0, rel=1e-9)
    assert steer <= math.radians(12.0)


def test_a_controller_without_limits_refuses_to_step() -> None:
    ctrl = RobotController(0, Mounting(0.5, 0.0, 0.5))
    p = Perception(0.0, RangeScan.empty(), LightReading(0.0))
    with pytest.raises(NotConfiguredError, match="configure"):
        ctrl.step(p, [], 0.0)
    with pytest.raises(ValueError, match="positive"):
        ctrl.configure(ActuatorLimits(0.0, 20.0))


def test_former_section_name_is_read_with_a_warning(tmp_path: Path, caplog) -> None:
    f = tmp_path / "old.toml"
    f.write_text("[transport]\nalpha = 0.5\n")
    with caplog.at_level("WARNING"):
        assert load_config(f).cooperative.alpha == 0.5
    assert "[transport] is deprecated" in caplog.text and "old.toml" in caplog.text
    f.write_text("[transport]\nalpha = 0.5\n[cooperative]\nalpha = 0.4\n")
    with pytest.raises(ConfigError, match="not both"):
        load_config(f)


def test_platform_limits_in_the_controller_config_are_refused(tmp_path: Path) -> None:
    f = tmp_path / "limits.toml"
    f.write_text("[motion]\nsteering_limit_deg = 30.0\n")
    with pytest.raises(ConfigError, match="limits come from the robot's HAL"):
        load_config(f)
