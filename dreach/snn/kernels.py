"""Numba kernels of the engine: iaf_psc_exp, STICK, lazy dopamine-STDP, Poisson sources, RNG.

Every function here is ``@njit`` over flat contiguous arrays; no I/O, no Python objects besides
the NamedTuples of arrays that group them (:class:`Params`, :class:`State`, :class:`CycleIn`,
:class:`CycleOut`).

Layout: networks ``g`` are grouped in blocks of ``L`` lanes (``g = block * L + lane``). The
iaf neurons of a block are stored neuron-major with the lane innermost, ``k = i * L + lane``, so
one neuron update is the same SIMD instruction for L networks; the arithmetic of each lane is
that of one network alone (no cross-lane operation), so a network's result never depends on its
block, its lane or its batch-mates. Synapses, traces, the STICK block and the volume transmitters
are per network (``[g, ...]``).

One step of a block runs the phases of ``docs/engine.md`` in order, numbered in
:func:`_block_cycle`: 1 :func:`iaf_step` per neuron type, 2 :func:`_collect_spikes`, 3
:func:`_stick_step` (subtract block), 4 :func:`_vt_step` (volume transmitters), 5
:func:`_post_arrivals`, 6 :func:`_pre_spike`, 7 traces, 8 winner-take-all and reward,
9 :func:`_source_hash` and :func:`_source_pop` (Poisson sources).

Reference counts: numba increments and decrements an array's reference count with an atomic
instruction wherever its pruning pass cannot prove the pair redundant: in
a function that takes arrays and has a branch around a loop or a call, or in an
``inline="always"`` function that takes arrays. Such atomics at every step once cost ~13 % of a
frozen 6-DoF cycle. So the functions called inside the step loop are leaves with one loop nest
and no branch around it (the branches stay in :func:`_block_cycle`, whose own atomics run once
per cycle), inlined helpers take scalars only, and no array view is made inside the loop; only
:func:`_stick_step`, called at the few steps with subtract-block input, keeps some.

Equations (h = resolution, all times relative to the cycle start T0, T_j = (j + 1) h):

* iaf_psc_exp (NEST 3.10 order, V relative to E_L): if not refractory
  ``V <- P22 V + P21ex I_ex + P21in I_in + P20 I_e`` else count down; ``I <- P11 I + arrivals``;
  ``V >= theta`` -> spike stamped at the step end, ``V <- V_reset``, refractory for t_ref/h steps.
  When tau_syn_ex == tau_syn_in (every preset) the two currents obey the same equation and are
  kept as one sum ``I = I_ex + I_in`` (``Params.two_ch`` False): the same law, differing from
  NEST's two-current sum in the last bits only.
* A neuron type whose only input is its own sources (sensory, reward) is not updated in a cycle
  in which those sources are off in every lane of the block and its state and pending inputs
  are all exactly 0 (:func:`_types_on`): its update would be the identity. This holds for the
  reward neurons through a frozen evaluation (reward ``none``) once their potentials are flushed.
* Potentials and currents below ``FLUSH_BELOW`` in magnitude are set to 0 every
  ``Params.flush_every`` steps and at the cycle end (never reaching subnormal numbers, on which
  every operation costs ~100 cycles); the VTs' n below ``TINY``.
* STICK (no leak): ``V <- V + h/tau_m g_e + gate g_f tau_f/tau_m (1 - e^{-h/tau_f})``,
  ``g_f <- g_f e^{-h/tau_f}``; then V/g_e/g_f/gate arrivals; ``V >= V_t`` -> spike, all reset to 0.
* stdp_dopamine_synapse, integrated lazily: with ``C = c e^{T/tau_c}`` (constant between the
  synapse's events) and per volume transmitter ``A(T) = int_0^T e^{-s/tau_c} (n(s) - b) ds``, the
  weight change over [t_e, t] is exactly ``C (A(t) - A(t_e))``, clipped to [Wmin, Wmax] at every
  event of the synapse (pre spike, post spike arriving after the dendritic delay, end of cycle).
  For b = 0 and n >= 0 the weight moves monotonically between events, so this equals NEST's
  piecewise-clipped result; for b != 0 every synapse is also flushed at each dopamine arrival and
  each volume-transmitter trigger, as NEST clips there. Within a cycle a plastic synapse's stored
  weight is taken relative to its VT's last flush (:func:`_integrate_flat`), so no per-synapse
  time of the last update is kept. A network whose traces are not kept (``CycleIn.traces``
  False: it is frozen and will never learn again) transmits its pre spikes only
  (:func:`_transmit`) and queues no post spike for its synapses: c, K_plus and K_minus stop
  moving, and since nothing reads them while the weights are frozen, every spike and weight is
  the same.
* Poisson sources: one per iaf neuron, emitting iid Poisson(lam) counts per step, by inversion
  of a 32-bit uniform (one splitmix64 hash serves two steps: high half even, low half odd). The
  counts below 4 come from branch-free compares of the hash's 32-bit half with floor(2^32 P(X <=
  0..3)), one SIMD loop per population of a block (of the two sensory populations, only the one
  each network drives is drawn); the rare larger counts (and lam > 30, a normal approximation) are drawn exactly by
  :func:`poisson_from_u`. ``draw_counts`` gives the NEST backend the very same counts.
* Random numbers: ``z = mix64(key + counter * GAMMA)`` (splitmix64) with a key per
  (seed, joint, index, stream); the sources use the global grid step // 2 as counter. Nothing
  depends on threads, blocks, lanes or scheduling.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

# One place for the numba flags (exactness first: no fastmath, NEST's rounding order matters).
NJIT_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
NJIT_PARALLEL_FLAGS = {**NJIT_FLAGS, "parallel": True}

# Decaying values below these are set to 0 (see the module docstring); a difference of 1e-200 mV
# or pA cannot move a spike.
TINY = 1e-300
FLUSH_BELOW = 1e-200

# Most networks per block (one SIMD lane each): 16 measured ~8 % faster per network than 8 and as
# fast as 32 (more SIMD iterations per step share the per-step work of a block).
MAX_LANES = 16

# iaf state rows S[row, k] and parameter columns nprm[type, col].
V, I_EX, I_IN, REFR = range(4)
P22, P21EX, P21IN, P11EX, P11IN, P20IE, THETA, V_RESET, NREF = range(9)
N_TYPES = 3  # sensory, action, reward (one parameter row each)
T_SENSORY, T_ACTION, T_REWARD = range(N_TYPES)
# Populations: [smaller, greater, up, down, reward_up, reward_down].
SMALLER, GREATER, UP, DOWN, REWARD_UP, REWARD_DOWN = range(6)
N_POPS = 6
# Per-step table columns tab[j, col] (T = T_j).
EXP_M_C, EXP_P_C, EXP_P_PLUS, EXP_P_MINUS, FAC, DEP, N_DECAY, N_GAIN = range(8)
# Synapse parameters syn_prm[col]: Wmin, Wmax, 1/tau_n, b tau_c (1 - e^{-h/tau_c}).
W_MIN, W_MAX, INV_TAU_N, B_INC = range(4)
# STICK parameters stick_prm[col]: h/tau_m, tau_f/tau_m (1 - e^{-h/tau_f}), e^{-h/tau_f}, V_t.
H_OVER_TAU_M, P_F, DECAY_F, V_T = range(4)

# STICK subtract block: neuron indices (anchors section 3.5).
IN1, IN2, SYNC1, SYNC2, INB1, INB2, OUT_PLUS, OUT_MINUS, ZERO = range(9)
N_STICK = 9
# STICK synapse channels.
CH_V, CH_GE, CH_GF, CH_GATE = range(4)

# RNG streams.
STREAM_POISSON = 1  # per neuron (populations drawn neuron by neuron)
STREAM_POISSON_BIG = 2  # per neuron, second uniform of the normal approximation
STREAM_WEIGHTS = 3
STREAM_EXPLORE = 4

# Sources: counts below N_THRESH come from branch-free threshold compares.
N_THRESH = 4

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0
_S32 = np.uint64(32)
_S0 = np.uint64(0)
_LO32 = np.uint64(0xFFFFFFFF)
_INV32 = 1.0 / 4294967296.0


class Params(NamedTuple):
    """What the spec fixes: sizes, propagators, wiring, per-step tables (read only)."""

    n_steps: int
    d_steps: int
    n_s: int
    n_a: int
    n_r: int
    lanes: int
    two_ch: bool  # separate I_ex / I_in (tau_syn_ex != tau_syn_in in some type)
    flush_every: int  # steps between flushes of tiny potentials/currents (and at the cycle end)
    type_lo: np.ndarray  # (3,) first neuron of each type
    type_hi: np.ndarray  # (3,) one past its last neuron
    nprm: np.ndarray  # (3, 9) columns P22 .. NREF
    pop_lo: np.ndarray  # (6,) first neuron of each population
    pop_n: np.ndarray  # (6,) its size
    pop_w: np.ndarray  # (6,) weight (pA) of each population's source
    w_wta: float
    stick_conn: np.ndarray  # (n_conn, 4) pre, post, delay_steps, channel
    stick_w: np.ndarray  # (n_conn,)
    stick_prm: np.ndarray  # (4,)
    syn_prm: np.ndarray  # (4,)
    tab: np.ndarray  # (n_steps, 8); row n_steps-1 also gives the end-of-cycle rescaling
    trig_steps: int  # volume-transmitter trigger interval in steps (flushes when flush_each)
    flush_each: bool  # b != 0: flush every synapse at each trigger and dopamine arrival
    neuron_of: np.ndarray  # (n_iaf * L,) k -> i
    lane_of: np.ndarray  # (n_iaf * L,) k -> lane


class State(NamedTuple):
    """Everything that evolves (B blocks of L lanes, Gp = B L networks)."""

    S: np.ndarray  # (B, 4, n_iaf L) rows V (rel. E_L), I_ex, I_in, refractory steps left
    ring: np.ndarray  # (B, d, 2, n_iaf L) inputs (pA) per arrival slot, ex / in
    sv: np.ndarray  # (Gp, 4, 9) STICK V, g_e, g_f, gate
    sring: np.ndarray  # (Gp, R, 4, 9) STICK inputs per slot and channel
    scount: np.ndarray  # (Gp, R) STICK inputs pending per slot (idle steps are skipped)
    kplus: np.ndarray  # (Gp, n_pre) K_plus, scaled by e^{T/tau_plus}
    kminus: np.ndarray  # (Gp, n_post) K_minus, scaled by e^{T/tau_minus}
    w: np.ndarray  # (Gp, n_post, n_pre) weights (pA), post-major
    ct: np.ndarray  # (Gp, n_post, n_pre) eligibility, scaled by e^{T/tau_c}
    hl: np.ndarray  # (Gp, n_post, n_pre) zeros (kept for the checkpoint layout; see _integrate_flat)
    pring: np.ndarray  # (Gp, d, n_post) action neurons that spiked per slot (arrive d later)
    pcount: np.ndarray  # (Gp, d) how many
    dring: np.ndarray  # (Gp, d, 2) reward spikes per slot and VT
    src_key: np.ndarray  # (B, n_iaf L) uint64 key of each neuron's Poisson source
    src_key_big: np.ndarray  # (B, n_iaf L) uint64 key of its second uniform (normal branch)
    n_vt: np.ndarray  # (Gp, 2) dopamine concentration n of each VT (at the cycle start)
    sign_latched: np.ndarray  # (Gp,) sensory population driven: -1 smaller, +1 greater


class CycleIn(NamedTuple):
    """The inputs of one cycle, per network."""

    cycles: np.ndarray  # (Gp,) int64 each network's own cycle (RNG counter base cycle * n_steps)
    block_on: np.ndarray  # (B,) bool: advance this block (False: its networks are left untouched)
    seeds: np.ndarray  # (Gp,) uint64 run seed of each network
    joints: np.ndarray  # (Gp,) joint index of each network
    plastic: np.ndarray  # (Gp,) bool: integrate the weights
    traces: np.ndarray  # (Gp,) bool: keep the eligibility traces (False only if never plastic again)
    lam: np.ndarray  # (Gp, 6) Poisson mean per neuron and step of each population's source
    in_steps: np.ndarray  # (Gp, 2, 2) arrival steps of the V_t kicks onto input1/input2 (-1: none)


class CycleOut(NamedTuple):
    """What one cycle returns, per network."""

    s_up: np.ndarray  # (Gp,) spikes of `up`
    s_down: np.ndarray  # (Gp,)
    sign: np.ndarray  # (Gp,) first output of the subtract block (+1, -1, 0)
    dopa: np.ndarray  # (Gp, 2) mean n of each VT over the cycle
    nspk: np.ndarray  # (Gp, n_iaf + 9) spikes of every neuron
    rec: np.ndarray  # (Gp, n_iaf, n_steps) int32 source counts when recording, else (Gp, 0, 0)
    rec_spk: np.ndarray  # (Gp, n_iaf + 9, n_steps) bool spike raster when recording


# ---------------------------------------------------------------------------------------- RNG
@njit(inline="always", **NJIT_FLAGS)
def mix64(z):
    """splitmix64 finaliser: a bijective 64-bit hash."""
    z = np.uint64(z)
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(**NJIT_FLAGS)
def stream_key(seed, joint, index, stream):
    """Key of one random stream: (seed, joint, index, stream) hashed into 64 bits."""
    k = mix64(np.uint64(seed) * _GAMMA + np.uint64(stream))
    k = mix64(k ^ (np.uint64(joint) * _M1))
    return mix64(k ^ (np.uint64(index) * _M2 + _GAMMA))


@njit(**NJIT_FLAGS)
def uniform(key, counter):
    """The counter-th uniform in [0, 1) of the stream ``key`` (53-bit resolution)."""
    z = mix64(np.uint64(key) + np.uint64(counter) * _GAMMA)
    return float(z >> _S11) * _INV53


@njit(inline="always", **NJIT_FLAGS)
def half_uniform(z, odd):
    """The low (odd step) or high (even step) 32 bits of the hash z as a uniform in [0, 1)."""
    # (a signed conversion: the half is < 2^32, and uint64 -> float is slow on x86)
    return float(np.int64(z & _LO32 if odd else z >> _S32)) * _INV32


@njit(**NJIT_FLAGS)
def poisson_from_u(u, key_big, counter, lam, p0):
    """Poisson(lam) count from the uniform u (``p0 = exp(-lam)``); inversion, normal if lam > 30."""
    if lam <= 0.0 or u <= p0:
        return 0
    if lam <= 30.0:
        k = 0
        p = p0
        s = p0
        while u > s and k < 400:
            k += 1
            p *= lam / k
            s += p
        return k
    # large lam (extreme inputs only): Box-Muller normal approximation, never negative
    u2 = uniform(key_big, counter)
    z = math.sqrt(-2.0 * math.log(1.0 - u)) * math.cos(2.0 * math.pi * u2)
    x = math.floor(lam + math.sqrt(lam) * z + 0.5)
    return int(x) if x > 0.0 else 0


@njit(**NJIT_FLAGS)
def poisson_count(key, key_big, counter, lam, p0):
    """Poisson(lam) count of grid step ``counter`` of the per-neuron stream ``key``: one hash
    serves two steps (its high 32 bits the even step, its low 32 bits the odd one)."""
    if lam <= 0.0:
        return 0
    z = mix64(np.uint64(key) + np.uint64(counter >> 1) * _GAMMA)
    u = half_uniform(z, (counter & 1) != 0)
    return poisson_from_u(u, key_big, counter, lam, p0)


@njit(**NJIT_FLAGS)
def uniform_block(seeds, n_joints, n_index, stream, counter, out):
    """``out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)``."""
    for b in range(seeds.shape[0]):
        for j in range(n_joints):
            for i in range(n_index):
                out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)


# ------------------------------------------------------------------------------------ sources
@njit(inline="always", **NJIT_FLAGS)
def threshold_u32(t):
    """A threshold t in [0, 1] as the 32-bit integer the hash halves are compared with: a half h
    has h 2^-32 > t exactly when h > floor(2^32 t) (capped at 2^32 - 1)."""
    return np.uint32(min(math.floor(t * 4294967296.0), 4294967295.0))


@njit(**NJIT_FLAGS)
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


@njit(inline="always", **NJIT_FLAGS)
def _count_times_w(h, t0, t1, t2, t3, wk):
    """count * wk for the 32-bit hash half h of a source with thresholds t0..t3: h > floor(2^32 t)
    exactly when the uniform h 2^-32 > t, and the selected weights sum to count * wk exactly
    (w + w + w = 3 w). Scalars only: an array passed to an inlined function costs a
    reference-count atomic per call."""
    return ((wk if h > t0 else 0.0) + (wk if h > t1 else 0.0)
            + (wk if h > t2 else 0.0) + (wk if h > t3 else 0.0))


@njit(**NJIT_FLAGS)
def _source_hash(zc, key, lo, hi, gs):
    """Phase 9, first half: the hash of every source k in [lo, hi) for the pair of steps that
    contains ``gs`` (one 64-bit hash serves two steps, its high half the even one).

    ``key`` holds each source's stream key advanced to its network's cycle start and ``gs`` the
    step relative to it (see :func:`_block_cycle`). Each phase-9 function is one loop with no
    branch around it: a branch around a loop in a function that takes arrays keeps numba's
    reference-count pruning from removing the atomic increments on its arrays at every call.
    """
    c2 = np.uint64(gs >> 1) * _GAMMA
    for k in range(np.uint64(lo), np.uint64(hi)):
        zc[k] = mix64(key[k] + c2)


@njit(**NJIT_FLAGS)
def _source_pop(zc, thr, wk, ring, slot, ch, lo, hi, shift):
    """Phase 9 for the sources of one population in a block (k in [lo, hi)), one SIMD loop.

    ``shift`` (32 on even steps, 0 on odd ones) selects the hash half of the step. Counts below
    N_THRESH come from the thresholds; returns whether some source needs its exact count
    (>= N_THRESH, rare), which :func:`_source_fix` then adds.
    """
    # the compares stay in integers (x86 has no SIMD int64 -> float), the thresholds are uint32
    # and the population's weight one scalar: the loop streams 40 bytes per source and step, not 64
    n_big = 0
    for k in range(np.uint64(lo), np.uint64(hi)):
        h = np.uint32((zc[k] >> shift) & _LO32)
        ring[slot, ch, k] += _count_times_w(h, thr[0, k], thr[1, k], thr[2, k], thr[3, k], wk)
        n_big += h > thr[3, k]
    return n_big > 0


@njit(**NJIT_FLAGS)
def _source_pop_split(zc, thr, wk, ring, slot, ch, ma, mb, off, n, shift):
    """:func:`_source_pop` for the driven sensory neurons only: entry k (< n) is neuron i of the
    population a network drives, whose counts go to ``ring[slot, ch, k]`` (``ma[k] = 1``,
    smaller) or to ``ring[slot, ch, k + off]`` (``mb[k] = 1``, greater); the undriven population
    is not drawn."""
    n_big = 0
    for k in range(np.uint64(n)):
        h = np.uint32((zc[k] >> shift) & _LO32)
        cw = _count_times_w(h, thr[0, k], thr[1, k], thr[2, k], thr[3, k], wk)
        ring[slot, ch, k] += cw * ma[k]
        ring[slot, ch, k + np.uint64(off)] += cw * mb[k]
        n_big += h > thr[3, k]
    return n_big > 0


@njit(**NJIT_FLAGS)
def _source_fix_split(zc, key_big, thr_f, wk, lam_k, ring, slot, ch, ma, mb, off, n, gs, step0_k, j):
    """:func:`_source_fix` for :func:`_source_pop_split`'s sources."""
    odd = (gs & 1) != 0
    for k in range(n):
        u = half_uniform(zc[k], odd)
        if u > thr_f[N_THRESH - 1, k]:
            la = lam_k[k]
            c = poisson_from_u(u, key_big[k], step0_k[k] + j, la, math.exp(-la))
            x = (c - N_THRESH) * wk
            ring[slot, ch, k] += x * ma[k]
            ring[slot, ch, k + off] += x * mb[k]


@njit(**NJIT_FLAGS)
def _source_fix(zc, key_big, thr_f, w_k, lam_k, ring, slot, ch, lo, hi, gs, step0_k, j):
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


@njit(**NJIT_FLAGS)
def _source_record(zc, key, key_big, lam_k, w_k, ring, slot, ch, rec, lo, hi, gs, j, hash_now, g_lo,
                   lane_of, neuron_of, step0_k):
    """:func:`_source_pop` with every count drawn exactly and recorded (tests, NEST parity)."""
    if hash_now:
        c2 = np.uint64(gs >> 1) * _GAMMA
        for k in range(lo, hi):
            zc[k] = mix64(key[k] + c2)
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


@njit(**NJIT_FLAGS)
def source_keys(seeds, joints, n_networks, L, n_iaf, key, key_big):
    """key[b, i L + lane] = stream_key(seed, joint, i, STREAM_POISSON) of network b L + lane
    (and key_big with STREAM_POISSON_BIG); padding lanes keep 0."""
    for g in range(n_networks):
        b = g // L
        lane = g - b * L
        for i in range(n_iaf):
            key[b, i * L + lane] = stream_key(seeds[g], joints[g], i, STREAM_POISSON)
            key_big[b, i * L + lane] = stream_key(seeds[g], joints[g], i, STREAM_POISSON_BIG)


@njit(**NJIT_FLAGS)
def draw_counts(seeds, joints, cycle, n_steps, lam, pop_lo, pop_n, out):
    """Source counts out[g, i, j] exactly as the engine draws them (for the NEST backend).

    Kept in this module: numba's cache does not track functions inlined from other modules.
    """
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


# ------------------------------------------------------------------------------------ neurons
@njit(**NJIT_FLAGS)
def iaf_step(S, ring, slot, spk, lo, hi, p22, p21, p11, p20ie, theta, v_reset, nref):
    """One grid step of iaf_psc_exp for k in [lo, hi), one summed current (NEST's order).

    Unsigned indices: numba's negative-index wraparound would keep LLVM from vectorising.
    """
    for k in range(np.uint64(lo), np.uint64(hi)):
        r = S[REFR, k]
        v = S[V, k]
        cur = S[I_EX, k]
        vn = v * p22 + cur * p21 + p20ie
        v = vn if r == 0.0 else v
        r = r - 1.0 if r > 0.0 else 0.0
        S[I_EX, k] = cur * p11 + ring[slot, 0, k]
        ring[slot, 0, k] = 0.0
        f = v >= theta
        S[V, k] = v_reset if f else v
        S[REFR, k] = nref if f else r
        spk[k] = f


@njit(**NJIT_FLAGS)
def iaf_step_2ch(S, ring, slot, spk, lo, hi, p22, p21ex, p21in, p11ex, p11in, p20ie, theta,
                 v_reset, nref):
    """:func:`iaf_step` with separate excitatory and inhibitory currents (tau_syn_ex != _in)."""
    for k in range(np.uint64(lo), np.uint64(hi)):
        r = S[REFR, k]
        v = S[V, k]
        ie = S[I_EX, k]
        ii = S[I_IN, k]
        vn = v * p22 + ie * p21ex + ii * p21in + p20ie
        v = vn if r == 0.0 else v
        r = r - 1.0 if r > 0.0 else 0.0
        S[I_EX, k] = ie * p11ex + ring[slot, 0, k]
        S[I_IN, k] = ii * p11in + ring[slot, 1, k]
        ring[slot, 0, k] = 0.0
        ring[slot, 1, k] = 0.0
        f = v >= theta
        S[V, k] = v_reset if f else v
        S[REFR, k] = nref if f else r
        spk[k] = f


@njit(**NJIT_FLAGS)
def _types_on(nprm, type_lo, type_hi, L, S, ring, pop_on, pop_lo):
    """Which neuron types must be updated this cycle. The sensory and reward neurons' only input
    is their own Poisson sources, so a type whose sources are all off for the block (rate 0 in
    every lane) and whose state and pending inputs are all exactly 0, with no constant current
    and a positive threshold, stays exactly at rest for the whole cycle: skipping its update
    changes no bit. The action neurons receive synapses and are always updated."""
    on = np.ones(N_TYPES, dtype=np.bool_)
    for t in (T_SENSORY, T_REWARD):
        if nprm[t, P20IE] != 0.0 or not nprm[t, THETA] > 0.0:
            continue
        quiet = True
        for pop in range(N_POPS):
            if pop_on[pop] and type_lo[t] <= pop_lo[pop] < type_hi[t]:
                quiet = False
        lo = np.uint64(type_lo[t] * L)
        hi = np.uint64(type_hi[t] * L)
        for row in range(S.shape[0]):
            for k in range(lo, hi):
                if S[row, k] != 0.0:
                    quiet = False
        for a in range(ring.shape[0]):
            for c in range(ring.shape[1]):
                for k in range(lo, hi):
                    if ring[a, c, k] != 0.0:
                        quiet = False
        on[t] = not quiet
    return on


@njit(**NJIT_FLAGS)
def _flush_tiny(S, two_ch):
    """Set |V|, |I| < FLUSH_BELOW to 0 (see the module docstring)."""
    rows = 3 if two_ch else 2
    for row in range(rows):
        for k in range(np.uint64(S.shape[1])):
            x = S[row, k]
            S[row, k] = x if abs(x) >= FLUSH_BELOW else 0.0


def _byte_mask_tables() -> tuple[np.ndarray, np.ndarray]:
    """For every 8-bit mask m: the positions of its set bits, ascending (padded with 0), and
    their count."""
    pos = np.zeros((256, 8), dtype=np.int64)
    cnt = np.zeros(256, dtype=np.int64)
    for m in range(256):
        bits = [b for b in range(8) if m >> b & 1]
        pos[m, : len(bits)] = bits
        cnt[m] = len(bits)
    return pos, cnt


_BIT_POS, _BIT_CNT = _byte_mask_tables()
# multiplying a word of eight 0/1 bytes by this moves byte i to bit 56 + i (no two partial
# products meet, so nothing carries): ``(x * _GATHER) >> 56`` is the 8-bit mask of the bytes
_GATHER = np.uint64(0x0102040810204080)
_S56 = np.uint64(56)


@njit(**NJIT_FLAGS)
def _collect_spikes(spk_w, w_lo, w_hi, nz, fired):
    """Phase 2: the flat indices k that spiked, ascending (``spk_w``: the spike flags viewed as
    uint64 words; only words [w_lo, w_hi) can hold a spike: the flags of the neuron types not
    updated stay False). About one neuron per network and step spikes, at places no branch
    predictor can guess, so nothing here branches on a flag: the nonzero words are listed first
    (``nz``), then each one's 0/1 bytes become an 8-bit mask whose set positions come from a
    table, eight entries written at once and the count advanced by the mask's popcount."""
    n_nz = 0
    for wd in range(w_lo, w_hi):
        nz[n_nz] = wd
        n_nz += spk_w[wd] != 0
    n = 0
    for a in range(n_nz):
        wd = nz[a]
        m = (spk_w[wd] * _GATHER) >> _S56
        base = wd * 8
        for b in range(8):
            fired[n + b] = base + _BIT_POS[m, b]
        n += _BIT_CNT[m]
    return n


# -------------------------------------------------------------------------------------- STICK
@njit(**NJIT_FLAGS)
def stick_update(v, ge, gf, gate, in_v, in_ge, in_gf, in_gate, h_over_tau_m, p_f, decay_f, v_t):
    """One grid step of a STICK neuron; returns (v, ge, gf, gate, spiked)."""
    v = v + h_over_tau_m * ge + gate * gf * p_f
    gf = gf * decay_f
    v += in_v
    ge += in_ge
    gf += in_gf
    gate += in_gate
    if gate < 0.0:
        gate = 0.0
    elif gate > 1.0:
        gate = 1.0
    if v >= v_t:
        return 0.0, 0.0, 0.0, 0.0, True
    return v, ge, gf, gate, False


@njit(**NJIT_FLAGS)
def _stick_step(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w, conductances, g, j,
                sslot, sspk, nspk, n_iaf, do_rec, rec_spk):
    """Phase 3 for network g: the subtract block (skipped while nothing is pending and
    g_e = g_f = 0, which always holds without g_e/g_f synapses: ``conductances`` False); returns
    the sign of its first output spike in this step (or 0)."""
    r_stick = sring.shape[1]
    for k in range(2):
        if in_steps[g, k, 0] == j or in_steps[g, k, 1] == j:
            sring[g, sslot, CH_V, k] += stick_prm[V_T]
            scount[g, sslot] += 1
    idle = scount[g, sslot] == 0
    if idle and conductances:
        for k in range(N_STICK):
            if sv[g, 1, k] != 0.0 or sv[g, 2, k] != 0.0:
                idle = False
                break
    if idle:
        return 0
    scount[g, sslot] = 0
    any_s = False
    for k in range(N_STICK):
        vv, ge, gf, gt, fired = stick_update(
            sv[g, 0, k], sv[g, 1, k], sv[g, 2, k], sv[g, 3, k], sring[g, sslot, CH_V, k],
            sring[g, sslot, CH_GE, k], sring[g, sslot, CH_GF, k], sring[g, sslot, CH_GATE, k],
            stick_prm[H_OVER_TAU_M], stick_prm[P_F], stick_prm[DECAY_F], stick_prm[V_T],
        )
        sv[g, 0, k] = vv
        sv[g, 1, k] = ge
        sv[g, 2, k] = gf
        sv[g, 3, k] = gt
        for c in range(4):
            sring[g, sslot, c, k] = 0.0
        sspk[k] = fired
        if fired:
            any_s = True
            nspk[g, n_iaf + k] += 1
            if do_rec:
                rec_spk[g, n_iaf + k, j] = True
    if not any_s:
        return 0
    for e in range(stick_conn.shape[0]):
        if sspk[stick_conn[e, 0]]:
            ts = sslot + stick_conn[e, 2]
            if ts >= r_stick:
                ts -= r_stick
            sring[g, ts, stick_conn[e, 3], stick_conn[e, 1]] += stick_w[e]
            scount[g, ts] += 1
    if sspk[OUT_PLUS]:
        return 1
    if sspk[OUT_MINUS]:
        return -1
    return 0


# ------------------------------------------------------------------------------- plasticity
@njit(**NJIT_FLAGS)
def _integrate_flat(w, ct, k0, n, d_a, w_min, w_max):
    """Flat synapses k0..k0+n-1 up to now: w += C (A - A_f), clipped (``d_a = A - A_f``).

    Within a cycle a plastic synapse's stored w is its weight at the VT's last flush (A_f):
    its weight at a time with A is w + C (A - A_f). A synapse updated at a spike (A_s) stores
    w_s - C (A_s - A_f), which makes the same formula hold for it, so no per-synapse time of the
    last update is kept and a flush reads two arrays, not three. Branch-free, unsigned indices
    (SIMD; no slices, whose reference counting costs atomics); min/max equal the two-sided clip
    exactly (w_min <= w_max, values finite).
    """
    lo = np.uint64(k0)
    for k in range(np.uint64(n)):
        i = lo + k
        x = w[i] + ct[i] * d_a
        w[i] = min(max(x, w_min), w_max)


@njit(**NJIT_FLAGS)
def _vt_step(tab, b_inc, inv_tau_n, dring, g_lo, L, j, slot, a_vt, nt, dsum, got):
    """Phase 4 for the block's networks g_lo + lane: A(T_j) of both VTs, then the dopamine
    arriving at T_j (``got[v, lane]``: whether some arrived at VT v). Per-lane scalars are stored
    (VT, lane), one loop over the lanes per VT."""
    ec_prev = tab[j - 1, EXP_M_C] if j > 0 else 1.0
    b_term = b_inc * ec_prev
    gain = tab[j, N_GAIN]
    decay = tab[j, N_DECAY]
    e_m = tab[j, EXP_M_C]
    e_p = tab[j, EXP_P_C]
    for v in range(2):
        for lane in range(L):
            n = nt[v, lane]
            a_vt[v, lane] += n * gain - b_term
            n = n * decay if n >= TINY else 0.0
            c = dring[g_lo + lane, slot, v]
            arrived = c > 0.0
            if arrived:
                n += c * inv_tau_n * e_m
                dring[g_lo + lane, slot, v] = 0.0
            got[v, lane] = arrived
            nt[v, lane] = n
            dsum[v, lane] += n * e_p


@njit(**NJIT_FLAGS)
def _post_arrivals(wf, ctf, kplus, pring, pcount, g, slot, n_pre, n_a, d0, d1, fac, learn,
                   w_min, w_max):
    """Phase 5 for network g: post spikes emitted d earlier reach their synapses: integrate each
    row to T_j, then facilitation c += A_plus K_plus(T_j), in one SIMD pass per row
    (``d0, d1``: A(T_j) - A_f of each VT, see :func:`_integrate_flat`).
    ``wf, ctf``: flat (Gp n_syn)."""
    base = g * 2 * n_a * n_pre
    for m in range(pcount[g, slot]):
        q = pring[g, slot, m]
        q0 = np.uint64(base + q * n_pre)
        if learn:
            d_a = d0 if q < n_a else d1
            for p in range(np.uint64(n_pre)):
                i = q0 + p
                c = ctf[i]
                x = min(max(wf[i] + c * d_a, w_min), w_max)
                c_new = c + fac * kplus[g, p]
                ctf[i] = c_new
                wf[i] = x - c_new * d_a
        else:
            for p in range(np.uint64(n_pre)):
                ctf[q0 + p] += fac * kplus[g, p]


@njit(**NJIT_FLAGS)
def _pre_spike(w, ct, kminus, ring, slot, g, p, lane, L, up0, n_a, d0, d1, dep, learn,
               w_min, w_max, two_ch):
    """Phase 6 for one pre spike of neuron p in network g: integrate its column, depression
    c -= A_minus K_minus, then transmission with the weight after it (NEST's ``send()`` order;
    ``d0, d1``: A(T_j) - A_f of each VT, see :func:`_integrate_flat`)."""
    for q in range(2 * n_a):
        if learn:
            d_a = d0 if q < n_a else d1
            ww = w[g, q, p] + ct[g, q, p] * d_a
            if ww < w_min:
                ww = w_min
            elif ww > w_max:
                ww = w_max
            c_new = ct[g, q, p] - dep * kminus[g, q]
            ct[g, q, p] = c_new
            w[g, q, p] = ww - c_new * d_a
        else:
            ct[g, q, p] -= dep * kminus[g, q]
            ww = w[g, q, p]
        k = (up0 + q) * L + lane
        if ww >= 0.0 or not two_ch:
            ring[slot, 0, k] += ww
        else:
            ring[slot, 1, k] += ww


@njit(**NJIT_FLAGS)
def _transmit(w, ring, slot, g, p, lane, L, up0, n_post, two_ch):
    """Phase 6 for one pre spike of neuron p in network g whose traces are not kept (frozen for
    good): transmission only. Its weights cannot change (it is not plastic), and c and K_minus
    are read by nothing, so the spikes and weights are those of :func:`_pre_spike`."""
    for q in range(n_post):
        ww = w[g, q, p]
        ch = 1 if (ww < 0.0 and two_ch) else 0
        ring[slot, ch, (up0 + q) * L + lane] += ww


# -------------------------------------------------------------------------------- block cycle
@njit(**NJIT_FLAGS)
def _block_cycle(blk, P, St, In, Out):
    """Advance the L networks of block ``blk`` by one cycle of ``n_steps`` grid steps.

    Every array is taken out of the NamedTuples once here: taking one out inside the step loop
    costs reference-count atomics at every step.

    Each network keeps its own cycle (a run that waits is not stepped), so its grid steps are
    ``cycles[g] n_steps + j``. The block's networks must agree on that base modulo 2 and modulo
    ``d_steps`` (always true when ``n_steps`` is even and a multiple of ``d_steps``, which the
    caller checks): the synaptic ring slot and the parity of the source hash are shared by the
    block, everything else (source streams, the subtract block's ring) is per network.
    """
    L = P.lanes
    n_s, n_a, n_r = P.n_s, P.n_a, P.n_r
    n_pre = 2 * n_s
    n_post = 2 * n_a
    up0 = n_pre
    rw0 = n_pre + n_post
    n_iaf = rw0 + 2 * n_r
    n_k = n_iaf * L
    d = P.d_steps
    n_steps = P.n_steps
    two_ch = P.two_ch
    tab = P.tab
    nprm, type_lo, type_hi = P.nprm, P.type_lo, P.type_hi
    pop_lo, pop_n, pop_w = P.pop_lo, P.pop_n, P.pop_w
    neuron_of, lane_of = P.neuron_of, P.lane_of
    stick_prm, stick_conn, stick_w = P.stick_prm, P.stick_conn, P.stick_w
    conductances = False  # any g_e or g_f synapse in the block's wiring
    for e in range(stick_conn.shape[0]):
        if stick_conn[e, 3] == CH_GE or stick_conn[e, 3] == CH_GF:
            conductances = True
    w_min = P.syn_prm[W_MIN]
    w_max = P.syn_prm[W_MAX]
    inv_tau_n = P.syn_prm[INV_TAU_N]
    b_inc = P.syn_prm[B_INC]
    flush_each, trig_steps, flush_every = P.flush_each, P.trig_steps, P.flush_every
    x_wta = P.w_wta
    S = St.S[blk]
    ring = St.ring[blk]
    sv, sring, scount = St.sv, St.sring, St.scount
    kplus, kminus = St.kplus, St.kminus
    w, ct = St.w, St.ct
    pring, pcount, dring = St.pring, St.pcount, St.dring
    lam, in_steps = In.lam, In.in_steps
    nspk, rec, rec_spk = Out.nspk, Out.rec, Out.rec_spk
    r_stick = sring.shape[1]
    do_rec = rec.shape[1] > 0
    g_lo = blk * L
    n_syn = n_post * n_pre
    n_vt_syn = n_a * n_pre
    # flat views of every network's synapses, made once
    wf = w.reshape(w.size)
    ctf = ct.reshape(ct.size)

    # per-lane scalars of the cycle
    a_vt = np.zeros((2, L))  # (VT, lane)
    a_f = np.zeros((2, L))  # each VT's A at its last flush (b != 0), see _integrate_flat
    nt = np.empty((2, L))
    dsum = np.zeros((2, L))
    got = np.zeros((2, L), dtype=np.bool_)
    cnt = np.zeros((L, 2), dtype=np.int64)  # spikes of up, down in the cycle
    step_cnt = np.zeros((L, 2), dtype=np.int64)  # ... in this step
    wta_list = np.empty(2 * L, dtype=np.int64)  # 2 lane + side of the nonzero step_cnt
    arr_lanes = np.empty(L, dtype=np.int64)  # lanes with post spikes arriving in this step
    first_sign = np.zeros(L, dtype=np.int64)
    learn = np.empty(L, dtype=np.bool_)
    keep = np.empty(L, dtype=np.bool_)  # keep the traces: c, K_plus, K_minus (always when learning)
    for lane in range(L):
        g = g_lo + lane
        nt[0, lane] = St.n_vt[g, 0]
        nt[1, lane] = St.n_vt[g, 1]
        learn[lane] = In.plastic[g]
        keep[lane] = In.traces[g] or In.plastic[g]
        for i in range(n_iaf + N_STICK):
            nspk[g, i] = 0

    # grid step of each lane's cycle start, the subtract ring's slot per lane, and each source's
    # stream key advanced to its cycle start: hash(key + (step >> 1) _GAMMA) with
    # step >> 1 = (step0 >> 1) + ((j + (step0 & 1)) >> 1)
    step0 = np.empty(L, dtype=np.int64)
    sslot_l = np.empty(L, dtype=np.int64)
    for lane in range(L):
        step0[lane] = In.cycles[g_lo + lane] * n_steps
        sslot_l[lane] = step0[lane] % r_stick
    par0 = step0[0] & 1
    key_k, key_big_k = np.empty(n_k, dtype=np.uint64), St.src_key_big[blk]
    step0_k = np.empty(n_k, dtype=np.int64)
    key_blk = St.src_key[blk]
    for k in range(n_k):
        s0 = step0[lane_of[k]]
        step0_k[k] = s0
        key_k[k] = key_blk[k] + np.uint64(s0 >> 1) * _GAMMA
    # sources of the cycle: per flat index k its weight, mean and thresholds (lanes whose
    # population is off this cycle get thresholds above every uniform)
    zc = np.empty(n_k, dtype=np.uint64)
    thr_f = np.empty((N_THRESH, n_k))
    thr = np.empty((N_THRESH, n_k), dtype=np.uint32)  # the same, as 32-bit hash halves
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
        pop_ch[pop] = 0 if (pop_w[pop] >= 0.0 or not two_ch) else 1
    # each network drives at most one sensory population (its latched sign): draw only that one's
    # sources, entry i L + lane standing for neuron i of the driven population
    n_sk = n_s * L
    split = not do_rec and pop_lo[0] == 0 and pop_w[0] == pop_w[1] and pop_n[0] == pop_n[1]
    for lane in range(L):
        if lam[g_lo + lane, 0] > 0.0 and lam[g_lo + lane, 1] > 0.0:
            split = False
    zcv = np.empty(n_sk if split else 0, dtype=np.uint64)
    keyv = np.empty(n_sk if split else 0, dtype=np.uint64)
    keybv = np.empty(n_sk if split else 0, dtype=np.uint64)
    thrv = np.empty((N_THRESH, n_sk if split else 0), dtype=np.uint32)
    thrfv = np.empty((N_THRESH, n_sk if split else 0))
    lamv = np.empty(n_sk if split else 0)
    ma = np.empty(n_sk if split else 0)
    mb = np.empty(n_sk if split else 0)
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
    type_on = _types_on(nprm, type_lo, type_hi, L, S, ring, pop_on_all, pop_lo)

    n_words = (n_k + 7) // 8
    spk = np.zeros(8 * n_words, dtype=np.bool_)  # padding flags stay False
    spk_w = spk.view(np.uint64)
    k_lo = n_k  # the flat indices of the neuron types updated in this cycle
    k_hi = 0
    for t in range(N_TYPES):
        if type_on[t]:
            k_lo = min(k_lo, type_lo[t] * L)
            k_hi = max(k_hi, type_hi[t] * L)
    w_lo = k_lo // 8
    w_hi = (k_hi + 7) // 8 if k_hi > k_lo else w_lo
    fired = np.empty(8 * n_words + 8, dtype=np.int64)  # (+8: a word's eight entries at once)
    nz = np.empty(n_words + 1, dtype=np.int64)  # the nonzero spike words of a step
    sspk = np.zeros(N_STICK, dtype=np.bool_)
    tcount = 0
    fcount = 0
    slot = 0
    for j in range(n_steps):
        gs = j + par0  # the step relative to the (advanced) source keys
        # ring slots kept incrementally (a 64-bit division per step costs ~40-90 cycles)
        if j == 0:
            slot = step0[0] % d
        else:
            slot += 1
            if slot == d:
                slot = 0
            for lane in range(L):
                sslot_l[lane] += 1
                if sslot_l[lane] == r_stick:
                    sslot_l[lane] = 0
        # ---- 1. neurons
        # one flat SIMD loop per neuron type (a type whose ``type_on`` is False is at rest with no
        # input: its update is the identity, skipped)
        for t in range(N_TYPES):
            if not type_on[t]:
                continue
            lo = type_lo[t] * L
            hi = type_hi[t] * L
            if two_ch:
                iaf_step_2ch(S, ring, slot, spk, lo, hi, nprm[t, P22], nprm[t, P21EX],
                             nprm[t, P21IN], nprm[t, P11EX], nprm[t, P11IN], nprm[t, P20IE],
                             nprm[t, THETA], nprm[t, V_RESET], nprm[t, NREF])
            else:
                iaf_step(S, ring, slot, spk, lo, hi, nprm[t, P22], nprm[t, P21EX], nprm[t, P11EX],
                         nprm[t, P20IE], nprm[t, THETA], nprm[t, V_RESET], nprm[t, NREF])
        fcount += 1
        if fcount == flush_every:
            fcount = 0
            _flush_tiny(S, two_ch)
        # ---- 2. spikes of the step (ascending k = i L + lane: per lane, ascending neuron)
        n_fired = _collect_spikes(spk_w, w_lo, w_hi, nz, fired)
        trig = False
        if flush_each:
            # (a counter, not (j + 1) % trig_steps: a 64-bit division costs ~40-90 cycles)
            tcount += 1
            trig = tcount == trig_steps
            if trig:
                tcount = 0
        # ---- 4. volume transmitters, every lane (before phase 3: they do not interact)
        _vt_step(tab, b_inc, inv_tau_n, dring, g_lo, L, j, slot, a_vt, nt, dsum, got)
        n_arr = 0
        for lane in range(L):
            g = g_lo + lane
            # ---- 3. STICK subtract block
            # (the test for pending input stays here: a call that can allocate costs ~80 cycles
            # even when it returns at once)
            sslot = sslot_l[lane]
            if (conductances or scount[g, sslot] != 0 or in_steps[g, 0, 0] == j
                    or in_steps[g, 0, 1] == j or in_steps[g, 1, 0] == j or in_steps[g, 1, 1] == j):
                sg = _stick_step(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w,
                                 conductances, g, j, sslot, sspk, nspk, n_iaf, do_rec, rec_spk)
                if sg != 0 and first_sign[lane] == 0:
                    first_sign[lane] = sg
            # ---- 4b. b != 0: NEST clips every synapse at each trigger and dopamine arrival
            if flush_each and learn[lane]:
                base = g * n_syn
                if trig or got[0, lane]:
                    _integrate_flat(wf, ctf, base, n_vt_syn, a_vt[0, lane] - a_f[0, lane], w_min,
                                    w_max)
                    a_f[0, lane] = a_vt[0, lane]
                if trig or got[1, lane]:
                    _integrate_flat(wf, ctf, base + n_vt_syn, n_vt_syn,
                                    a_vt[1, lane] - a_f[1, lane], w_min, w_max)
                    a_f[1, lane] = a_vt[1, lane]
            # ---- 5. post spikes arriving at the synapses (emitted d earlier)
            if pcount[g, slot] > 0:
                arr_lanes[n_arr] = lane
                n_arr += 1
                _post_arrivals(wf, ctf, kplus, pring, pcount, g, slot, n_pre, n_a,
                               a_vt[0, lane] - a_f[0, lane], a_vt[1, lane] - a_f[1, lane],
                               tab[j, FAC], learn[lane], w_min, w_max)
        # ---- 6. pre spikes at T_j; action and reward spike counts
        n_wta = 0
        for m in range(n_fired):
            k = fired[m]
            i = neuron_of[k]
            lane = lane_of[k]
            g = g_lo + lane
            nspk[g, i] += 1
            if do_rec:
                rec_spk[g, i, j] = True
            if i < n_pre:
                if keep[lane]:
                    _pre_spike(w, ct, kminus, ring, slot, g, i, lane, L, up0, n_a,
                               a_vt[0, lane] - a_f[0, lane], a_vt[1, lane] - a_f[1, lane],
                               tab[j, DEP], learn[lane], w_min, w_max, two_ch)
                else:
                    _transmit(w, ring, slot, g, i, lane, L, up0, n_post, two_ch)
            elif i < rw0:
                side = 0 if i < up0 + n_a else 1
                if step_cnt[lane, side] == 0:
                    wta_list[n_wta] = 2 * lane + side
                    n_wta += 1
                step_cnt[lane, side] += 1
            elif i < rw0 + n_r:
                dring[g, slot, 0] += 1.0
            else:
                dring[g, slot, 1] += 1.0
        # ---- 7. traces after use: K_minus for the post arrivals, K_plus for the pre spikes; the
        # new post spikes take the arrivals' slot (they arrive d later); none where the traces
        # are not kept (then no post spike is queued for phase 5 either)
        for a in range(n_arr):
            g = g_lo + arr_lanes[a]
            for m in range(pcount[g, slot]):
                kminus[g, pring[g, slot, m]] += tab[j, EXP_P_MINUS]
            pcount[g, slot] = 0
        for m in range(n_fired):
            k = fired[m]
            i = neuron_of[k]
            lane = lane_of[k]
            g = g_lo + lane
            if not keep[lane]:
                continue
            if i < n_pre:
                kplus[g, i] += tab[j, EXP_P_PLUS]
            elif i < rw0:
                pring[g, slot, pcount[g, slot]] = i - up0
                pcount[g, slot] += 1
        # ---- 8. winner-take-all: each action spike inhibits the other population (d later)
        ch_wta = 0 if (x_wta >= 0.0 or not two_ch) else 1
        for a in range(n_wta):  # the (lane, side) pairs that spiked in this step
            lane = wta_list[a] >> 1
            side = wta_list[a] & 1
            c = step_cnt[lane, side]
            cnt[lane, side] += c
            step_cnt[lane, side] = 0
            x = c * x_wta
            lo = (up0 + n_a if side == 0 else up0) * L + lane
            for q in range(n_a):
                ring[slot, ch_wta, lo + q * L] += x
        # ---- 9. Poisson sources emitted this step (arrive d later)
        hash_now = (gs & 1) == 0 or j == 0
        shift = _S32 if (gs & 1) == 0 else _S0
        if split_on:
            ch = pop_ch[0]
            if hash_now:
                _source_hash(zcv, keyv, 0, n_sk, gs)
            if _source_pop_split(zcv, thrv, pop_w[0], ring, slot, ch, ma, mb, split_off, n_sk,
                                 shift):
                _source_fix_split(zcv, keybv, thrfv, pop_w[0], lamv, ring, slot, ch, ma, mb,
                                  split_off, n_sk, gs, step0_k, j)
        for pop in range(N_POPS):
            if not pop_on[pop]:
                continue
            lo = pop_lo[pop] * L
            hi = (pop_lo[pop] + pop_n[pop]) * L
            ch = pop_ch[pop]
            if do_rec:
                _source_record(zc, key_k, key_big_k, lam_k, w_k, ring, slot, ch, rec, lo, hi, gs, j,
                               hash_now, g_lo, lane_of, neuron_of, step0_k)
                continue
            if hash_now:
                _source_hash(zc, key_k, lo, hi, gs)
            if _source_pop(zc, thr, pop_w[pop], ring, slot, ch, lo, hi, shift):
                _source_fix(zc, key_big_k, thr_f, w_k, lam_k, ring, slot, ch, lo, hi, gs, step0_k,
                            j)

    # ---- end of cycle: flush every synapse, move the reference time to the next cycle
    _flush_tiny(S, two_ch)
    last = n_steps - 1
    ec_end = tab[last, EXP_M_C]
    for lane in range(L):
        g = g_lo + lane
        base = g * n_syn
        if learn[lane]:
            _integrate_flat(wf, ctf, base, n_vt_syn, a_vt[0, lane] - a_f[0, lane], w_min, w_max)
            _integrate_flat(wf, ctf, base + n_vt_syn, n_vt_syn, a_vt[1, lane] - a_f[1, lane],
                            w_min, w_max)
        if keep[lane]:
            for x in range(base, base + n_syn):
                ctf[x] *= ec_end
            for q in range(n_post):
                kminus[g, q] /= tab[last, EXP_P_MINUS]
            for p in range(n_pre):
                kplus[g, p] /= tab[last, EXP_P_PLUS]
        St.n_vt[g, 0] = nt[0, lane] * tab[last, EXP_P_C]
        St.n_vt[g, 1] = nt[1, lane] * tab[last, EXP_P_C]
        Out.s_up[g] = cnt[lane, 0]
        Out.s_down[g] = cnt[lane, 1]
        Out.sign[g] = first_sign[lane]
        if first_sign[lane] != 0:
            St.sign_latched[g] = first_sign[lane]
        Out.dopa[g, 0] = dsum[0, lane] / n_steps
        Out.dopa[g, 1] = dsum[1, lane] / n_steps


@njit(**NJIT_PARALLEL_FLAGS)
def run_cycle(P, St, In, Out):
    """Every block's cycle, blocks spread over the numba threads (``prange``)."""
    for blk in prange(St.S.shape[0]):
        if In.block_on[blk]:
            _block_cycle(blk, P, St, In, Out)


@njit(**NJIT_FLAGS)
def run_cycle_serial(P, St, In, Out):
    """:func:`run_cycle` on the calling thread (few blocks: no wait for other threads)."""
    for blk in range(St.S.shape[0]):
        if In.block_on[blk]:
            _block_cycle(blk, P, St, In, Out)
