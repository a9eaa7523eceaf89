"""Numba kernels of the engine: iaf_psc_exp, STICK, lazy dopamine-STDP and the counter-based RNG.

Every function here is ``@njit`` over flat contiguous arrays; no I/O, no Python objects. The state
of all networks is indexed by ``g = batch * n_joints + joint``; one call of :func:`run_cycle`
advances every network by one control cycle of ``n_steps`` grid steps (``prange`` over ``g``).

Equations (h = resolution, all times relative to the cycle start T0, T_j = (j + 1) h):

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
* Random numbers: ``u = mix64(key + counter * GAMMA)`` (splitmix64) with a key per
  (seed, joint, neuron, stream) and the global grid step as counter: independent of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# One place for the numba flags (exactness first: no fastmath, NEST's rounding order matters).
NJIT_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
NJIT_PARALLEL_FLAGS = {**NJIT_FLAGS, "parallel": True}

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
def poisson_count(key, key_big, counter, lam, p0):
    """Poisson(lam) spike count of one grid step (``p0 = exp(-lam)``); inversion, normal if lam > 30."""
    if lam <= 0.0:
        return 0
    u = uniform(key, counter)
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
    i_ex = i_ex * p11ex + in_ex
    i_in = i_in * p11in + in_in
    if v >= theta:
        return v_reset, i_ex, i_in, nref, True
    return v, i_ex, i_in, refr, False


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
def _integrate_row(w_row, ct_row, hl_row, a_now, w_min, w_max):
    """Bring every synapse of one post neuron's row up to now: w += C (A - A_last), clipped."""
    for p in range(w_row.shape[0]):
        w = w_row[p] + ct_row[p] * (a_now - hl_row[p])
        if w < w_min:
            w = w_min
        elif w > w_max:
            w = w_max
        w_row[p] = w
        hl_row[p] = a_now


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
    nref,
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
    v,
    i_ex,
    i_in,
    refr,
    ring_ex,
    ring_in,
    sv,
    sring,
    kplus,
    kminus,
    w,
    ct,
    hl,
    pring,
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
        nprm: (n_iaf, 8) P22, P21ex, P21in, P11ex, P11in, P20*I_e, theta, V_reset (rel. E_L).
        nref: (n_iaf,) refractory steps. pop_w: (6,) weight (pA) of each population's source.
        stick_conn: (n_conn, 4) pre, post, delay_steps, channel; stick_conn_w: (n_conn,) weight.
        stick_prm: (4,) h/tau_m, tau_f/tau_m (1 - e^{-h/tau_f}), e^{-h/tau_f}, V_t.
        syn_prm: (4,) Wmin, Wmax, 1/tau_n, b-increment factor (b * tau_c * (1 - e^{-h/tau_c})).
        tab: (n_steps, 8) per step: e^{-T/tau_c}, e^{T/tau_c}, e^{T/tau_plus}, e^{T/tau_minus},
            A_plus e^{T/tau_c - T/tau_plus}, A_minus e^{T/tau_c - T/tau_minus}, e^{-kappa h},
            (1 - e^{-kappa h}) / kappa; row n_steps-1 also gives the end-of-cycle rescaling.
        trig_steps: volume-transmitter trigger interval in steps (flushes when flush_each).
        nspk: (G, n_iaf + 9) spike count of every neuron in this cycle (zeroed here).
        rec: (G, n_iaf, n_steps) int32 recording of the drawn source counts, or shape (0, 0, 0).
        rec_spk: (G, n_iaf + 9, n_steps) bool spike raster when recording, else shape (0, 0, 0).
    """
    n_g = v.shape[0]
    n_iaf = v.shape[1]
    n_pre = 2 * n_s
    n_post = 2 * n_a
    r_stick = sring.shape[1]
    n_conn = stick_conn.shape[0]
    w_min = syn_prm[0]
    w_max = syn_prm[1]
    inv_tau_n = syn_prm[2]
    b_inc = syn_prm[3]
    do_rec = rec.shape[0] > 0
    g0 = cycle * n_steps
    up0 = n_pre
    rw0 = n_pre + n_post
    for g in prange(n_g):
        b = g // n_joints
        joint = g % n_joints
        seed = seeds[b]
        learn = plastic[b]
        # per-neuron source parameters for this cycle
        keys = np.empty(n_iaf, dtype=np.uint64)
        keys_big = np.empty(n_iaf, dtype=np.uint64)
        lam_n = np.zeros(n_iaf)
        p0_n = np.ones(n_iaf)
        w_n = np.zeros(n_iaf)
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
            lam_n[i] = lam[g, pop]
            p0_n[i] = math.exp(-lam[g, pop])
            w_n[i] = pop_w[pop]
            keys[i] = stream_key(seed, joint, i, STREAM_POISSON)
            keys_big[i] = stream_key(seed, joint, i, STREAM_POISSON_BIG)
        spk = np.zeros(n_iaf, dtype=np.bool_)
        for i in range(n_iaf + N_STICK):
            nspk[g, i] = 0
        sspk = np.zeros(N_STICK, dtype=np.bool_)
        a_vt = np.zeros(2)
        nt_vt = np.zeros(2)
        nt_vt[0] = n_vt[g, 0]
        nt_vt[1] = n_vt[g, 1]
        dsum0 = 0.0
        dsum1 = 0.0
        cnt_up = 0
        cnt_down = 0
        first_sign = 0
        for j in range(n_steps):
            gs = g0 + j
            slot = gs % d_steps
            sslot = gs % r_stick
            # ---- 1. iaf_psc_exp neurons
            for i in range(n_iaf):
                vv, ie, ii, rr, fired = iaf_update(
                    v[g, i], i_ex[g, i], i_in[g, i], refr[g, i], ring_ex[g, slot, i],
                    ring_in[g, slot, i], nprm[i, 0], nprm[i, 1], nprm[i, 2], nprm[i, 3],
                    nprm[i, 4], nprm[i, 5], nprm[i, 6], nprm[i, 7], nref[i],
                )
                v[g, i] = vv
                i_ex[g, i] = ie
                i_in[g, i] = ii
                refr[g, i] = rr
                ring_ex[g, slot, i] = 0.0
                ring_in[g, slot, i] = 0.0
                spk[i] = fired
                if fired:
                    nspk[g, i] += 1
                    if do_rec:
                        rec_spk[g, i, j] = True
            # ---- 2. STICK subtract block (external V_t kicks onto the input neurons)
            for k in range(2):
                if in_steps[g, k, 0] == j or in_steps[g, k, 1] == j:
                    sring[g, sslot, CH_V, k] += stick_prm[3]
            for k in range(N_STICK):
                vv, ge, gf, gt, fired = stick_update(
                    sv[g, 0, k],
                    sv[g, 1, k],
                    sv[g, 2, k],
                    sv[g, 3, k],
                    sring[g, sslot, CH_V, k],
                    sring[g, sslot, CH_GE, k],
                    sring[g, sslot, CH_GF, k],
                    sring[g, sslot, CH_GATE, k],
                    stick_prm[0],
                    stick_prm[1],
                    stick_prm[2],
                    stick_prm[3],
                )
                sv[g, 0, k] = vv
                sv[g, 1, k] = ge
                sv[g, 2, k] = gf
                sv[g, 3, k] = gt
                for c in range(4):
                    sring[g, sslot, c, k] = 0.0
                sspk[k] = fired
                if fired:
                    nspk[g, n_iaf + k] += 1
                    if do_rec:
                        rec_spk[g, n_iaf + k, j] = True
            if first_sign == 0:
                if sspk[OUT_PLUS]:
                    first_sign = 1
                elif sspk[OUT_MINUS]:
                    first_sign = -1
            for e in range(n_conn):
                if sspk[stick_conn[e, 0]]:
                    ts = (gs + stick_conn[e, 2]) % r_stick
                    sring[g, ts, stick_conn[e, 3], stick_conn[e, 1]] += stick_conn_w[e]
            # ---- 3. volume transmitters: A(T_j), dopamine arriving at T_j
            flush_vt0 = False
            flush_vt1 = False
            for vt in range(2):
                a_vt[vt] += nt_vt[vt] * tab[j, 7] - b_inc * (tab[j - 1, 0] if j > 0 else 1.0)
                nt_vt[vt] *= tab[j, 6]
                cnt = dring[g, slot, vt]
                if cnt > 0.0:
                    nt_vt[vt] += cnt * inv_tau_n * tab[j, 0]
                    dring[g, slot, vt] = 0.0
                    if flush_each:
                        if vt == 0:
                            flush_vt0 = True
                        else:
                            flush_vt1 = True
            dsum0 += nt_vt[0] * tab[j, 1]
            dsum1 += nt_vt[1] * tab[j, 1]
            if flush_each and learn:
                if (j + 1) % trig_steps == 0:
                    flush_vt0 = True
                    flush_vt1 = True
                if flush_vt0 or flush_vt1:
                    for q in range(n_post):
                        if (q < n_a and flush_vt0) or (q >= n_a and flush_vt1):
                            _integrate_row(w[g, q], ct[g, q], hl[g, q], a_vt[0 if q < n_a else 1],
                                           w_min, w_max)
            # ---- 4. post spikes arriving at the synapses (emitted d earlier): facilitation
            fac = tab[j, 4]
            for q in range(n_post):
                if pring[g, slot, q]:
                    a_now = a_vt[0 if q < n_a else 1]
                    if learn:
                        _integrate_row(w[g, q], ct[g, q], hl[g, q], a_now, w_min, w_max)
                    for p in range(n_pre):
                        ct[g, q, p] += fac * kplus[g, p]
            # ---- 5. pre spikes at T_j: depression, transmission with the weight after it
            dep = tab[j, 5]
            for p in range(n_pre):
                if spk[p]:
                    for q in range(n_post):
                        a_now = a_vt[0 if q < n_a else 1]
                        if learn:
                            ww = w[g, q, p] + ct[g, q, p] * (a_now - hl[g, q, p])
                            if ww < w_min:
                                ww = w_min
                            elif ww > w_max:
                                ww = w_max
                            w[g, q, p] = ww
                            hl[g, q, p] = a_now
                        ct[g, q, p] -= dep * kminus[g, q]
                        ww = w[g, q, p]
                        if ww >= 0.0:
                            ring_ex[g, slot, up0 + q] += ww
                        else:
                            ring_in[g, slot, up0 + q] += ww
            # ---- 6. traces: K_minus (post arrivals), K_plus (pre spikes); store post spikes
            for q in range(n_post):
                if pring[g, slot, q]:
                    kminus[g, q] += tab[j, 3]
                pring[g, slot, q] = spk[up0 + q]
            for p in range(n_pre):
                if spk[p]:
                    kplus[g, p] += tab[j, 2]
            # ---- 7. winner-take-all, reward spikes -> volume transmitters, decoder counts
            n_up_now = 0
            n_down_now = 0
            for q in range(n_a):
                if spk[up0 + q]:
                    n_up_now += 1
                if spk[up0 + n_a + q]:
                    n_down_now += 1
            cnt_up += n_up_now
            cnt_down += n_down_now
            if n_up_now > 0 or n_down_now > 0:
                for q in range(n_a):
                    if n_up_now > 0:
                        _add_channel(ring_ex, ring_in, g, slot, up0 + n_a + q, n_up_now * w_wta)
                    if n_down_now > 0:
                        _add_channel(ring_ex, ring_in, g, slot, up0 + q, n_down_now * w_wta)
            for r in range(n_r):
                if spk[rw0 + r]:
                    dring[g, slot, 0] += 1.0
                if spk[rw0 + n_r + r]:
                    dring[g, slot, 1] += 1.0
            # ---- 8. Poisson sources emitted this step (arrive d later)
            for i in range(n_iaf):
                if lam_n[i] > 0.0:
                    k = poisson_count(keys[i], keys_big[i], gs, lam_n[i], p0_n[i])
                    if k > 0:
                        _add_channel(ring_ex, ring_in, g, slot, i, k * w_n[i])
                        if do_rec:
                            rec[g, i, j] = k
        # ---- end of cycle: flush every synapse, move the reference time to the next cycle
        last = n_steps - 1
        if learn:
            for q in range(n_post):
                _integrate_row(w[g, q], ct[g, q], hl[g, q], a_vt[0 if q < n_a else 1],
                               w_min, w_max)
        ec_end = tab[last, 0]
        for q in range(n_post):
            kminus[g, q] /= tab[last, 3]
            for p in range(n_pre):
                ct[g, q, p] *= ec_end
                hl[g, q, p] = 0.0
        for p in range(n_pre):
            kplus[g, p] /= tab[last, 2]
        n_vt[g, 0] = nt_vt[0] * tab[last, 1]
        n_vt[g, 1] = nt_vt[1] * tab[last, 1]
        s_up[g] = cnt_up
        s_down[g] = cnt_down
        sign_out[g] = first_sign
        if first_sign != 0:
            sign_latched[g] = first_sign
        dopa_mean[g, 0] = dsum0 / n_steps
        dopa_mean[g, 1] = dsum1 / n_steps


@njit(**NJIT_FLAGS)
def _add_channel(ring_ex, ring_in, g, slot, i, x):
    """Route a weighted input into the excitatory (x >= 0) or inhibitory channel, as NEST does."""
    if x >= 0.0:
        ring_ex[g, slot, i] += x
    else:
        ring_in[g, slot, i] += x
