"""Phase 10 of a step (:mod:`.cycle`): the Poisson sources, one per iaf neuron, and their
once-per-cycle setup.

Each source emits iid Poisson(lam) counts per step, by inversion of a 32-bit uniform (one
splitmix64 hash serves two steps: high half even, low half odd, :mod:`.rng`). The counts below
N_THRESH = 4 come from branch-free compares of the hash's 32-bit half with floor(2^32 P(X <=
0..3)), one SIMD loop per population of a block (of the two sensory populations, only the one
each network drives is drawn); the rare larger counts (and lam > 30, a normal approximation) are
drawn exactly by :func:`.rng.poisson_from_u`. :func:`draw_counts` gives the NEST backend the very
same counts.

Near-copies kept apart: :func:`source_pop` / :func:`source_pop_split` and :func:`source_fix` /
:func:`source_fix_split` differ in where a count goes. One function choosing by a flag would have
a branch around its loop, and numba then keeps an atomic reference-count increment and decrement
of every array it takes at every call (once per population and step).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...jit import kernel
from .layout import N_POPS, N_THRESH, STREAM_POISSON, STREAM_POISSON_BIG
from .rng import GAMMA, LO32, half_uniform, mix64, poisson_count, poisson_from_u, stream_key


@kernel(inline="always")
def threshold_u32(t):
    """A threshold t in [0, 1] as the 32-bit integer the hash halves are compared with: a half h
    has h 2^-32 > t exactly when h > floor(2^32 t) (capped at 2^32 - 1)."""
    return np.uint32(min(math.floor(t * 4294967296.0), 4294967295.0))


@kernel
def source_thresholds(lam, out):
    """out[0..3] = P(X <= 0..3) for X ~ Poisson(lam), accumulated as :func:`poisson_from_u`
    does, so that [u > out[0]] + ... + [u > out[3]] is its count whenever that is below 4. For
    lam > 30 (the normal branch) every u > P(0) goes to the exact draw; lam <= 0: never a spike."""
    if lam <= 0.0:
        for k in range(N_THRESH):
            out[k] = 2.0
        return
    p = math.exp(-lam)
    s = p
    out[0] = s
    for k in range(1, N_THRESH):
        p *= lam / k
        s += p
        out[k] = s if lam <= 30.0 else out[0]


@kernel(inline="always")
def _count_times_w(h, t0, t1, t2, t3, wk):
    """count * wk for the 32-bit hash half h of a source with thresholds t0..t3: h > floor(2^32 t)
    exactly when the uniform h 2^-32 > t, and the selected weights sum to count * wk exactly
    (w + w + w = 3 w). Scalars only: an array passed to an inlined function costs a
    reference-count atomic per call."""
    return ((wk if h > t0 else 0.0) + (wk if h > t1 else 0.0)
            + (wk if h > t2 else 0.0) + (wk if h > t3 else 0.0))


@kernel(noalias=True)
def source_hash(zc, key, lo, hi, gs):
    """Phase 10, first half: the hash of every source k in [lo, hi) for the pair of steps that
    contains ``gs`` (one 64-bit hash serves two steps, its high half the even one).

    ``key`` holds each source's stream key advanced to its network's cycle start and ``gs`` the
    step relative to it (see :func:`cycle_sources`). Each phase-10 function is one loop with no
    branch around it: a branch around a loop in a function that takes arrays keeps numba's
    reference-count pruning from removing the atomic increments on its arrays at every call.
    """
    c2 = np.uint64(gs >> 1) * GAMMA
    for k in range(np.uint64(lo), np.uint64(hi)):
        zc[k] = mix64(key[k] + c2)


@kernel(noalias=True)
def source_pop(zc, thr, wk, ring, slot, ch, lo, hi, shift):
    """Phase 10 for the sources of one population in a block (k in [lo, hi)), one SIMD loop.

    ``shift`` (32 on even steps, 0 on odd ones) selects the hash half of the step. Counts below
    N_THRESH come from the thresholds; returns whether some source needs its exact count
    (>= N_THRESH, rare), which :func:`source_fix` then adds.
    """
    # the compares stay in integers (x86 has no SIMD int64 -> float), the thresholds are uint32
    # and the population's weight one scalar: the loop streams 40 bytes per source and step, not 64
    n_big = 0
    for k in range(np.uint64(lo), np.uint64(hi)):
        h = np.uint32((zc[k] >> shift) & LO32)
        ring[slot, ch, k] += _count_times_w(h, thr[0, k], thr[1, k], thr[2, k], thr[3, k], wk)
        n_big += h > thr[3, k]
    return n_big > 0


@kernel(noalias=True)
def source_pop_split(zc, thr, wk, ring, slot, ch, ma, mb, off, n, shift):
    """:func:`source_pop` for the driven sensory neurons only: entry k (< n) is neuron i of the
    population a network drives, whose counts go to ``ring[slot, ch, k]`` (``ma[k] = 1``,
    smaller) or to ``ring[slot, ch, k + off]`` (``mb[k] = 1``, greater); the undriven population
    is not drawn."""
    n_big = 0
    for k in range(np.uint64(n)):
        h = np.uint32((zc[k] >> shift) & LO32)
        cw = _count_times_w(h, thr[0, k], thr[1, k], thr[2, k], thr[3, k], wk)
        ring[slot, ch, k] += cw * ma[k]
        ring[slot, ch, k + np.uint64(off)] += cw * mb[k]
        n_big += h > thr[3, k]
    return n_big > 0


@kernel(noalias=True)
def source_fix_split(zc, key_big, thr_f, wk, lam_k, ring, slot, ch, ma, mb, off, n, gs, step0_k, j):
    """:func:`source_fix` for :func:`source_pop_split`'s sources."""
    odd = (gs & 1) != 0
    for k in range(n):
        u = half_uniform(zc[k], odd)
        if u > thr_f[N_THRESH - 1, k]:
            la = lam_k[k]
            c = poisson_from_u(u, key_big[k], step0_k[k] + j, la, math.exp(-la))
            x = (c - N_THRESH) * wk
            ring[slot, ch, k] += x * ma[k]
            ring[slot, ch, k + off] += x * mb[k]


@kernel(noalias=True)
def source_fix(zc, key_big, thr_f, w_k, lam_k, ring, slot, ch, lo, hi, gs, step0_k, j):
    """The exact count of every source of [lo, hi) whose uniform lies above its last threshold
    (``step0_k``: the grid step at which each source's network began this cycle)."""
    odd = (gs & 1) != 0
    for k in range(lo, hi):
        z = zc[k]
        u = half_uniform(z, odd)
        if u > thr_f[N_THRESH - 1, k]:
            la = lam_k[k]
            c = poisson_from_u(u, key_big[k], step0_k[k] + j, la, math.exp(-la))
            ring[slot, ch, k] += (c - N_THRESH) * w_k[k]


@kernel
def source_record(zc, key_big, lam_k, w_k, ring, slot, ch, rec, lo, hi, gs, j, g_lo, lane_of,
                   neuron_of, step0_k):
    """:func:`source_pop` + :func:`source_fix` with every count drawn exactly and recorded
    (tests, NEST parity), on the hashes :func:`source_hash` left in ``zc``."""
    odd = (gs & 1) != 0
    for k in range(lo, hi):
        la = lam_k[k]
        if la <= 0.0:
            continue
        z = zc[k]
        u = half_uniform(z, odd)
        c = poisson_from_u(u, key_big[k], step0_k[k] + j, la, math.exp(-la))
        if c > 0:
            ring[slot, ch, k] += c * w_k[k]
            rec[g_lo + lane_of[k], neuron_of[k], j] = c


@kernel
def source_keys(seeds, joints, n_networks, L, n_iaf, key, key_big):
    """key[b, i L + lane] = stream_key(seed, joint, i, STREAM_POISSON) of network b L + lane
    (and key_big with STREAM_POISSON_BIG); padding lanes keep 0."""
    for g in range(n_networks):
        b = g // L
        lane = g - b * L
        for i in range(n_iaf):
            key[b, i * L + lane] = stream_key(seeds[g], joints[g], i, STREAM_POISSON)
            key_big[b, i * L + lane] = stream_key(seeds[g], joints[g], i, STREAM_POISSON_BIG)


@kernel
def draw_counts(seeds, joints, cycle, n_steps, lam, pop_lo, pop_n, out):
    """Source counts out[g, i, j] exactly as the engine draws them (for the NEST backend)."""
    for g in range(lam.shape[0]):
        for pop in range(N_POPS):
            la = lam[g, pop]
            if la <= 0.0:
                continue
            p0 = math.exp(-la)
            for i in range(pop_lo[pop], pop_lo[pop] + pop_n[pop]):
                key = stream_key(seeds[g], joints[g], i, STREAM_POISSON)
                key_big = stream_key(seeds[g], joints[g], i, STREAM_POISSON_BIG)
                for j in range(n_steps):
                    out[g, i, j] = poisson_count(key, key_big, cycle * n_steps + j, la, p0)


class Sources(NamedTuple):
    """A block's sources for one cycle, per flat index k = i L + lane unless said otherwise."""

    key: np.ndarray  # (n_k,) uint64 stream key advanced to the network's cycle start
    key_big: np.ndarray  # (n_k,) uint64 key of the second uniform (normal branch)
    step0: np.ndarray  # (n_k,) int64 grid step at which the network began this cycle
    zc: np.ndarray  # (n_k,) uint64 hashes of the current pair of steps
    thr_f: np.ndarray  # (N_THRESH, n_k) P(X <= 0..3); above every uniform where the source is off
    thr: np.ndarray  # (N_THRESH, n_k) uint32: the same as 32-bit hash halves
    w: np.ndarray  # (n_k,) weight (pA)
    lam: np.ndarray  # (n_k,) mean per step
    pop_on: np.ndarray  # (N_POPS,) bool: drawn population by population (on in some lane)
    pop_on_all: np.ndarray  # (N_POPS,) bool: on in some lane (also the split sensory ones)
    pop_ch: np.ndarray  # (N_POPS,) input channel of each population (0 excitatory, 1 inhibitory)
    split_on: bool  # the driven sensory populations drawn together (entries i L + lane, below)
    zcv: np.ndarray  # (n_sk,) uint64 hashes of the driven sensory sources
    keyv: np.ndarray  # (n_sk,) their keys, as ``key``
    keybv: np.ndarray  # (n_sk,)
    thrv: np.ndarray  # (N_THRESH, n_sk) uint32
    thrfv: np.ndarray  # (N_THRESH, n_sk)
    lamv: np.ndarray  # (n_sk,)
    ma: np.ndarray  # (n_sk,) 1.0 where the network drives `smaller`
    mb: np.ndarray  # (n_sk,) 1.0 where it drives `greater`
    split_off: int  # flat offset of `greater` from `smaller`
    n_sk: int  # n_s L (0 unless split)
    seg: np.ndarray  # (n_seg, 3) int64 [lo, hi) and channel of each run of drawn populations
    seg_w: np.ndarray  # (n_seg,) the weight (pA) shared by a run's sources


@kernel
def cycle_sources(P, key_blk, key_big_k, lam, g_lo, step0, do_rec):
    """The block's :class:`Sources` for this cycle (``key_blk``, ``key_big_k``: its rows of
    State.src_key / src_key_big; ``lam`` (Gp, 6); ``step0`` (L,): each lane's first grid step).

    The keys are advanced to each lane's cycle start: hash(key + (step >> 1) GAMMA) with
    step >> 1 = (step0 >> 1) + ((j + (step0 & 1)) >> 1). Each network drives at most one sensory
    population (its latched sign): unless recording, only that one's sources are drawn, entry
    i L + lane standing for neuron i of the driven population.
    """
    L = P.lanes
    n_k = P.neuron_of.shape[0]
    pop_lo, pop_n, pop_w, lane_of = P.pop_lo, P.pop_n, P.pop_w, P.lane_of
    key_k = np.empty(n_k, dtype=np.uint64)
    step0_k = np.empty(n_k, dtype=np.int64)
    for k in range(n_k):
        s0 = step0[lane_of[k]]
        step0_k[k] = s0
        key_k[k] = key_blk[k] + np.uint64(s0 >> 1) * GAMMA
    zc = np.empty(n_k, dtype=np.uint64)
    thr_f = np.empty((N_THRESH, n_k))
    thr = np.empty((N_THRESH, n_k), dtype=np.uint32)
    w_k = np.zeros(n_k)
    lam_k = np.zeros(n_k)
    pop_on = np.zeros(N_POPS, dtype=np.bool_)
    t4 = np.empty(N_THRESH)
    for lane in range(L):
        g = g_lo + lane
        for pop in range(N_POPS):
            la = lam[g, pop]
            source_thresholds(la, t4)
            if la > 0.0:
                pop_on[pop] = True
            for i in range(pop_lo[pop], pop_lo[pop] + pop_n[pop]):
                k = i * L + lane
                lam_k[k] = la
                w_k[k] = pop_w[pop]
                for x in range(N_THRESH):
                    thr_f[x, k] = t4[x]
                    thr[x, k] = threshold_u32(t4[x])
    pop_on_all = pop_on.copy()  # (pop_on is narrowed below for the split sensory draw)
    pop_ch = np.zeros(N_POPS, dtype=np.int64)
    for pop in range(N_POPS):
        pop_ch[pop] = 0 if (pop_w[pop] >= 0.0 or not P.two_ch) else 1
    n_s = P.n_s
    split = not do_rec and pop_lo[0] == 0 and pop_w[0] == pop_w[1] and pop_n[0] == pop_n[1]
    for lane in range(L):
        if lam[g_lo + lane, 0] > 0.0 and lam[g_lo + lane, 1] > 0.0:
            split = False
    n_sk = n_s * L if split else 0
    zcv = np.empty(n_sk, dtype=np.uint64)
    keyv = np.empty(n_sk, dtype=np.uint64)
    keybv = np.empty(n_sk, dtype=np.uint64)
    thrv = np.empty((N_THRESH, n_sk), dtype=np.uint32)
    thrfv = np.empty((N_THRESH, n_sk))
    lamv = np.empty(n_sk)
    ma = np.empty(n_sk)
    mb = np.empty(n_sk)
    split_on = False
    if split:
        for lane in range(L):
            dp = 1 if lam[g_lo + lane, 1] > 0.0 else 0
            for i in range(n_s):
                k = i * L + lane
                src = (pop_lo[dp] + i) * L + lane
                keyv[k] = key_k[src]
                keybv[k] = key_big_k[src]
                lamv[k] = lam_k[src]
                for x in range(N_THRESH):
                    thrv[x, k] = thr[x, src]
                    thrfv[x, k] = thr_f[x, src]
                ma[k] = 1.0 - dp
                mb[k] = float(dp)
        split_on = pop_on[0] or pop_on[1]
        pop_on[0] = False
        pop_on[1] = False
    split_off = (pop_lo[1] - pop_lo[0]) * L
    seg, seg_w = source_runs(pop_on, pop_lo, pop_n, pop_w, pop_ch, L)
    return Sources(key_k, key_big_k, step0_k, zc, thr_f, thr, w_k, lam_k, pop_on, pop_on_all,
                   pop_ch, split_on, zcv, keyv, keybv, thrv, thrfv, lamv, ma, mb, split_off, n_sk,
                   seg, seg_w)


@kernel
def source_runs(pop_on, pop_lo, pop_n, pop_w, pop_ch, L):
    """The drawn populations as runs of flat indices [lo, hi): adjacent populations with the same
    weight and channel (the two exploration populations, the two reward populations) are one run,
    drawn by one call per step instead of one each. Exact: every source k is drawn and added by
    itself, whatever the run it is in."""
    seg = np.zeros((N_POPS, 3), dtype=np.int64)
    seg_w = np.zeros(N_POPS)
    n = 0
    for pop in range(N_POPS):
        if not pop_on[pop]:
            continue
        lo = pop_lo[pop] * L
        hi = (pop_lo[pop] + pop_n[pop]) * L
        if n > 0 and seg[n - 1, 1] == lo and seg[n - 1, 2] == pop_ch[pop] \
                and seg_w[n - 1] == pop_w[pop]:
            seg[n - 1, 1] = hi
            continue
        seg[n, 0] = lo
        seg[n, 1] = hi
        seg[n, 2] = pop_ch[pop]
        seg_w[n] = pop_w[pop]
        n += 1
    return seg[:n].copy(), seg_w[:n].copy()
