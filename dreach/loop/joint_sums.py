"""Means and sigmas over joints in numpy's own order (its sums: :mod:`dreach.sums`), compiled:
the loop's compiled cycle (:mod:`.cycle`) gives equations 4 and 5
(:func:`~dreach.loop.metrics.mean_over_joints`, :func:`~dreach.loop.metrics.sigma_over_joints`)
to the last bit.

``tests/loop/test_cycle.py`` holds them equal to numpy's, bit for bit, at 1-4096 joints."""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..sums import pairwise_sum


@kernel
def joint_mean_sigma(d, scratch) -> tuple[float, float]:
    """(mean, sigma) of one run's per-joint distances ``d`` (J,): equations 4 and 5 as
    :func:`mean_over_joints` and :func:`sigma_over_joints` compute them, bit for bit (N-1,
    sigma 0.0 for one joint); ``scratch`` (J,) receives the squared deviations."""
    n = d.shape[0]
    mean = pairwise_sum(d, 0, n) / n
    if n < 2:
        return mean, 0.0
    for i in range(n):
        x = d[i] - mean
        scratch[i] = x * x
    return mean, np.sqrt(pairwise_sum(scratch, 0, n) / (n - 1))


@kernel
def mean_sigma_rows(d, mean, sigma, scratch) -> None:
    """:func:`joint_mean_sigma` of every row of ``d`` (B, J) into ``mean`` and ``sigma`` (B,)."""
    for b in range(d.shape[0]):
        mean[b], sigma[b] = joint_mean_sigma(d[b], scratch)

