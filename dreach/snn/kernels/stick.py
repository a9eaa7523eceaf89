"""Phase 4 of a step (:mod:`.cycle`): the STICK subtract block of one network.

STICK (no leak): ``V <- V + h/tau_m g_e + gate g_f tau_f/tau_m (1 - e^{-h/tau_f})``,
``g_f <- g_f e^{-h/tau_f}``; then V/g_e/g_f/gate arrivals; ``V >= V_t`` -> spike, all reset to 0.
"""

from __future__ import annotations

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
