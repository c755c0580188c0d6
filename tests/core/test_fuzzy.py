import math

import numpy as np
import pytest

from coopnav.core.config import MotionConfig
from coopnav.core.fuzzy import ControlSurface, FuzzyInference, membership
from coopnav.core.fuzzy_rules import FuzzyConfig
from coopnav.core.motion import MotionController
from coopnav.core.types import ActuatorLimits, MotionState
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS


@pytest.fixture(scope="module")
def inference():
    return FuzzyInference(FuzzyConfig())


def test_membership_shapes():
    x = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    assert membership((0.0, 1.0, 2.0), x).tolist() == [0.0, 0.0, 0.5, 1.0, 0.0]
    # Left shoulder covers the universe's low end.
    assert membership((0.0, 0.0, 1.0, 2.0), x).tolist() == [0.0, 1.0, 1.0, 1.0, 0.0]


ERRORS = np.radians(np.linspace(-180, 180, 721))


@pytest.mark.parametrize("placement", [0.3, 0.6, 1.0])
def test_leading_steering_monotonic_in_error(inference, placement):
    s, _ = inference.infer(ERRORS, placement)
    assert np.all(np.diff(s) >= -1e-9)
    assert s[-1] > 0.3 and s[0] < -0.3  # turns toward a heading on its left / right


@pytest.mark.parametrize("placement", [0.3, 0.6, 1.0])
def test_trailing_is_mirrored(inference, placement):
    lead, f_lead = inference.infer(ERRORS, placement)
    trail, f_trail = inference.infer(ERRORS, -placement)
    np.testing.assert_allclose(trail, -lead, atol=1e-9)
    np.testing.assert_allclose(f_trail, f_lead, atol=1e-9)
    assert np.all(np.diff(trail) <= 1e-9)


def test_force_falls_with_absolute_error(inference):
    _, f = inference.infer(ERRORS, 1.0)
    centre = len(ERRORS) // 2
    assert np.all(np.diff(f[centre:]) <= 1e-9)  # 0 .. 180°
    assert np.all(np.diff(f[: centre + 1]) >= -1e-9)  # -180° .. 0
    assert f[centre] > 0.8 and f[-1] < 0.5 * f[centre]  # slow while turning


def test_straight_when_aligned(inference):
    s, _ = inference.infer(0.0, np.linspace(-1, 1, 9))
    np.testing.assert_allclose(s, 0.0, atol=1e-9)


def test_surface_matches_exact_inference(inference):
    surface = ControlSurface(inference)
    rng = np.random.default_rng(0)
    e = rng.uniform(-math.pi, math.pi, 4000)
    p = rng.uniform(-1, 1, 4000)
    s_exact, f_exact = inference.infer(e, p)
    s_surf, f_surf = surface.batch(e, p)
    # Within 1% of each output's range (steering spans 2, force spans 1).
    assert np.max(np.abs(s_surf - s_exact)) < 0.02
    assert np.max(np.abs(f_surf - f_exact)) < 0.01
    for k in range(0, 4000, 97):
        s1, f1 = surface(float(e[k]), float(p[k]))
        assert s1 == pytest.approx(s_surf[k], abs=1e-12)
        assert f1 == pytest.approx(f_surf[k], abs=1e-12)


def test_motion_controller_limits_and_backtrack_reverses():
    # The platform's limits are the HAL's, given to the motion controller.
    mc = MotionController(MotionConfig(), 0.5, ActuatorLimits(math.radians(20.0), 10.0))
    cmd, err = mc.command(math.pi / 2, 0.0, 1.0, MotionState.FORWARD, -1)
    assert err == pytest.approx(math.pi / 2)
    assert 0.0 < cmd.steering_rad <= math.radians(20.0) + 1e-12
    assert 0.0 < cmd.drive_force_n <= 10.0
    back, _ = mc.command(math.pi / 2, 0.0, 1.0, MotionState.BACKTRACK, -1)
    assert back.drive_force_n == pytest.approx(-5.0)
    # Reversing mirrors steering so the team still turns toward the heading.
    assert back.steering_rad == pytest.approx(-cmd.steering_rad)
    fwd, _ = mc.command(math.pi / 2, 0.0, 1.0, MotionState.BACKTRACK, 1)
    assert fwd.drive_force_n == pytest.approx(5.0)


def test_exact_and_surface_motion_agree():
    a = MotionController(MotionConfig(use_surface=True), 0.7, LIMITS)
    b = MotionController(MotionConfig(use_surface=False), 0.7, LIMITS)
    for e in np.linspace(-3.0, 3.0, 13):
        ca, _ = a.command(float(e), 0.0, 0.8, MotionState.FORWARD, -1)
        cb, _ = b.command(float(e), 0.0, 0.8, MotionState.FORWARD, -1)
        assert ca.steering_rad == pytest.approx(cb.steering_rad, abs=0.01)
        assert ca.drive_force_n == pytest.approx(cb.drive_force_n, rel=0.02, abs=0.05)


def test_mamdani_variant_also_mirrored_and_turns_the_right_way():
    mamdani = FuzzyInference(FuzzyConfig(inference="mamdani"))
    lead, _ = mamdani.infer(ERRORS, 0.8)
    trail, _ = mamdani.infer(ERRORS, -0.8)
    np.testing.assert_allclose(trail, -lead, atol=1e-9)
    assert lead[-1] > 0.3 and lead[0] < -0.3


@pytest.mark.parametrize("placement", np.linspace(0.0, 1.0, 21))
def test_additive_monotonic_at_every_placement(inference, placement):
    s, _ = inference.infer(np.radians(np.linspace(-180, 180, 1441)), placement)
    assert np.all(np.diff(s) >= -1e-12)
