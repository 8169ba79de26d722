"""The bounded saturation transform, the corrected form of eq. (28)."""

from gradnmpc_ros import Saturation
import numpy as np
import pytest


def test_bounded_for_every_v_and_tends_to_u_max():
    sat = Saturation([0.3, 2.0], 2)
    v = np.concatenate([np.linspace(-1e6, 1e6, 2001), [-1e300, 1e300]])
    u = sat(np.stack([v, v], axis=1))
    assert np.all(np.abs(u) <= [0.3, 2.0])
    np.testing.assert_allclose(np.abs(u[-1]), [0.3, 2.0], rtol=1e-6)


def test_slope_one_at_zero_and_derivative_matches_differences():
    sat = Saturation(0.5, 1)
    np.testing.assert_allclose(sat.derivative(np.zeros(1)), [1.0])
    v = np.linspace(-3.0, 3.0, 61)[:, None]
    h = 1e-6
    np.testing.assert_allclose(sat.derivative(v), (sat(v + h) - sat(v - h)) / (2 * h),
                               rtol=1e-7)


def test_not_the_printed_form_whose_limit_is_pi_squared_over_four():
    printed = (np.pi / 2) * 1.0 * np.arctan(2 * 1e9 / (np.pi * 1.0))
    assert printed == pytest.approx(np.pi ** 2 / 4)
    assert Saturation(1.0, 1)(np.array([1e9]))[0] == pytest.approx(1.0)


def test_inverse_round_trips_and_clips_outside_the_bound():
    sat = Saturation([1.0, 3.0], 2)
    u = np.array([[0.2, -2.5], [0.999, 2.0]])
    np.testing.assert_allclose(sat(sat.inverse(u)), u, rtol=1e-9)
    assert np.all(np.isfinite(sat.inverse(np.array([5.0, -7.0]))))


def test_an_infinite_bound_leaves_the_channel_free():
    sat = Saturation([np.inf, 1.0], 2)
    np.testing.assert_array_equal(sat(np.array([100.0, 0.0]))[0], 100.0)
    assert sat.derivative(np.array([100.0, 0.0]))[0] == 1.0


@pytest.mark.parametrize('u_max, match', [
    ([1.0, 1.0, 1.0], '3 values, the model has 2'),
    ([0.0, 1.0], 'positive'),
    ([-1.0, 1.0], 'positive'),
    ([float('nan'), 1.0], 'positive'),
])
def test_bad_bounds_are_refused(u_max, match):
    with pytest.raises(ValueError, match=match):
        Saturation(u_max, 2)
