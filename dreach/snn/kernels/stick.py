"""Phase 4 of a step (:mod:`.cycle`): the STICK subtract block of one network.

STICK (no leak): ``V <- V + h/tau_m g_e + gate g_f tau_f/tau_m (1 - e^{-h/tau_f})``,
``g_f <- g_f e^{-h/tau_f}``; then V/g_e/g_f/gate arrivals; ``V >= V_t`` -> spike, all reset to 0.
"""

from __future__ import annotations

import numpy as np

from ...jit import kernel
from .layout import CH_GATE, CH_GE, CH_GF, CH_V, DECAY_F, H_OVER_TAU_M, N_STICK, OUT_MINUS, OUT_PLUS, P_F, V_T


@kernel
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


@kernel
def stick_step(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w, conductances, g, j,
                sslot, sspk, nspk, n_iaf, do_rec, rec_spk):
    """Phase 4 for network g: the subtract block (skipped while nothing is pending and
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


@kernel
def stick_conductances(stick_conn):
    """Whether the wiring has a g_e or g_f synapse (without, an idle block stays idle)."""
    for e in range(stick_conn.shape[0]):
        if stick_conn[e, 3] == CH_GE or stick_conn[e, 3] == CH_GF:
            return True
    return False


@kernel
def stick_v_only(stick_conn):
    """Whether every synapse of the wiring is a V-synapse (then the block has no state but V)."""
    for e in range(stick_conn.shape[0]):
        if stick_conn[e, 3] != CH_V:
            return False
    return True


@kernel
def _block_events(sv, sring, scount, in_steps, v_t, stick_conn, stick_w, g, step0, n_steps,
                  pend, sspk, nspk):
    """One cycle of network g's block when it has V-synapses only (:func:`stick_v_only`):
    stepped only at the grid steps with something pending (its inputs' arrival steps and the
    ring's entries, left by the last cycle or queued by a spike of this one), where phase 4
    would add the arrivals to V, spike at V >= V_t and reset; at every other step (no input, g_e =
    g_f = gate = 0) its step is the identity. Returns the sign of the first output spike (0:
    none); ``pend`` is scratch."""
    r_stick = sring.shape[1]
    n = 0
    for k in range(2):
        for i in range(2):
            pend[n] = in_steps[g, k, i]
            n += 1
    s0 = step0 % r_stick
    for j in range(r_stick):  # arrivals queued by the last cycle
        slot = s0 + j
        if slot >= r_stick:
            slot -= r_stick
        if scount[g, slot] != 0:
            pend[n] = j
            n += 1
    sign = 0
    while True:
        j = n_steps
        for m in range(n):
            if 0 <= pend[m] < j:
                j = pend[m]
        if j == n_steps:
            return sign
        q = 0  # drop step j (and the steps done) from the list
        for m in range(n):
            if pend[m] > j:
                pend[q] = pend[m]
                q += 1
        n = q
        slot = (step0 + j) % r_stick
        for k in range(2):
            if in_steps[g, k, 0] == j or in_steps[g, k, 1] == j:
                sring[g, slot, CH_V, k] += v_t
        scount[g, slot] = 0
        any_s = False
        for k in range(N_STICK):
            v = sv[g, 0, k] + sring[g, slot, CH_V, k]
            sring[g, slot, CH_V, k] = 0.0
            fired = v >= v_t
            sspk[k] = fired
            if fired:
                v = 0.0
                any_s = True
                nspk[g, k] += 1
            sv[g, 0, k] = v
        if not any_s:
            continue
        for e in range(stick_conn.shape[0]):
            if sspk[stick_conn[e, 0]]:
                ts = slot + stick_conn[e, 2]
                if ts >= r_stick:
                    ts -= r_stick
                sring[g, ts, CH_V, stick_conn[e, 1]] += stick_w[e]
                scount[g, ts] += 1
                t = j + stick_conn[e, 2]
                if t < n_steps:  # (each step once: at most r_stick + 4 are ever pending)
                    dup = False
                    for m in range(n):
                        if pend[m] == t:
                            dup = True
                            break
                    if not dup:
                        pend[n] = t
                        n += 1
        if sign == 0:
            if sspk[OUT_PLUS]:
                sign = 1
            elif sspk[OUT_MINUS]:
                sign = -1


@kernel
def stick_block_cycle(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w, on, step0,
                      n_steps, sign, nspk):
    """One cycle of ``n_steps`` grid steps of a subtract block per network ``g`` with ``on[g]``,
    outside the main kernel (a second block, whose output only latches the state drive's sign and
    magnitude after the cycle, as the first block's does): the same step, ring and wiring as phase
    4, the ring slot of step j being ``(step0[g] + j) % r_stick``. Writes ``sign[g]`` (the sign of
    its first output spike, 0 if none) and adds its spikes to ``nspk[g]`` (G, N_STICK)."""
    r_stick = sring.shape[1]
    sspk = np.zeros(N_STICK, dtype=np.bool_)
    rec = np.zeros((1, 1, 1), dtype=np.bool_)
    conductances = stick_conductances(stick_conn)
    v_only = stick_v_only(stick_conn)
    pend = np.empty(4 + 2 * r_stick, dtype=np.int64)
    for g in range(sv.shape[0]):
        sign[g] = 0
        if not on[g]:
            continue
        if v_only:
            sign[g] = _block_events(sv, sring, scount, in_steps, stick_prm[V_T], stick_conn,
                                    stick_w, g, step0[g], n_steps, pend, sspk, nspk)
            continue
        sslot = step0[g] % r_stick
        for j in range(n_steps):
            sg = stick_step(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w,
                             conductances, g, j, sslot, sspk, nspk, 0, False, rec)
            if sg != 0 and sign[g] == 0:
                sign[g] = sg
            sslot += 1
            if sslot == r_stick:
                sslot = 0


@kernel
def combine_one(coarse_deg, coarse_sign, fine_raw_deg, fine_sign, fine_range_deg):
    """(|delta| in deg, sign) the state drive follows with two blocks (see
    :func:`dreach.snn.network.combine_fine`)."""
    if fine_raw_deg > 0.5 * fine_range_deg:  # angle and target on either side of a wrap
        fine_deg = fine_range_deg - fine_raw_deg
        fine_sign = -fine_sign
    else:
        fine_deg = fine_raw_deg
    if coarse_deg <= 0.25 * fine_range_deg:
        return fine_deg, fine_sign
    return coarse_deg, coarse_sign


@kernel
def combine_arrays(coarse_deg, coarse_sign, fine_raw_deg, fine_sign, fine_range_deg, out_deg,
                   out_sign):
    """:func:`combine_one` for every network."""
    for g in range(coarse_deg.shape[0]):
        out_deg[g], out_sign[g] = combine_one(coarse_deg[g], coarse_sign[g], fine_raw_deg[g],
                                              fine_sign[g], fine_range_deg)


@kernel
def fine_cycle(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w, on, step0, n_steps,
               out_sign, mag_latched, coarse_sign, fine_mag, fine_sign, delta_deg, sign_latched,
               deg_per_step, deg_per_step_fine, fine_range_deg, nspk):
    """The fine block's cycle for every network ``on`` (:func:`stick_block_cycle`), then, where
    each block answered, its sign and magnitude latched (the coarse block's from ``out_sign``,
    the main kernel's output), and the |delta| and sign the drive follows (:func:`combine_one`)."""
    sign = np.zeros(on.shape[0], dtype=np.int64)
    stick_block_cycle(sv, sring, scount, in_steps, stick_prm, stick_conn, stick_w, on, step0,
                      n_steps, sign, nspk)
    for g in range(on.shape[0]):
        if not on[g]:
            continue
        if out_sign[g] != 0:
            coarse_sign[g] = out_sign[g]
        if sign[g] != 0:
            fine_sign[g] = sign[g]
            fine_mag[g] = abs(in_steps[g, 0, 1] - in_steps[g, 1, 1])
        delta_deg[g], sign_latched[g] = combine_one(
            mag_latched[g] * deg_per_step, coarse_sign[g], fine_mag[g] * deg_per_step_fine,
            fine_sign[g], fine_range_deg)


@kernel
def fine_input_steps(angle_deg, target_deg, angle_min_deg, fine_range_deg, t_min_ms, t_cod_ms, h,
                     d_steps, out):
    """(G, 2, 2) arrival steps of the fine block's input kicks (input1 = angle, input2 = target):
    the first at ``d_steps``, the second ``round((T_min + x T_cod) / h)`` steps later, x the
    angle's place in ``fine_range_deg`` (``network.encode_fine_steps``, in one call)."""
    for g in range(angle_deg.shape[0]):
        for k in range(2):
            a = angle_deg[g] if k == 0 else target_deg[g]
            x = np.mod(a - angle_min_deg, fine_range_deg) / fine_range_deg
            out[g, k, 0] = d_steps
            out[g, k, 1] = d_steps + np.int64(np.rint((t_min_ms + x * t_cod_ms) / h))
