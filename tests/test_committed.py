"""The tolerance helpers that compare today's numbers with committed files (tests/committed.py)."""

from __future__ import annotations

import numpy as np
import pytest
from committed import assert_same_within_ulps, ulp_distance


def test_ulp_distance_counts_representable_values_across_zero():
    x = np.array([1.0, -1.0, 0.0, 2.0 ** -1074])
    assert ulp_distance(x, np.nextafter(x, np.inf)).tolist() == [1, 1, 1, 1]
    assert ulp_distance(np.array([-0.0]), np.array([0.0])).tolist() == [0]
    assert ulp_distance(np.array([-(2.0 ** -1074)]), np.array([2.0 ** -1074])).tolist() == [2]


def test_within_ulps_passes_at_the_bound_and_fails_past_it():
    a = np.linspace(-3.0, 7.0, 11)
    b = a.copy()
    for _ in range(4):
        b = np.nextafter(b, np.inf)
    assert_same_within_ulps(b, a, ulps=4)
    with pytest.raises(AssertionError, match="5 ulps apart"):
        assert_same_within_ulps(np.nextafter(b, np.inf), a, ulps=4)
    with pytest.raises(AssertionError):
        assert_same_within_ulps(np.array([1, 2]), np.array([1, 3]))
