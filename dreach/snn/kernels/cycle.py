"""One cycle of a block of L networks: its once-per-cycle setup, its steps, its end.

The phases of one step, in the order :func:`block_cycle` runs them (the engine's one numbering;
``docs/engine.md`` describes each by these numbers):

1. neurons: :func:`.neurons.iaf_step` (or ``iaf_step_2ch``) per neuron type updated this cycle,
   and every ``Params.zero_every`` steps :func:`.neurons.zero_tiny`;
2. spikes: :func:`.spikes.collect_spikes`, the flat indices that spiked in the step;
3. volume transmitters, every lane: :func:`.plasticity.vt_step`, A(T_j), then the dopamine
   arriving at T_j (before 4: the two share no state);

   then lane by lane:

4. STICK subtract block: :func:`.stick.stick_step`, where input is pending;
5. b != 0 only: each VT's synapses flushed at each trigger and dopamine arrival, where NEST clips
   (:func:`.plasticity.integrate_vt`);
6. post spikes emitted d earlier reach their synapses: :func:`.plasticity.post_arrivals`;

   then spike by spike:

7. pre spikes at T_j: :func:`.plasticity.pre_spike` (:func:`.plasticity.transmit` where the
   traces are not kept); action and reward spikes counted, reward spikes sent to their VT;
8. traces after use: K_minus for the post arrivals, K_plus for the pre spikes; the new post
   spikes queued (they arrive d later);
9. winner-take-all: each action spike inhibits the other population (d later);
10. Poisson sources emitted this step (arrive d later): :func:`.sources.source_hash`,
    :func:`.sources.source_pop` and the rare exact counts.

Reference counts: numba increments and decrements an array's reference count with an atomic
instruction wherever its pruning pass cannot prove the pair redundant: in a function that takes
arrays and has a branch around a loop or a call, or in an ``inline="always"`` function that takes
arrays. Such atomics at every step once cost ~13 % of a frozen 6-DoF cycle. So the functions
called inside the step loop are leaves with one loop nest and no branch around it, inlined
helpers take scalars only, no array view is made inside the loop, and the branches of phases 1,
4-7 and 10 stay in :func:`block_cycle`, whose own atomics run once per cycle. For the same reason
every array is taken out of the NamedTuples once, before the step loop. Only :func:`.stick_step`,
called at the few steps with subtract-block input, keeps some.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from ...jit import kernel
from .layout import (
    B_INC,
    DEP,
    EXP_P_C,
    EXP_P_MINUS,
    EXP_P_PLUS,
    FAC,
    INV_TAU_N,
    N_STICK,
    N_TYPES,
    NREF,
    P11EX,
    P11IN,
    P20IE,
    P21EX,
    P21IN,
    P22,
    THETA,
    V_RESET,
    W_MAX,
    W_MIN,
)
from .neurons import iaf_step, iaf_step_2ch, types_on, zero_tiny
from .plasticity import integrate_vt, post_arrivals, pre_spike, synapses_end, transmit, vt_step
from .rng import S0, S32
from .sources import (
    cycle_sources,
    source_fix,
    source_fix_split,
    source_hash,
    source_pop,
    source_pop_split,
    source_record,
)
from .spikes import collect_spikes, spike_scratch
from .stick import stick_conductances, stick_step


class Lanes(NamedTuple):
    """Per-lane values of one cycle of a block; (VT, lane) or (lane, side) arrays."""

    a_vt: np.ndarray  # (2, L) each VT's A(T_j)
    a_f: np.ndarray  # (2, L) each VT's A at its last flush (b != 0), see integrate_vt
    nt: np.ndarray  # (2, L) each VT's n (scaled)
    dsum: np.ndarray  # (2, L) sum of n over the steps
    got: np.ndarray  # (2, L) bool: dopamine arrived at the VT in this step
    cnt: np.ndarray  # (L, 2) spikes of up, down in the cycle
    step_cnt: np.ndarray  # (L, 2) ... in this step
    wta_list: np.ndarray  # (2 L,) 2 lane + side of the nonzero step_cnt
    arr_lanes: np.ndarray  # (L,) lanes with post spikes arriving in this step
    first_sign: np.ndarray  # (L,) sign of the subtract block's first output spike
    learn: np.ndarray  # (L,) bool: integrate the weights
    keep_traces: np.ndarray  # (L,) bool: keep the traces c, K_plus, K_minus (always when learning)
    step0: np.ndarray  # (L,) grid step of the lane's cycle start
    sslot: np.ndarray  # (L,) the lane's subtract-ring slot (kept incrementally)


@kernel
def cycle_lanes(St, In, Out, g_lo, L, n_steps, r_stick):
    """The block's :class:`Lanes` at the start of a cycle; its networks' spike counts zeroed."""
    a = Lanes(np.zeros((2, L)), np.zeros((2, L)), np.empty((2, L)), np.zeros((2, L)),
              np.zeros((2, L), dtype=np.bool_), np.zeros((L, 2), dtype=np.int64),
              np.zeros((L, 2), dtype=np.int64), np.empty(2 * L, dtype=np.int64),
              np.empty(L, dtype=np.int64), np.zeros(L, dtype=np.int64),
              np.empty(L, dtype=np.bool_), np.empty(L, dtype=np.bool_),
              np.empty(L, dtype=np.int64), np.empty(L, dtype=np.int64))
    for lane in range(L):
        g = g_lo + lane
        a.nt[0, lane] = St.n_vt[g, 0]
        a.nt[1, lane] = St.n_vt[g, 1]
        a.learn[lane] = In.plastic[g]
        a.keep_traces[lane] = In.keep_traces[g] or In.plastic[g]
        for i in range(Out.nspk.shape[1]):
            Out.nspk[g, i] = 0
        a.step0[lane] = In.cycles[g] * n_steps
        a.sslot[lane] = a.step0[lane] % r_stick
    return a


@kernel
def cycle_end(P, St, Out, S, wf, ctf, a, g_lo):
    """End of a block's cycle: tiny values zeroed, every synapse integrated and the traces'
    reference time moved to the next cycle (:func:`.plasticity.synapses_end`), each VT's n
    carried over, and the cycle's outputs and latched signs written."""
    L = P.lanes
    zero_tiny(S, P.two_ch)
    synapses_end(wf, ctf, St.kplus, St.kminus, P.tab, a.a_vt, a.a_f, a.learn, a.keep_traces, g_lo, L,
                 2 * P.n_s, 2 * P.n_a, P.syn_prm[W_MIN], P.syn_prm[W_MAX])
    e_c = P.tab[P.n_steps - 1, EXP_P_C]
    for lane in range(L):
        g = g_lo + lane
        St.n_vt[g, 0] = a.nt[0, lane] * e_c
        St.n_vt[g, 1] = a.nt[1, lane] * e_c
        Out.s_up[g] = a.cnt[lane, 0]
        Out.s_down[g] = a.cnt[lane, 1]
        Out.sign[g] = a.first_sign[lane]
        if a.first_sign[lane] != 0:
            St.sign_latched[g] = a.first_sign[lane]
        Out.dopa[g, 0] = a.dsum[0, lane] / P.n_steps
        Out.dopa[g, 1] = a.dsum[1, lane] / P.n_steps


@kernel
def block_cycle(blk, P, St, In, Out):
    """Advance the L networks of block ``blk`` by one cycle of ``n_steps`` grid steps.

    Each network keeps its own cycle (a run that waits is not stepped), so its grid steps are
    ``cycles[g] n_steps + j``. The block's networks must agree on that base modulo 2 and modulo
    ``d_steps`` (always true when ``n_steps`` is even and a multiple of ``d_steps``, which the
    caller checks): the synaptic ring slot and the parity of the source hash are shared by the
    block, everything else (source streams, the subtract block's ring) is per network.
    """
    # ---- once per cycle: every array out of the NamedTuples, the per-lane values, the sources
    L = P.lanes
    n_s, n_a, n_r = P.n_s, P.n_a, P.n_r
    n_pre = 2 * n_s
    n_post = 2 * n_a
    up0 = n_pre
    rw0 = n_pre + n_post
    n_iaf = rw0 + 2 * n_r
    d = P.d_steps
    n_steps = P.n_steps
    two_ch = P.two_ch
    tab = P.tab
    nprm, type_lo, type_hi = P.nprm, P.type_lo, P.type_hi
    pop_lo, pop_w = P.pop_lo, P.pop_w
    neuron_of, lane_of = P.neuron_of, P.lane_of
    stick_prm, stick_conn, stick_w = P.stick_prm, P.stick_conn, P.stick_w
    conductances = stick_conductances(stick_conn)
    w_min = P.syn_prm[W_MIN]
    w_max = P.syn_prm[W_MAX]
    inv_tau_n = P.syn_prm[INV_TAU_N]
    b_inc = P.syn_prm[B_INC]
    flush_each, trig_steps, zero_every = P.flush_each, P.trig_steps, P.zero_every
    x_wta = P.w_wta
    ch_wta = 0 if (x_wta >= 0.0 or not two_ch) else 1
    S = St.S[blk]
    ring = St.ring[blk]
    sv, sring, scount = St.sv, St.sring, St.scount
    kplus, kminus = St.kplus, St.kminus
    w, ct = St.w, St.ct
    pring, pcount, dring = St.pring, St.pcount, St.dring
    in_steps = In.in_steps
    nspk, rec, rec_spk = Out.nspk, Out.rec, Out.rec_spk
    r_stick = sring.shape[1]
    do_rec = rec.shape[1] > 0
    g_lo = blk * L
    n_vt_syn = n_a * n_pre
    wf = w.reshape(w.size)  # flat views of every network's synapses
    ctf = ct.reshape(ct.size)

    lanes = cycle_lanes(St, In, Out, g_lo, L, n_steps, r_stick)
    a_vt, a_f, nt, dsum, got, cnt, step_cnt, wta_list, arr_lanes, first_sign = lanes[:10]
    learn, keep_traces, step0, sslot_l = lanes[10:]
    src = cycle_sources(P, St.src_key[blk], St.src_key_big[blk], In.lam, g_lo, step0, do_rec)
    key_k, key_big_k, step0_k, zc, thr_f, thr, w_k, lam_k, pop_on, pop_on_all = src[:10]
    pop_ch, split_on, zcv, keyv, keybv, thrv, thrfv, lamv, ma, mb, split_off, n_sk = src[10:22]
    seg, seg_w = src.seg, src.seg_w
    type_on = types_on(nprm, type_lo, type_hi, L, S, ring, pop_on_all, pop_lo)
    spk, spk_w, fired, nz, w_lo, w_hi = spike_scratch(n_iaf * L, type_on, type_lo, type_hi, L)
    sspk = np.zeros(N_STICK, dtype=np.bool_)
    par0 = step0[0] & 1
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
        # ---- 1. neurons: one flat SIMD loop per type (a type at rest with no input is skipped)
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
        if fcount == zero_every:
            fcount = 0
            zero_tiny(S, two_ch)
        # ---- 2. spikes of the step (ascending k = i L + lane: per lane, ascending neuron)
        n_fired = collect_spikes(spk_w, w_lo, w_hi, nz, fired)
        trig = False
        if flush_each:
            # (a counter, not (j + 1) % trig_steps: a 64-bit division costs ~40-90 cycles)
            tcount += 1
            trig = tcount == trig_steps
            if trig:
                tcount = 0
        # ---- 3. volume transmitters, every lane
        vt_step(tab, b_inc, inv_tau_n, dring, g_lo, L, j, slot, a_vt, nt, dsum, got)
        n_arr = 0
        for lane in range(L):
            g = g_lo + lane
            # ---- 4. STICK subtract block (the test for pending input stays here: a call that
            # can allocate costs ~80 cycles even when it returns at once)
            sslot = sslot_l[lane]
            if (conductances or scount[g, sslot] != 0 or in_steps[g, 0, 0] == j
                    or in_steps[g, 0, 1] == j or in_steps[g, 1, 0] == j or in_steps[g, 1, 1] == j):
                sg = stick_step(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w,
                                 conductances, g, j, sslot, sspk, nspk, n_iaf, do_rec, rec_spk)
                if sg != 0 and first_sign[lane] == 0:
                    first_sign[lane] = sg
            # ---- 5. b != 0: NEST clips every synapse at each trigger and dopamine arrival
            if flush_each and learn[lane]:
                base = g * 2 * n_vt_syn
                if trig or got[0, lane]:
                    integrate_vt(wf, ctf, base, n_vt_syn, 0, lane, a_vt, a_f, w_min, w_max)
                if trig or got[1, lane]:
                    integrate_vt(wf, ctf, base + n_vt_syn, n_vt_syn, 1, lane, a_vt, a_f, w_min,
                                  w_max)
            # ---- 6. post spikes arriving at the synapses (emitted d earlier)
            if pcount[g, slot] > 0:
                arr_lanes[n_arr] = lane
                n_arr += 1
                post_arrivals(wf, ctf, kplus, pring, pcount, g, slot, n_pre, n_a,
                               a_vt[0, lane] - a_f[0, lane], a_vt[1, lane] - a_f[1, lane],
                               tab[j, FAC], learn[lane], w_min, w_max)
        # ---- 7. pre spikes at T_j; action and reward spike counts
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
                if keep_traces[lane]:
                    pre_spike(w, ct, kminus, ring, slot, g, i, lane, L, up0, n_a,
                               a_vt[0, lane] - a_f[0, lane], a_vt[1, lane] - a_f[1, lane],
                               tab[j, DEP], learn[lane], w_min, w_max, two_ch)
                else:
                    transmit(w, ring, slot, g, i, lane, L, up0, n_post, two_ch)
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
        # ---- 8. traces after use; the new post spikes take the arrivals' slot (none where the
        # traces are not kept: then no post spike is queued for phase 6 either)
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
            if not keep_traces[lane]:
                continue
            if i < n_pre:
                kplus[g, i] += tab[j, EXP_P_PLUS]
            elif i < rw0:
                pring[g, slot, pcount[g, slot]] = i - up0
                pcount[g, slot] += 1
        # ---- 9. winner-take-all, the (lane, side) pairs that spiked in this step
        for a in range(n_wta):
            lane = wta_list[a] >> 1
            side = wta_list[a] & 1
            c = step_cnt[lane, side]
            cnt[lane, side] += c
            step_cnt[lane, side] = 0
            x = c * x_wta
            lo = (up0 + n_a if side == 0 else up0) * L + lane
            for q in range(n_a):
                ring[slot, ch_wta, lo + q * L] += x
        # ---- 10. Poisson sources
        hash_now = (gs & 1) == 0 or j == 0
        shift = S32 if (gs & 1) == 0 else S0
        if split_on:
            ch = pop_ch[0]
            if hash_now:
                source_hash(zcv, keyv, 0, n_sk, gs)
            if source_pop_split(zcv, thrv, pop_w[0], ring, slot, ch, ma, mb, split_off, n_sk,
                                 shift):
                source_fix_split(zcv, keybv, thrfv, pop_w[0], lamv, ring, slot, ch, ma, mb,
                                  split_off, n_sk, gs, step0_k, j)
        for r in range(seg.shape[0]):  # runs of drawn populations (sources.source_runs)
            lo = seg[r, 0]
            hi = seg[r, 1]
            ch = seg[r, 2]
            if hash_now:
                source_hash(zc, key_k, lo, hi, gs)
            if do_rec:
                source_record(zc, key_big_k, lam_k, w_k, ring, slot, ch, rec, lo, hi, gs, j, g_lo,
                               lane_of, neuron_of, step0_k)
            elif source_pop(zc, thr, seg_w[r], ring, slot, ch, lo, hi, shift):
                source_fix(zc, key_big_k, thr_f, w_k, lam_k, ring, slot, ch, lo, hi, gs, step0_k,
                            j)
    # ---- end of cycle
    cycle_end(P, St, Out, S, wf, ctf, lanes, g_lo)


@kernel(parallel=True)
def run_cycle(P, St, In, Out):
    """Every block's cycle, blocks spread over the numba threads (``prange``)."""
    for blk in prange(St.S.shape[0]):
        if In.block_on[blk]:
            block_cycle(blk, P, St, In, Out)


@kernel
def run_cycle_serial(P, St, In, Out):
    """:func:`run_cycle` on the calling thread (few blocks: no wait for other threads). A second
    function, not ``run_cycle`` compiled twice: numba's cache would file both under one name."""
    for blk in range(St.S.shape[0]):
        if In.block_on[blk]:
            block_cycle(blk, P, St, In, Out)
