"""The bounded saturation transform, the corrected form of eq. (28)."""

import warnings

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


@pytest.mark.parametrize('u_max', [0.3, 1.0, 20.0])
def test_the_bounded_form_of_the_readme_and_not_the_printed_one(u_max):
    v = np.concatenate([np.linspace(-50.0, 50.0, 101) * u_max, [1e9, -1e9]])
    u = Saturation(u_max, 1)(v[:, None])[:, 0]
    # the README's corrected (28): u = (2/pi) u_max atan(pi v / (2 u_max))
    np.testing.assert_allclose(u, (2 / np.pi) * u_max * np.arctan(np.pi * v / (2 * u_max)),
                               rtol=1e-14, atol=1e-300)
    # not the printed (28), u = (pi/2) u_max atan(2 v / (pi u_max)), which tends to 2.47 u_max
    printed = (np.pi / 2) * u_max * np.arctan(2 * v / (np.pi * u_max))
    assert np.max(np.abs(u - printed)) > u_max


def test_inverse_round_trips_and_clips_outside_the_bound():
    sat = Saturation([1.0, 3.0], 2)
    u = np.array([[0.2, -2.5], [0.999, 2.0]])
    np.testing.assert_allclose(sat(sat.inverse(u)), u, rtol=1e-9)
    for outside in ([5.0, -7.0], [-5.0, 7.0]):
        v = sat.inverse(np.array(outside))
        assert np.all(np.isfinite(v))
        # clipped to (1 - margin) u_max: the largest finite v that maps inside the bound
        np.testing.assert_allclose(sat(v), np.sign(outside) * (1 - 1e-9) * sat.u_max,
                                   rtol=1e-12)
    np.testing.assert_allclose(sat(sat.inverse(np.array([5.0, 7.0]), margin=0.1)),
                               [0.9, 2.7], rtol=1e-12)


def test_an_infinite_bound_leaves_the_channel_free_and_the_other_bounded():
    sat = Saturation([np.inf, 1.0], 2)
    alone = Saturation(1.0, 1)
    v = np.array([[100.0, 0.7], [-3.0, -40.0], [0.0, 0.0]])
    np.testing.assert_array_equal(sat(v)[:, 0], v[:, 0])
    np.testing.assert_allclose(sat(v)[:, 1], alone(v[:, 1:])[:, 0], rtol=1e-15)
    np.testing.assert_array_equal(sat.derivative(v)[:, 0], 1.0)
    np.testing.assert_allclose(sat.derivative(v)[:, 1], alone.derivative(v[:, 1:])[:, 0])
    np.testing.assert_array_equal(sat.inverse(np.array([1e6, 0.5]))[0], 1e6)
    np.testing.assert_allclose(sat.inverse(np.array([1e6, 0.5]))[1], alone.inverse([0.5])[0])


@pytest.mark.parametrize('u_max, match', [
    ([1.0, 1.0, 1.0], '3 values, the model has 2'),
    ([0.0, 1.0], 'positive'),
    ([-1.0, 1.0], 'positive'),
    ([float('nan'), 1.0], 'positive'),
])
def test_bad_bounds_are_refused(u_max, match):
    with pytest.raises(ValueError, match=match):
        Saturation(u_max, 2)


def test_bounds_given_as_integers_work_like_floats():
    np.testing.assert_array_equal(Saturation([1, 3], 2).u_max, [1.0, 3.0])
    assert Saturation(2, 1)(np.array([1e9]))[0] == pytest.approx(2.0)
    assert repr(Saturation([1, 3], 2)) == 'Saturation(u_max=[1.0, 3.0])'


def test_an_infinite_value_in_a_free_channel_passes_through_without_warning():
    # the free channel's scale is 0 and 0 * inf is NaN inside the masked branch: no warning
    sat = Saturation([np.inf, 2.0], 2)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        np.testing.assert_array_equal(sat(np.array([np.inf, np.inf])), [np.inf, 2.0])
        np.testing.assert_array_equal(sat.inverse(np.array([-np.inf, 0.0])), [-np.inf, 0.0])
