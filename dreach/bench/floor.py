"""The floor under the engine's cycle: its neuron update and its Poisson draw timed alone.

Both are the kernel's own functions (``iaf_step``, ``source_hash`` + ``source_pop``), run on one
block of ``MAX_LANES`` networks of the paper's size with their data in cache, with no spike,
synapse, plasticity or bookkeeping work around them. Their cost per item times the items of a
joint-cycle is a floor for today's float64 formulation: the whole cycle cannot cost less.
The loops have no branch on the data, so the values in the arrays do not change the timing.
Compiled with :func:`dreach.jit.kernel`, as the engine: their cache is stamped by the
kernel sources they inline, so an edit to the kernel recompiles them.
"""

from __future__ import annotations

import time

import numpy as np

from ..jit import kernel
from ..snn import kernels as K
from ..snn.memory import aligned_zeros
from ..spec import NetworkSpec
from .plan import SUBTRACT_NEURONS, network_sizes, poisson_sources

STEPS = 1500  # grid steps of one 150 ms cycle (0.1 ms)
RING_SLOTS = 10  # 1 ms delay
LAMBDA_PER_STEP = 0.2  # the state drive's 2000 Hz x 0.1 ms


@kernel
def _neurons(S, ring, spk, n_k, p22, p21, p11):
    for j in range(STEPS):
        K.iaf_step(S, ring, j % RING_SLOTS, spk, 0, n_k, p22, p21, p11, 0.0, 15.0, 0.0, 20.0)


@kernel
def _hashes(zc, key, n_s):
    for j in range(0, STEPS, 2):
        K.source_hash(zc, key, 0, n_s, j)


@kernel
def _compares(zc, thr, ring, n_s):
    n_big = 0
    for j in range(STEPS):
        shift = np.uint64(32) if j % 2 == 0 else np.uint64(0)
        n_big += K.source_pop(zc, thr, 50.0, ring, j % RING_SLOTS, 0, 0, n_s, shift)
    return n_big


@kernel
def _draws(zc, key, thr, ring, n_s):
    n_big = 0
    for j in range(STEPS):
        if j % 2 == 0:
            K.source_hash(zc, key, 0, n_s, j)
        shift = np.uint64(32) if j % 2 == 0 else np.uint64(0)
        n_big += K.source_pop(zc, thr, 50.0, ring, j % RING_SLOTS, 0, 0, n_s, shift)
    return n_big


def thresholds_u32(lam: float) -> np.ndarray:
    """The kernel's N_THRESH uint32 thresholds of a source with mean ``lam`` per step."""
    t4 = np.empty(K.N_THRESH)
    K.source_thresholds(lam, t4)
    return np.array([K.threshold_u32(t) for t in t4], dtype=np.uint32)


def _best_s(fn, reps: int) -> float:
    """Least thread CPU time of ``reps`` calls after one untimed call (compile, caches)."""
    fn()
    best = float("inf")
    for _ in range(reps):
        t0 = time.thread_time()
        fn()
        best = min(best, time.thread_time() - t0)
    return best


def measure_floor(mhz: float | None, reps: int = 15, lanes: int = K.MAX_LANES,
                  seed: int = 0) -> dict:
    """Seconds and CPU cycles (at ``mhz``; None: no cycles) per neuron update and per source draw
    of the kernel's functions alone, and per draw its hash and its compares separately."""
    net = NetworkSpec(preset="paper")
    n_iaf = network_sizes(net)[0] - SUBTRACT_NEURONS
    n_k, n_s = n_iaf * lanes, poisson_sources(net) * lanes
    rng = np.random.default_rng(seed)
    # on 64-byte lines, as the engine's state (misaligned, the neuron update costs ~1.6x more)
    S = aligned_zeros((4, n_k))
    S[K.V] = rng.uniform(0.0, 5.0, n_k)  # below threshold, no input: no spikes
    ring = aligned_zeros((RING_SLOTS, 2, max(n_k, n_s)))
    spk = aligned_zeros((n_k + 8,), np.bool_)
    zc = aligned_zeros((n_s,), np.uint64)
    key = aligned_zeros((n_s,), np.uint64)
    key[:] = rng.integers(0, 2**63, n_s).astype(np.uint64)
    thr = aligned_zeros((K.N_THRESH, n_s), np.uint32)
    thr[:] = thresholds_u32(LAMBDA_PER_STEP)[:, None]
    p22, p21, p11 = np.exp(-0.1 / 10.0), 0.0049, np.exp(-0.1 / 2.0)
    per = {
        "neuron_update": _best_s(lambda: _neurons(S, ring, spk, n_k, p22, p21, p11), reps)
        / (n_k * STEPS),
        "source_draw": _best_s(lambda: _draws(zc, key, thr, ring, n_s), reps) / (n_s * STEPS),
        "source_hash": _best_s(lambda: _hashes(zc, key, n_s), reps) / (n_s * STEPS),
        "source_compare": _best_s(lambda: _compares(zc, thr, ring, n_s), reps) / (n_s * STEPS),
    }
    out = {"lanes": lanes, "neurons_per_lane": n_iaf, "sources_per_lane": n_s // lanes,
           "drawn_sources_per_lane": n_s // lanes - net.populations.sensory,
           "reps": reps, "lambda_per_step": LAMBDA_PER_STEP}
    for name, sec in per.items():
        out[f"s_per_{name}"] = sec
        out[f"cycles_per_{name}"] = sec * mhz * 1e6 if mhz else None
    return out


def floor_per_joint_cycle(floor: dict | None) -> dict | None:
    """What the neuron updates and source draws of one joint-cycle cost at the floor's rates,
    before any spike or synapse work: every iaf neuron updated at every step, and every source
    drawn but the undriven sensory population's (which the engine does not draw). None where the
    floor was not measured or failed."""
    if not floor or "error" in floor:
        return None
    updates = floor["neurons_per_lane"] * STEPS
    draws = floor["drawn_sources_per_lane"] * STEPS
    sec = updates * floor["s_per_neuron_update"] + draws * floor["s_per_source_draw"]
    c_n, c_s = floor.get("cycles_per_neuron_update"), floor.get("cycles_per_source_draw")
    return {"s": sec, "cycles": updates * c_n + draws * c_s if c_n and c_s else None,
            "neuron_updates": updates, "source_draws": draws}
