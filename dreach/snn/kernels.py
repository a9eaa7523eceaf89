"""Numba kernels of the engine: iaf_psc_exp, STICK, lazy dopamine-STDP and the counter-based RNG.

Every function here is ``@njit`` over flat contiguous arrays; no I/O, no Python objects. The state
of all networks is indexed by ``g = batch * n_joints + joint``; one call of :func:`run_cycle`
advances every network by one control cycle of ``n_steps`` grid steps (``prange`` over ``g``).

Equations (h = resolution, all times relative to the cycle start T0, T_j = (j + 1) h):

* Potentials, currents and dopamine traces below 1e-300 in magnitude are flushed to 0 (TINY).
* iaf_psc_exp (NEST 3.10 order, V relative to E_L): if not refractory
  ``V <- P22 V + P21ex I_ex + P21in I_in + P20 I_e`` else count down; ``I <- P11 I + arrivals``;
  ``V >= theta`` -> spike stamped at the step end, ``V <- V_reset``, refractory for t_ref/h steps.
* STICK (no leak): ``V <- V + h/tau_m g_e + gate g_f tau_f/tau_m (1 - e^{-h/tau_f})``,
  ``g_f <- g_f e^{-h/tau_f}``; then V/g_e/g_f/gate arrivals; ``V >= V_t`` -> spike, all reset to 0.
* stdp_dopamine_synapse, integrated lazily: with ``C = c e^{T/tau_c}`` (constant between the
  synapse's events) and per volume transmitter ``A(T) = int_0^T e^{-s/tau_c} (n(s) - b) ds``, the
  weight change over [t_e, t] is exactly ``C (A(t) - A(t_e))``, clipped to [Wmin, Wmax] at every
  event of the synapse (pre spike, post spike arriving after the dendritic delay, end of cycle).
  For b = 0 and n >= 0 the weight moves monotonically between events, so this equals NEST's
  piecewise-clipped result; for b != 0 every synapse is also flushed at each dopamine arrival and
  each volume-transmitter trigger, as NEST clips there.
* Random numbers: ``z = mix64(key + counter * GAMMA)`` (splitmix64) with a key per
  (seed, joint, neuron, stream); the Poisson sources use the global grid step s as counter, one
  hash (counter s // 2) giving the 32-bit uniforms of steps s (high half) and s + 1 (low half).
  Nothing depends on threads or scheduling.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# One place for the numba flags (exactness first: no fastmath, NEST's rounding order matters).
NJIT_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
NJIT_PARALLEL_FLAGS = {**NJIT_FLAGS, "parallel": True}

# Decaying values below this are set to 0: x * decay can get stuck at the smallest subnormal
# numbers (round to nearest), and every operation on a subnormal costs ~100 cycles. NEST keeps
# them; a difference of 1e-300 mV or pA cannot move a spike.
TINY = 1e-300

# STICK subtract block: neuron indices (anchors section 3.5).
IN1, IN2, SYNC1, SYNC2, INB1, INB2, OUT_PLUS, OUT_MINUS, ZERO = range(9)
N_STICK = 9
# STICK synapse channels.
CH_V, CH_GE, CH_GF, CH_GATE = range(4)

# RNG streams.
STREAM_POISSON = 1
STREAM_POISSON_BIG = 2
STREAM_WEIGHTS = 3
STREAM_EXPLORE = 4

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0
_S32 = np.uint64(32)
_LO32 = np.uint64(0xFFFFFFFF)
_INV32 = 1.0 / 4294967296.0


@njit(**NJIT_FLAGS)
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


@njit(**NJIT_FLAGS)
def step_uniform(key, counter):
    """Uniform in [0, 1) (32-bit) of grid step ``counter``: one hash serves two steps."""
    z = mix64(np.uint64(key) + np.uint64(counter >> 1) * _GAMMA)
    return half_uniform(z, counter)


@njit(**NJIT_FLAGS)
def half_uniform(z, counter):
    """The high (even counter) or low (odd counter) 32 bits of the hash z as a uniform."""
    # (signed conversions: the halves are < 2^32, and uint64 -> float is slow on x86)
    if (counter & 1) == 0:
        return float(np.int64(z >> _S32)) * _INV32
    return float(np.int64(z & _LO32)) * _INV32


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
    """Poisson(lam) spike count of grid step ``counter`` of the stream ``key``."""
    if lam <= 0.0:
        return 0
    return poisson_from_u(step_uniform(key, counter), key_big, counter, lam, p0)


@njit(**NJIT_FLAGS)
def uniform_block(seeds, n_joints, n_index, stream, counter, out):
    """``out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)``."""
    for b in range(seeds.shape[0]):
        for j in range(n_joints):
            for i in range(n_index):
                out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)


@njit(**NJIT_FLAGS)
def iaf_update(v, i_ex, i_in, refr, in_ex, in_in, p22, p21ex, p21in, p11ex, p11in, p20ie, theta,
               v_reset, nref):
    """One grid step of iaf_psc_exp in NEST's order; returns (v, i_ex, i_in, refr, spiked)."""
    if refr == 0:
        v = v * p22 + i_ex * p21ex + i_in * p21in + p20ie
    else:
        refr -= 1
    v = v if abs(v) >= TINY else 0.0
    i_ex = i_ex * p11ex + in_ex
    i_in = i_in * p11in + in_in
    i_ex = i_ex if abs(i_ex) >= TINY else 0.0
    i_in = i_in if abs(i_in) >= TINY else 0.0
    if v >= theta:
        return v_reset, i_ex, i_in, nref, True
    return v, i_ex, i_in, refr, False


@njit(**NJIT_FLAGS)
def draw_counts(seeds, n_joints, cycle, n_steps, lam, pops, out):
    """Source counts out[g, i, j] exactly as run_cycle draws them (for the NEST backend).

    Kept in this module: numba's cache does not track functions inlined from other modules.
    """
    for g in range(lam.shape[0]):
        seed = seeds[g // n_joints]
        joint = g % n_joints
        for i in range(pops.shape[0]):
            la = lam[g, pops[i]]
            if la <= 0.0:
                continue
            p0 = math.exp(-la)
            key = stream_key(seed, joint, i, STREAM_POISSON)
            key_big = stream_key(seed, joint, i, STREAM_POISSON_BIG)
            for j in range(n_steps):
                out[g, i, j] = poisson_count(key, key_big, cycle * n_steps + j, la, p0)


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
def _integrate_flat(w, ct, hl, k0, n, a_now, w_min, w_max):
    """Flat synapses k0..k0+n-1 up to now: w += C (A - A_last), clipped.

    Branch-free, unsigned indices (numba's negative-index wraparound otherwise blocks SIMD; no
    slices, whose reference counting costs atomics); min/max equal the two-sided clip exactly
    (w_min <= w_max, values finite).
    """
    lo = np.uint64(k0)
    for k in range(np.uint64(n)):
        i = lo + k
        x = w[i] + ct[i] * (a_now - hl[i])
        w[i] = min(max(x, w_min), w_max)
        hl[i] = a_now


@njit(**NJIT_PARALLEL_FLAGS)
def run_cycle(
    cycle,
    n_steps,
    n_joints,
    seeds,
    plastic,
    lam,
    in_steps,
    nprm,
    pop_w,
    n_s,
    n_a,
    n_r,
    d_steps,
    w_wta,
    stick_conn,
    stick_conn_w,
    stick_prm,
    syn_prm,
    tab,
    trig_steps,
    flush_each,
    st,
    ring,
    sv,
    sring,
    scount,
    kplus,
    kminus,
    w,
    ct,
    hl,
    pring,
    pcount,
    dring,
    n_vt,
    sign_latched,
    s_up,
    s_down,
    sign_out,
    dopa_mean,
    nspk,
    rec,
    rec_spk,
):
    """Advance every network (g = b * n_joints + j) by one cycle of ``n_steps`` grid steps.

    Args:
        cycle: index of this cycle (RNG counter base = cycle * n_steps).
        lam: (G, 6) Poisson mean per neuron per step of the sources onto the populations
            [smaller, greater, up, down, reward_up, reward_down].
        in_steps: (G, 2, 2) arrival steps of the two V_t kicks onto input1/input2.
        nprm: (9, n_iaf) P22, P21ex, P21in, P11ex, P11in, P20*I_e, theta, V_reset (rel. E_L),
            refractory steps (as float). pop_w: (6,) weight (pA) of each population's source.
        st: (G, 4, n_iaf) iaf state rows V (rel. E_L), I_ex, I_in, refractory steps left.
        ring: (G, d, 2, n_iaf) inputs (pA) arriving per step, excitatory and inhibitory.
        stick_conn: (n_conn, 4) pre, post, delay_steps, channel; stick_conn_w: (n_conn,) weight.
        stick_prm: (4,) h/tau_m, tau_f/tau_m (1 - e^{-h/tau_f}), e^{-h/tau_f}, V_t.
        syn_prm: (4,) Wmin, Wmax, 1/tau_n, b-increment factor (b * tau_c * (1 - e^{-h/tau_c})).
        tab: (n_steps, 8) per step: e^{-T/tau_c}, e^{T/tau_c}, e^{T/tau_plus}, e^{T/tau_minus},
            A_plus e^{T/tau_c - T/tau_plus}, A_minus e^{T/tau_c - T/tau_minus}, e^{-kappa h},
            (1 - e^{-kappa h}) / kappa; row n_steps-1 also gives the end-of-cycle rescaling.
        trig_steps: volume-transmitter trigger interval in steps (flushes when flush_each).
        pring, pcount: (G, d, n_post) indices of the action neurons that spiked per ring slot,
            and how many (they reach their synapses d later).
        scount: (G, R) number of STICK inputs pending per ring slot (idle steps are skipped).
        nspk: (G, n_iaf + 9) spike count of every neuron in this cycle.
        rec: (G, n_iaf, n_steps) int32 recording of the drawn source counts, or shape (G, 0, 0).
        rec_spk: (G, n_iaf + 9, n_steps) bool spike raster when recording, else shape (G, 0, 0).
    """
    n_g = st.shape[0]
    do_rec = rec.shape[1] > 0
    for g in prange(n_g):
        b = g // n_joints
        rec_g = rec[g]
        rsp_g = rec_spk[g]
        res = _cycle_one(
            g % n_joints, seeds[b], plastic[b], cycle * n_steps, n_steps, lam[g], in_steps[g],
            nprm, pop_w, n_s, n_a, n_r, d_steps, w_wta, stick_conn, stick_conn_w, stick_prm,
            syn_prm, tab, trig_steps, flush_each, st[g], ring[g], sv[g], sring[g], scount[g],
            kplus[g], kminus[g], w[g], ct[g], hl[g],
            pring[g], pcount[g], dring[g], n_vt[g], nspk[g], do_rec, rec_g, rsp_g,
        )
        s_up[g] = res[0]
        s_down[g] = res[1]
        sign_out[g] = res[2]
        if res[2] != 0:
            sign_latched[g] = res[2]
        dopa_mean[g, 0] = res[3]
        dopa_mean[g, 1] = res[4]


@njit(**NJIT_FLAGS)
def run_cycle_serial(
    cycle,
    n_steps,
    n_joints,
    seeds,
    plastic,
    lam,
    in_steps,
    nprm,
    pop_w,
    n_s,
    n_a,
    n_r,
    d_steps,
    w_wta,
    stick_conn,
    stick_conn_w,
    stick_prm,
    syn_prm,
    tab,
    trig_steps,
    flush_each,
    st,
    ring,
    sv,
    sring,
    scount,
    kplus,
    kminus,
    w,
    ct,
    hl,
    pring,
    pcount,
    dring,
    n_vt,
    sign_latched,
    s_up,
    s_down,
    sign_out,
    dopa_mean,
    nspk,
    rec,
    rec_spk,
):
    """:func:`run_cycle` on one thread (small batches: no wait for other threads)."""
    n_g = st.shape[0]
    do_rec = rec.shape[1] > 0
    for g in range(n_g):
        b = g // n_joints
        rec_g = rec[g]
        rsp_g = rec_spk[g]
        res = _cycle_one(
            g % n_joints, seeds[b], plastic[b], cycle * n_steps, n_steps, lam[g], in_steps[g],
            nprm, pop_w, n_s, n_a, n_r, d_steps, w_wta, stick_conn, stick_conn_w, stick_prm,
            syn_prm, tab, trig_steps, flush_each, st[g], ring[g], sv[g], sring[g], scount[g],
            kplus[g], kminus[g], w[g], ct[g], hl[g],
            pring[g], pcount[g], dring[g], n_vt[g], nspk[g], do_rec, rec_g, rsp_g,
        )
        s_up[g] = res[0]
        s_down[g] = res[1]
        sign_out[g] = res[2]
        if res[2] != 0:
            sign_latched[g] = res[2]
        dopa_mean[g, 0] = res[3]
        dopa_mean[g, 1] = res[4]


@njit(**NJIT_FLAGS)
def _cycle_one(joint, seed, learn, g0, n_steps, lam, in_steps, nprm, pop_w, n_s, n_a, n_r,
               d_steps, w_wta, stick_conn, stick_conn_w, stick_prm, syn_prm, tab, trig_steps,
               flush_each, st, ring, sv, sring, scount, kplus,
               kminus, w, ct, hl, pring, pcount, dring, n_vt, nspk, do_rec, rec, rec_spk):
    """One network's cycle (all arrays are this network's views); returns the cycle's outputs."""
    n_iaf = st.shape[1]
    n_pre = 2 * n_s
    n_post = 2 * n_a
    up0 = n_pre
    rw0 = n_pre + n_post
    r_stick = sring.shape[0]
    n_conn = stick_conn.shape[0]
    w_min = syn_prm[0]
    w_max = syn_prm[1]
    inv_tau_n = syn_prm[2]
    b_inc = syn_prm[3]
    # the Poisson sources of this cycle: only neurons whose source has a nonzero rate
    src = np.empty(n_iaf, dtype=np.int64)
    keys = np.empty(n_iaf, dtype=np.uint64)
    keys_big = np.empty(n_iaf, dtype=np.uint64)
    zc = np.zeros(n_iaf, dtype=np.uint64)
    cbuf = np.zeros(n_iaf, dtype=np.int64)
    nz = np.zeros(n_iaf + 1, dtype=np.int64)
    ch_n = np.zeros(n_iaf, dtype=np.int64)
    s1_n = np.empty(n_iaf)
    lam_n = np.empty(n_iaf)
    p0_n = np.empty(n_iaf)
    w_n = np.empty(n_iaf)
    n_src = 0
    for i in range(n_iaf):
        if i < n_s:
            pop = 0
        elif i < n_pre:
            pop = 1
        elif i < n_pre + n_a:
            pop = 2
        elif i < rw0:
            pop = 3
        elif i < rw0 + n_r:
            pop = 4
        else:
            pop = 5
        if lam[pop] > 0.0:
            src[n_src] = i
            lam_n[n_src] = lam[pop]
            p0_n[n_src] = math.exp(-lam[pop])
            # P(k <= 1) rounded exactly as poisson_from_u accumulates it; for lam > 30 every
            # u > P(0) goes to the exact draw (c = 2)
            s1 = p0_n[n_src] + p0_n[n_src] * (lam[pop] / 1)
            s1_n[n_src] = s1 if lam[pop] <= 30.0 else p0_n[n_src]
            w_n[n_src] = pop_w[pop]
            ch_n[n_src] = 0 if pop_w[pop] >= 0.0 else 1  # excitatory or inhibitory channel
            keys[n_src] = stream_key(seed, joint, i, STREAM_POISSON)
            keys_big[n_src] = stream_key(seed, joint, i, STREAM_POISSON_BIG)
            n_src += 1
    n_words = (n_iaf + 7) // 8
    spk = np.zeros(8 * n_words, dtype=np.bool_)  # padding flags stay False
    spk_w = spk.view(np.uint64)
    fired_list = np.empty(8 * n_words + 1, dtype=np.int64)
    sspk = np.zeros(N_STICK, dtype=np.bool_)
    for i in range(n_iaf + N_STICK):
        nspk[i] = 0
    a0 = 0.0
    a1 = 0.0
    nt0 = n_vt[0]
    nt1 = n_vt[1]
    dsum0 = 0.0
    dsum1 = 0.0
    cnt_up = 0
    cnt_down = 0
    first_sign = 0
    # flat views of the plastic synapses: the rows onto `up` (VT_up) come first, contiguous
    n_vt_syn = n_a * n_pre
    wf = w.reshape(n_post * n_pre)
    ctf = ct.reshape(n_post * n_pre)
    hlf = hl.reshape(n_post * n_pre)
    tcount = 0
    n_a_u = np.uint64(n_a)
    up0_u = np.uint64(up0)
    for j in range(n_steps):
        gs = g0 + j
        # ring slots kept incrementally: a 64-bit integer division per step costs ~40-90 cycles
        if j == 0:
            slot = gs % d_steps
            sslot = gs % r_stick
        else:
            slot += 1
            if slot == d_steps:
                slot = 0
            sslot += 1
            if sslot == r_stick:
                sslot = 0
        # ---- 1. iaf_psc_exp neurons (NEST order); one state array and one ring so it vectorises
        for i in range(n_iaf):
            r = st[3, i]
            vi = st[0, i]
            vn = vi * nprm[0, i] + st[1, i] * nprm[1, i] + st[2, i] * nprm[2, i] + nprm[5, i]
            vi = vn if r == 0.0 else vi
            vi = vi if abs(vi) >= TINY else 0.0
            r = r - 1.0 if r > 0.0 else 0.0
            ie = st[1, i] * nprm[3, i] + ring[slot, 0, i]
            ii = st[2, i] * nprm[4, i] + ring[slot, 1, i]
            st[1, i] = ie if abs(ie) >= TINY else 0.0
            st[2, i] = ii if abs(ii) >= TINY else 0.0
            ring[slot, 0, i] = 0.0
            ring[slot, 1, i] = 0.0
            f = vi >= nprm[6, i]
            st[0, i] = nprm[7, i] if f else vi
            st[3, i] = nprm[8, i] if f else r
            spk[i] = f
        # compaction of the spiking neurons (ascending): about one spike per step, so look at
        # the flags eight at a time and scan only the nonzero words
        n_fired = 0
        for wd in range(n_words):
            if spk_w[wd] != 0:
                for i in range(wd * 8, wd * 8 + 8):
                    fired_list[n_fired] = i
                    n_fired += spk[i]
        for m in range(n_fired):
            i = fired_list[m]
            nspk[i] += 1
            if do_rec:
                rec_spk[i, j] = True
        # ---- 2. STICK subtract block (skipped while no input is pending and g_e = g_f = 0)
        for k in range(2):
            if in_steps[k, 0] == j or in_steps[k, 1] == j:
                sring[sslot, CH_V, k] += stick_prm[3]
                scount[sslot] += 1
        idle = scount[sslot] == 0
        if idle:
            for k in range(N_STICK):
                if sv[1, k] != 0.0 or sv[2, k] != 0.0:
                    idle = False
                    break
        if not idle:
            scount[sslot] = 0
            any_s = False
            for k in range(N_STICK):
                vv, ge, gf, gt, fired = stick_update(
                    sv[0, k], sv[1, k], sv[2, k], sv[3, k], sring[sslot, CH_V, k],
                    sring[sslot, CH_GE, k], sring[sslot, CH_GF, k], sring[sslot, CH_GATE, k],
                    stick_prm[0], stick_prm[1], stick_prm[2], stick_prm[3],
                )
                sv[0, k] = vv
                sv[1, k] = ge
                sv[2, k] = gf
                sv[3, k] = gt
                for c in range(4):
                    sring[sslot, c, k] = 0.0
                sspk[k] = fired
                if fired:
                    any_s = True
                    nspk[n_iaf + k] += 1
                    if do_rec:
                        rec_spk[n_iaf + k, j] = True
            if any_s:
                if first_sign == 0:
                    if sspk[OUT_PLUS]:
                        first_sign = 1
                    elif sspk[OUT_MINUS]:
                        first_sign = -1
                for e in range(n_conn):
                    if sspk[stick_conn[e, 0]]:
                        ts = sslot + stick_conn[e, 2]
                        if ts >= r_stick:
                            ts -= r_stick
                        sring[ts, stick_conn[e, 3], stick_conn[e, 1]] += stick_conn_w[e]
                        scount[ts] += 1
        # ---- 3. volume transmitters: A(T_j), then dopamine arriving at T_j
        ec_prev = tab[j - 1, 0] if j > 0 else 1.0
        a0 += nt0 * tab[j, 7] - b_inc * ec_prev
        a1 += nt1 * tab[j, 7] - b_inc * ec_prev
        nt0 = nt0 * tab[j, 6] if nt0 >= TINY else 0.0
        nt1 = nt1 * tab[j, 6] if nt1 >= TINY else 0.0
        c0 = dring[slot, 0]
        c1 = dring[slot, 1]
        if c0 > 0.0:
            nt0 += c0 * inv_tau_n * tab[j, 0]
            dring[slot, 0] = 0.0
        if c1 > 0.0:
            nt1 += c1 * inv_tau_n * tab[j, 0]
            dring[slot, 1] = 0.0
        dsum0 += nt0 * tab[j, 1]
        dsum1 += nt1 * tab[j, 1]
        if flush_each and learn:
            # (a counter, not (j + 1) % trig_steps: a 64-bit division costs ~40-90 cycles)
            tcount += 1
            trig = tcount == trig_steps
            if trig:
                tcount = 0
            if trig or c0 > 0.0:
                _integrate_flat(wf, ctf, hlf, 0, n_vt_syn, a0, w_min, w_max)
            if trig or c1 > 0.0:
                _integrate_flat(wf, ctf, hlf, n_vt_syn, n_vt_syn, a1, w_min, w_max)
        # ---- 4. post spikes arriving at the synapses (emitted d earlier): facilitation
        pr = pring[slot]
        n_arr = pcount[slot]
        fac = tab[j, 4]
        for m in range(n_arr):
            q = pr[m]
            if learn:
                _integrate_flat(wf, ctf, hlf, q * n_pre, n_pre, a0 if q < n_a else a1, w_min,
                                w_max)
            q0 = np.uint64(q * n_pre)
            for p in range(np.uint64(n_pre)):
                ctf[q0 + p] += fac * kplus[p]
        # ---- 5. pre spikes at T_j: depression, then transmission with the weight
        dep = tab[j, 5]
        for m in range(n_fired):
            p = fired_list[m]
            if p >= n_pre:
                break
            if True:
                for q in range(n_post):
                    if learn:
                        a_now = a0 if q < n_a else a1
                        ww = w[q, p] + ct[q, p] * (a_now - hl[q, p])
                        if ww < w_min:
                            ww = w_min
                        elif ww > w_max:
                            ww = w_max
                        w[q, p] = ww
                        hl[q, p] = a_now
                    ct[q, p] -= dep * kminus[q]
                    ww = w[q, p]
                    if ww >= 0.0:
                        ring[slot, 0, up0 + q] += ww
                    else:
                        ring[slot, 1, up0 + q] += ww
        # ---- 6. traces: K_minus (post arrivals), K_plus (pre spikes); store post spikes
        for m in range(n_arr):
            kminus[pr[m]] += tab[j, 3]
        n_arr = 0
        for m in range(n_fired):
            i = fired_list[m]
            if i >= up0 and i < rw0:
                pr[n_arr] = i - up0
                n_arr += 1
        pcount[slot] = n_arr
        for m in range(n_fired):
            p = fired_list[m]
            if p >= n_pre:
                break
            kplus[p] += tab[j, 2]
        # ---- 7. winner-take-all, reward spikes -> volume transmitters, decoder counts
        if n_fired > 0:
            # counted from the (ascending) list of fired neurons; the reward counts are small
            # integers, so adding them at once equals adding each spike's 1.0 (exact)
            n_up_now = 0
            n_down_now = 0
            n_rw_up = 0
            n_rw_down = 0
            for m in range(n_fired):
                i = fired_list[m]
                if i >= up0:
                    if i < up0 + n_a:
                        n_up_now += 1
                    elif i < rw0:
                        n_down_now += 1
                    elif i < rw0 + n_r:
                        n_rw_up += 1
                    else:
                        n_rw_down += 1
            cnt_up += n_up_now
            cnt_down += n_down_now
            if n_up_now > 0:
                x = n_up_now * w_wta
                ch = 0 if x >= 0.0 else 1
                lo = np.uint64(up0 + n_a)
                for q in range(n_a_u):
                    ring[slot, ch, lo + q] += x
            if n_down_now > 0:
                x = n_down_now * w_wta
                ch = 0 if x >= 0.0 else 1
                for q in range(n_a_u):
                    ring[slot, ch, up0_u + q] += x
            if n_rw_up > 0:
                dring[slot, 0] += n_rw_up
            if n_rw_down > 0:
                dring[slot, 1] += n_rw_down
        # ---- 8. Poisson sources emitted this step (arrive d later); one hash per two steps.
        # Branch-free: c = [u > P(0)] + [u > P(<=1)] for every source, counts >= 2 finished after.
        if n_src > 0:
            if (gs & 1) == 0 or j == 0:
                c2 = np.uint64(gs >> 1) * _GAMMA
                for m in range(n_src):
                    zc[m] = mix64(keys[m] + c2)
            if (gs & 1) == 0:
                for m in range(n_src):
                    u = float(np.int64(zc[m] >> _S32)) * _INV32
                    cbuf[m] = np.int64(u > p0_n[m]) + np.int64(u > s1_n[m])
            else:
                for m in range(n_src):
                    u = float(np.int64(zc[m] & _LO32)) * _INV32
                    cbuf[m] = np.int64(u > p0_n[m]) + np.int64(u > s1_n[m])
            n_nz = 0
            for m in range(n_src):  # branch-free compaction of the sources that fire
                nz[n_nz] = m
                n_nz += cbuf[m] != 0
            for t in range(n_nz):
                m = nz[t]
                c = cbuf[m]
                if c == 2:
                    c = poisson_from_u(half_uniform(zc[m], gs), keys_big[m], gs, lam_n[m],
                                       p0_n[m])
                    cbuf[m] = c
                ring[slot, ch_n[m], src[m]] += c * w_n[m]
                if do_rec:
                    rec[src[m], j] = c
    # ---- end of cycle: flush every synapse, move the reference time to the next cycle
    last = n_steps - 1
    if learn:
        _integrate_flat(wf, ctf, hlf, 0, n_vt_syn, a0, w_min, w_max)
        _integrate_flat(wf, ctf, hlf, n_vt_syn, n_vt_syn, a1, w_min, w_max)
    ec_end = tab[last, 0]
    for q in range(n_post):
        kminus[q] /= tab[last, 3]
        for p in range(n_pre):
            ct[q, p] *= ec_end
            hl[q, p] = 0.0
    for p in range(n_pre):
        kplus[p] /= tab[last, 2]
    n_vt[0] = nt0 * tab[last, 1]
    n_vt[1] = nt1 * tab[last, 1]
    return cnt_up, cnt_down, first_sign, dsum0 / n_steps, dsum1 / n_steps
