"""Sums, means and sigmas over joints in numpy's own order, compiled: the loop's compiled cycle
(:mod:`.cycle`) gives equations 4 and 5 (:func:`~dreach.loop.metrics.mean_over_joints`,
:func:`~dreach.loop.metrics.sigma_over_joints`) to the last bit.

``tests/loop/test_cycle.py`` holds them equal to numpy's, bit for bit, at 1-4096 joints."""

from __future__ import annotations

import numpy as np

from ..jit import kernel


@kernel
def _block_sum(a, lo: int, n: int) -> float:
    """numpy's pairwise sum of a[lo:lo + n] for n <= 128: a plain loop under 8 terms, else
    eight running sums, combined pairwise, then the remainder."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@kernel
def pairwise_sum(a, lo: int, n: int) -> float:
    """Sum of a[lo:lo + n] in numpy's own order (its pairwise summation: blocks of up to 128
    terms, halves, each a multiple of 8 long, beyond), so compiled means equal numpy's bit for
    bit. numpy recurses; this walks the same tree with a stack (a recursive function does not
    survive numba's cache when another compiled function calls it)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    frame_lo = np.empty(64, dtype=np.int64)  # 64 halvings: more terms than memory holds
    frame_n = np.empty(64, dtype=np.int64)
    frame_stage = np.empty(64, dtype=np.int64)  # 0: new, 1: left half summed, 2: both
    values = np.empty(64)
    top, n_values = 0, 0
    frame_lo[0], frame_n[0], frame_stage[0] = lo, n, 0
    while top >= 0:
        f_lo, f_n = frame_lo[top], frame_n[top]
        if f_n <= 128:
            values[n_values] = _block_sum(a, f_lo, f_n)
            n_values += 1
            top -= 1
            continue
        half = f_n // 2
        half -= half % 8
        if frame_stage[top] == 0:
            frame_stage[top] = 1
            top += 1
            frame_lo[top], frame_n[top], frame_stage[top] = f_lo, half, 0
        elif frame_stage[top] == 1:
            frame_stage[top] = 2
            top += 1
            frame_lo[top], frame_n[top], frame_stage[top] = f_lo + half, f_n - half, 0
        else:
            n_values -= 1
            values[n_values - 1] = values[n_values - 1] + values[n_values]
            top -= 1
    return values[0]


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

