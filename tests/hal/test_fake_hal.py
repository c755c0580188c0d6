import math

import numpy as np
import pytest

from coopnav.hal import (
    ActuatorCommand,
    HalError,
    Lifecycle,
    LinkLostError,
    NotActiveError,
    NotConfiguredError,
    ReadError,
    backend_names,
    make_hal,
    validate_frame,
)
from coopnav.hal.fake import FakeHAL, FakeHALConfig, FakeObstacle


def test_lifecycle_refuses_commands_before_activation():
    hal = FakeHAL()
    with pytest.raises(NotConfiguredError):
        hal.read()
    with pytest.raises(NotActiveError, match="activate"):
        hal.write(ActuatorCommand(0.0, 1.0))
    with pytest.raises(NotConfiguredError):
        hal.activate()
    hal.configure()
    assert hal.state is Lifecycle.INACTIVE
    hal.read()  # readings available once configured
    with pytest.raises(NotActiveError):
        hal.write(ActuatorCommand(0.0, 1.0))
    hal.activate()
    hal.write(ActuatorCommand(0.1, 5.0))
    hal.deactivate()
    assert hal.state is Lifecycle.INACTIVE
    assert hal.applied[-1] == ActuatorCommand.stop()  # deactivation stops safely
    hal.close()
    hal.close()  # idempotent
    assert hal.state is Lifecycle.CLOSED
    with pytest.raises(HalError):
        hal.configure()


def test_write_returns_what_was_sent_after_clipping():
    hal = FakeHAL(FakeHALConfig(steering_limit_deg=20.0, max_drive_force_n=10.0))
    with hal:
        hal.activate()
        sent = hal.write(ActuatorCommand(1.0, -50.0))
        assert sent.steering_rad == pytest.approx(math.radians(20.0))
        assert sent.drive_force_n == -10.0
        assert hal.write(ActuatorCommand(math.nan, 3.0)) == ActuatorCommand.stop()
    assert hal.state is Lifecycle.CLOSED


def test_commands_move_the_fake_robot_and_sensors_see_the_world():
    cfg = FakeHALConfig(
        obstacles=(FakeObstacle(x_m=1.0, y_m=0.0, radius_m=0.2),), light_x_m=5.0, light_y_m=5.0
    )
    hal = make_hal(cfg)
    with hal:
        hal.activate()
        f = hal.read()
        assert np.nanmin(f.scan.ranges_m) == pytest.approx(0.8, abs=0.01)
        assert f.light.bearing_rad == pytest.approx(math.pi / 4, abs=1e-6)
        hal.write(ActuatorCommand(0.0, 10.0))
        for _ in range(60):
            f = hal.read()
        assert f.position_m[0] > 0.2
        assert f.stamp_s == pytest.approx(61 / 60)


@pytest.mark.parametrize(
    ("switch", "error"), [("lost_feedback", LinkLostError), ("failing_reads", ReadError)]
)
def test_fault_switches_fail_reads(switch, error):
    hal = FakeHAL()
    hal.configure()
    setattr(hal.faults, switch, True)
    with pytest.raises(error):
        hal.read()


def test_nan_and_stuck_sensor():
    hal = FakeHAL(FakeHALConfig(obstacles=(FakeObstacle(x_m=1.0, y_m=0.0, radius_m=0.2),)))
    hal.configure()
    hal.faults.nan_readings = True
    with pytest.raises(ReadError, match="heading"):
        validate_frame(hal.read())
    hal.faults.nan_readings = False
    hal.faults.stuck_sensor = True
    a, b = hal.read(), hal.read()
    assert a is b


def test_unknown_backend_is_a_clear_error():
    class Cfg:
        type = "serial-magic"

    with pytest.raises(HalError, match=r"unknown HAL backend type 'serial-magic'.*fake"):
        make_hal(Cfg())
    assert {"fake", "sim"} <= set(backend_names())


def test_safe_stop_survives_a_lost_link():
    hal = FakeHAL()
    hal.configure()
    hal.activate()
    hal.faults.failing_writes = True
    hal.safe_stop()  # must not raise
    with pytest.raises(LinkLostError):
        hal.write(ActuatorCommand(0.0, 1.0))
