"""Phases 3 and 5-8 of a step (:mod:`.cycle`): the volume transmitters and the
stdp_dopamine_synapse, integrated lazily, and the end of a cycle's synapse work.

With ``C = c e^{T/tau_c}`` (constant between the synapse's events) and per volume transmitter
``A(T) = int_0^T e^{-s/tau_c} (n(s) - b) ds``, the weight change over [t_e, t] is exactly
``C (A(t) - A(t_e))``, clipped to [Wmin, Wmax] at every event of the synapse (pre spike, post
spike arriving after the dendritic delay, end of cycle). For b = 0 and n >= 0 the weight moves
monotonically between events, so this equals NEST's piecewise-clipped result; for b != 0 every
synapse is also flushed at each dopamine arrival and each volume-transmitter trigger, as NEST clips
there. Within a cycle a plastic synapse's stored weight is taken relative to its VT's last flush
(:func:`integrate_vt`), so no per-synapse time of the last update is kept. The VTs' n below TINY
are set to 0.

A network whose traces are not kept (``CycleIn.keep_traces`` False: it is frozen and will never learn
again) transmits its pre spikes only (:func:`transmit`) and queues no post spike for its
synapses: c, K_plus and K_minus stop moving, and since nothing reads them while the weights are
frozen, every spike and weight is the same. :func:`transmit` is the transmission of
:func:`pre_spike` without the trace work; one function choosing by ``keep_traces`` would branch around
its loop (a reference-count atomic per array and spike).
"""

from __future__ import annotations

import numpy as np

from ...jit import kernel
from .layout import EXP_M_C, EXP_P_C, EXP_P_MINUS, EXP_P_PLUS, N_DECAY, N_GAIN, TINY


@kernel
def integrate_vt(wf, ctf, base, n, v, lane, a_vt, a_f, w_min, w_max):
    """Flush VT v's n synapses of one network (flat ``base .. base + n - 1``) up to now:
    w += C (A - A_f), clipped; then A_f = A (``a_vt``, ``a_f``: (VT, lane)).

    Within a cycle a plastic synapse's stored w is its weight at the VT's last flush (A_f):
    its weight at a time with A is w + C (A - A_f). A synapse updated at a spike (A_s) stores
    w_s - C (A_s - A_f), which makes the same formula hold for it, so no per-synapse time of the
    last update is kept and a flush reads two arrays, not three. Branch-free, unsigned indices
    (SIMD; no slices, whose reference counting costs atomics); min/max equal the two-sided clip
    exactly (w_min <= w_max, values finite).
    """
    d_a = a_vt[v, lane] - a_f[v, lane]
    lo = np.uint64(base)
    for k in range(np.uint64(n)):
        i = lo + k
        x = wf[i] + ctf[i] * d_a
        wf[i] = min(max(x, w_min), w_max)
    a_f[v, lane] = a_vt[v, lane]


@kernel
def vt_step(tab, b_inc, inv_tau_n, dring, g_lo, L, j, slot, a_vt, nt, dsum, got):
    """Phase 3 for the block's networks g_lo + lane: A(T_j) of both VTs, then the dopamine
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


@kernel
def post_arrivals(wf, ctf, kplus, pring, pcount, g, slot, n_pre, n_a, d0, d1, fac, learn,
                   w_min, w_max):
    """Phase 6 for network g: post spikes emitted d earlier reach their synapses: integrate each
    row to T_j, then facilitation c += A_plus K_plus(T_j), in one SIMD pass per row
    (``d0, d1``: A(T_j) - A_f of each VT, see :func:`integrate_vt`).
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


@kernel
def pre_spike(w, ct, kminus, ring, slot, g, p, lane, L, up0, n_a, d0, d1, dep, learn,
               w_min, w_max, two_ch):
    """Phase 7 for one pre spike of neuron p in network g: integrate its column, depression
    c -= A_minus K_minus, then transmission with the weight after it (NEST's ``send()`` order;
    ``d0, d1``: A(T_j) - A_f of each VT, see :func:`integrate_vt`)."""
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


@kernel
def transmit(w, ring, slot, g, p, lane, L, up0, n_post, two_ch):
    """Phase 7 for one pre spike of neuron p in network g whose traces are not kept (frozen for
    good): transmission only. Its weights cannot change (it is not plastic), and c and K_minus
    are read by nothing, so the spikes and weights are those of :func:`pre_spike`."""
    for q in range(n_post):
        ww = w[g, q, p]
        ch = 1 if (ww < 0.0 and two_ch) else 0
        ring[slot, ch, (up0 + q) * L + lane] += ww


@kernel
def synapses_end(wf, ctf, kplus, kminus, tab, a_vt, a_f, learn, keep_traces, g_lo, L, n_pre, n_post,
                 w_min, w_max):
    """End of a cycle, every lane: flush every learning synapse, then move the scaled traces'
    reference time to the next cycle's start (where the traces are kept)."""
    n_syn = n_post * n_pre
    n_vt_syn = n_syn // 2
    last = tab.shape[0] - 1
    ec_end = tab[last, EXP_M_C]
    for lane in range(L):
        g = g_lo + lane
        base = g * n_syn
        if learn[lane]:
            integrate_vt(wf, ctf, base, n_vt_syn, 0, lane, a_vt, a_f, w_min, w_max)
            integrate_vt(wf, ctf, base + n_vt_syn, n_vt_syn, 1, lane, a_vt, a_f, w_min, w_max)
        if keep_traces[lane]:
            for x in range(base, base + n_syn):
                ctf[x] *= ec_end
            for q in range(n_post):
                kminus[g, q] /= tab[last, EXP_P_MINUS]
            for p in range(n_pre):
                kplus[g, p] /= tab[last, EXP_P_PLUS]
