"""Counter-based random numbers shared by the numba engine and the NEST backend.

Every draw is ``uniform(stream_key(seed, joint, index, stream), counter)`` (splitmix64 of a
Weyl sequence, see :mod:`dreach.snn.kernels`), so a network's random numbers depend only on its
run seed, its joint, the neuron or synapse, the stream and the grid step or cycle: never on the
batch position, the thread count or the scheduling.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K

__all__ = ["initial_weights", "exploration_uniforms", "draw_source_counts", "seeds_array"]


def seeds_array(seeds) -> np.ndarray:
    """Run seeds as a contiguous uint64 array (a copy)."""
    if isinstance(seeds, np.ndarray) and seeds.dtype == np.uint64 and seeds.ndim == 1:
        return np.array(seeds, order="C")  # (the engine's own seeds, every cycle: no loop)
    return np.ascontiguousarray(np.asarray([int(s) for s in seeds], dtype=np.uint64))


def initial_weights(seeds, n_joints: int, n_pre: int, n_post: int, w_lo: float, w_hi: float):
    """(n_batch, n_joints, n_pre, n_post) initial weights, uniform in [w_lo, w_hi] per seed."""
    s = seeds_array(seeds)
    u = np.empty((s.shape[0], n_joints, n_pre * n_post))
    K.uniform_block(s, n_joints, n_pre * n_post, K.STREAM_WEIGHTS, 0, u)
    return (w_lo + (w_hi - w_lo) * u).reshape(s.shape[0], n_joints, n_pre, n_post)


def exploration_uniforms(seeds, n_joints: int, cycle: int) -> np.ndarray:
    """(n_batch, n_joints, 2) uniforms of cycle ``cycle`` for the up/down exploration rates."""
    s = seeds_array(seeds)
    u = np.empty((s.shape[0], n_joints, 2))
    K.uniform_block(s, n_joints, 2, K.STREAM_EXPLORE, cycle, u)
    return u


def draw_source_counts(seeds, n_joints, cycle, n_steps, lam, n_iaf_by_pop) -> np.ndarray:
    """Poisson source counts (G, n_iaf, n_steps) exactly as the engine draws them in-kernel.

    Args:
        lam: (G, 6) mean count per neuron and step of each population's source
            (G = batch * joints, g = batch * n_joints + joint).
        n_iaf_by_pop: the six population sizes [N_s, N_s, N_a, N_a, N_r, N_r].
    """
    s = seeds_array(seeds)
    sizes = np.asarray(n_iaf_by_pop, dtype=np.int64)
    pop_lo = np.ascontiguousarray(np.cumsum(sizes) - sizes)
    lam = np.ascontiguousarray(lam, dtype=np.float64)
    g = lam.shape[0]
    seeds_g = np.ascontiguousarray(np.repeat(s, n_joints)[:g])
    joints_g = np.ascontiguousarray(np.tile(np.arange(n_joints, dtype=np.int64), s.shape[0])[:g])
    out = np.zeros((g, int(sizes.sum()), n_steps), dtype=np.int32)
    K.draw_counts(seeds_g, joints_g, int(cycle), int(n_steps), lam, pop_lo, sizes, out)
    return out
