"""Sums in numpy's own order, compiled: a compiled mean over joints (:mod:`dreach.loop.joint_sums`)
or over a network's weights (:mod:`dreach.snn.weight_means`) equals numpy's to the last bit.

numpy sums a contiguous run of float64 pairwise: up to 128 terms in eight running sums, longer
runs split in halves, each a multiple of 8 long. ``tests/loop/test_cycle.py`` and
``tests/snn/test_weight_means.py`` hold these equal to numpy's sums."""

from __future__ import annotations

import numpy as np

from .jit import kernel


@kernel(inline="always")
def strided_block_sum(a, lo: int, n: int, stride: int) -> float:
    """numpy's pairwise sum of a[lo], a[lo + stride], ... (n terms, n <= 128): a plain loop
    under 8 terms, else eight running sums, combined pairwise, then the remainder. Inlined, so a
    caller summing many short strided runs (a weight column) pays no call per run."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i * stride]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + stride], a[lo + 2 * stride], a[lo + 3 * stride]
    r4, r5, r6, r7 = a[lo + 4 * stride], a[lo + 5 * stride], a[lo + 6 * stride], a[lo + 7 * stride]
    i = 8
    while i < n - n % 8:
        k = lo + i * stride
        r0 += a[k]
        r1 += a[k + stride]
        r2 += a[k + 2 * stride]
        r3 += a[k + 3 * stride]
        r4 += a[k + 4 * stride]
        r5 += a[k + 5 * stride]
        r6 += a[k + 6 * stride]
        r7 += a[k + 7 * stride]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i * stride]
        i += 1
    return res


@kernel
def _block_sum(a, lo: int, n: int) -> float:
    """numpy's pairwise sum of a[lo:lo + n] for n <= 128 (:func:`strided_block_sum`, stride 1)."""
    return strided_block_sum(a, lo, n, 1)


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
