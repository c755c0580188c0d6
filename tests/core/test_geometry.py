import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopnav.core.geometry import (
    angle_diff,
    blend,
    circular_mean,
    circular_std,
    mean_resultant_length,
    wrap,
)

angles = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)
unit = st.floats(min_value=0.0, max_value=1.0)


@given(angles)
def test_wrap_range_and_equivalence(a):
    w = wrap(a)
    assert -math.pi <= w < math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_mean_across_the_wrap_is_pi_not_zero():
    m = circular_mean([math.radians(179), math.radians(-179)])
    assert abs(angle_diff(m, math.pi)) < 1e-9


@given(angles, st.floats(min_value=-1.4, max_value=1.4))
def test_mean_of_symmetric_pair_is_the_centre(c, half):
    m = circular_mean([c - half, c + half])
    assert abs(angle_diff(m, c)) < 1e-7


@given(angles, angles, unit)
def test_blend_stays_between_inputs(a, b, t):
    gap = abs(angle_diff(b, a))
    if gap > math.pi - 1e-3:
        return  # opposite headings have no "between"
    r = blend(a, b, t)
    assert abs(angle_diff(r, a)) <= gap + 1e-9
    assert abs(angle_diff(r, b)) <= gap + 1e-9


@given(angles, angles)
def test_blend_endpoints(a, b):
    assert abs(angle_diff(blend(a, b, 0.0), a)) < 1e-9
    if abs(angle_diff(b, a)) < math.pi - 1e-6:
        assert abs(angle_diff(blend(a, b, 1.0), b)) < 1e-9


def test_blend_across_wrap_goes_the_short_way():
    r = blend(math.radians(170), math.radians(-170), 0.5)
    assert abs(angle_diff(r, math.pi)) < 1e-9


def test_blend_of_cancelling_vectors_keeps_first():
    assert blend(0.0, math.pi, 0.5) == 0.0


@given(st.lists(angles, min_size=1, max_size=10), angles)
def test_mean_is_rotation_equivariant(xs, shift):
    m1 = circular_mean(xs)
    if mean_resultant_length(xs) < 1e-6:
        return
    m2 = circular_mean([x + shift for x in xs])
    assert abs(angle_diff(m2, m1 + shift)) < 1e-6


def test_weighted_mean_favours_heavier():
    m = circular_mean([0.0, 1.0], [3.0, 1.0])
    assert 0.0 < m < 0.5


def test_circular_std_zero_when_equal_and_grows():
    assert circular_std([1.0, 1.0, 1.0]) < 1e-6
    assert circular_std([0.0, 0.2]) < circular_std([0.0, 0.6])
    # Small spreads: close to the linear standard deviation.
    assert math.isclose(circular_std([-0.05, 0.05]), 0.05, rel_tol=0.01)


@pytest.mark.parametrize(
    ("angles_", "weights", "match"),
    [
        ([], None, "at least one"),
        ([0.0], [0.0], "positive"),
        ([0.0], [1.0, 2.0], "weights"),
        ([0.0], [-1.0], "non-negative"),
    ],
)
def test_mean_rejects_bad_input(angles_, weights, match):
    with pytest.raises(ValueError, match=match):
        circular_mean(angles_, weights)
