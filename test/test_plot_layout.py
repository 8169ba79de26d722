"""Tests of gradnmpc_ros.logs.layout: gaps, panels and the time window of the figures."""

from gradnmpc_ros.logs.layout import broken
import numpy as np
from plot_samples import (  # noqa: F401 - ament_prefix: autouse
    ament_prefix)


def test_broken_inserts_nan_only_in_gaps():
    t, v = broken(np.array([0.0, 0.01, 0.02, 0.5, 0.51]), np.arange(5.0), 0.03)
    np.testing.assert_allclose(t, [0.0, 0.01, 0.02, 0.26, 0.5, 0.51])
    assert np.isnan(v[3]) and not np.isnan(np.delete(v, 3)).any()
    t2, v2 = broken(np.array([0.0, 0.01]), np.ones((2, 3)), 0.03)
    assert v2.shape == (2, 3)
