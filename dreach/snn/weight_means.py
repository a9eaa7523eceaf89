"""Each sensory -> action pathway's mean weight (paper Fig. 9) read in place, compiled: the step
rows' pathway columns after a learning cycle without copying the weights.

The weights are the engine's, post-major: ``w[g, post, pre]`` (G, 2 N_a, 2 N_s), pre: smaller,
greater; post: up, down. A pathway's mean sums in the order numpy's
:func:`dreach.snn.coding.pathway_means` does over the pre-major copy (:meth:`JointNetworks.weights`),
so the rows keep their bytes: for each presynaptic neuron in turn, the pairwise sum of its
weights onto the post half (:mod:`dreach.sums`), added up (a network's weights, 12.8 kB at 20
neurons a population, stay in the cache while their columns are read).

``tests/snn/test_weight_means.py`` holds them equal to numpy's, bit for bit."""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..sums import pairwise_sum


@kernel(inline="always")
def _column_sum(w, g, row0, col, n_a) -> float:
    """numpy's pairwise sum of w[g, row0:row0 + n_a, col] for n_a <= 128 (one block: a plain
    loop under 8 terms, else eight running sums, combined pairwise, then the remainder); inlined,
    as a call per column would cost as much as its sum."""
    if n_a < 8:
        t = 0.0
        for a in range(n_a):
            t += w[g, row0 + a, col]
        return t
    r0, r1, r2, r3 = w[g, row0, col], w[g, row0 + 1, col], w[g, row0 + 2, col], w[g, row0 + 3, col]
    r4, r5, r6, r7 = w[g, row0 + 4, col], w[g, row0 + 5, col], w[g, row0 + 6, col], w[g, row0 + 7, col]
    i = 8
    while i < n_a - n_a % 8:
        r0 += w[g, row0 + i, col]
        r1 += w[g, row0 + i + 1, col]
        r2 += w[g, row0 + i + 2, col]
        r3 += w[g, row0 + i + 3, col]
        r4 += w[g, row0 + i + 4, col]
        r5 += w[g, row0 + i + 5, col]
        r6 += w[g, row0 + i + 6, col]
        r7 += w[g, row0 + i + 7, col]
        i += 8
    t = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n_a:
        t += w[g, row0 + i, col]
        i += 1
    return t


@kernel
def pathway_means_of(w, networks, n_s, n_a, out) -> None:
    """``out[m, 2 p + q]``: the mean weight of pathway (pre half p, post half q) of network
    ``networks[m]`` of ``w`` (G, 2 n_a, 2 n_s), for every m: (smaller->up, smaller->down,
    greater->up, greater->down)."""
    column = np.empty(n_a)
    count = n_s * n_a
    for m in range(networks.shape[0]):
        g = networks[m]
        for p in range(2):
            for q in range(2):
                acc = 0.0
                for s in range(n_s):
                    col = p * n_s + s
                    if n_a <= 128:
                        acc += _column_sum(w, g, q * n_a, col, n_a)
                    else:  # numpy splits such a column: its pairwise sum of a gathered copy
                        for a in range(n_a):
                            column[a] = w[g, q * n_a + a, col]
                        acc += pairwise_sum(column, 0, n_a)
                out[m, 2 * p + q] = acc / count
