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
from ..sums import pairwise_sum, strided_block_sum


@kernel
def pathway_means_of(w, networks, n_s, n_a, out) -> None:
    """``out[m, 2 p + q]``: the mean weight of pathway (pre half p, post half q) of network
    ``networks[m]`` of ``w`` (G, 2 n_a, 2 n_s), for every m: (smaller->up, smaller->down,
    greater->up, greater->down)."""
    column = np.empty(n_a)
    count = n_s * n_a
    n_pre = 2 * n_s
    flat = w.reshape(w.size)  # (C-contiguous: a view) w[g, a, col] = flat[(g 2 n_a + a) n_pre + col]
    for m in range(networks.shape[0]):
        g = networks[m]
        for p in range(2):
            for q in range(2):
                acc = 0.0
                for s in range(n_s):
                    col = p * n_s + s
                    if n_a <= 128:
                        acc += strided_block_sum(flat, (g * 2 * n_a + q * n_a) * n_pre + col,
                                                 n_a, n_pre)
                    else:  # numpy splits such a column: its pairwise sum of a gathered copy
                        for a in range(n_a):
                            column[a] = w[g, q * n_a + a, col]
                        acc += pairwise_sum(column, 0, n_a)
                out[m, 2 * p + q] = acc / count
