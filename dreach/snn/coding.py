"""The per-joint network's numbers from its spec: NEST's iaf_psc_exp propagators, the subtract
block's V-synapses, the interval code of an angle (steps between two spikes) and the decode of a
cycle's spike counts into Δθ (paper eq. 1)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..spec import NetworkSpec, NeuronSpec
from . import kernels as K


class StepResult(NamedTuple):
    """What one control cycle returns (arrays shaped (n_batch, n_joints[, 2]))."""

    s_up: np.ndarray
    s_down: np.ndarray
    delta_deg: np.ndarray
    sign: np.ndarray
    dopamine: np.ndarray


def decode(net: NetworkSpec, n_batch: int, n_joints: int, s_up, s_down, sign, dopa) -> StepResult:
    """The cycle's result from flat per-network counts: dtheta = gain * (S_up - S_down) (eq. 1)."""
    shape = (n_batch, n_joints)
    s_up, s_down = s_up.reshape(shape), s_down.reshape(shape)
    delta = net.gain_deg_per_spike * (s_up - s_down).astype(np.float64)
    return StepResult(s_up, s_down, delta, sign.reshape(shape).astype(np.int8),
                      dopa.reshape(n_batch, n_joints, 2))


def iaf_propagators(nrn: NeuronSpec, h: float) -> tuple[np.ndarray, int]:
    """NEST iaf_psc_exp propagators [P22, P21ex, P21in, P11ex, P11in, P20 I_e, theta, V_reset]."""
    p22 = math.exp(-h / nrn.tau_m_ms)

    def p21(tau_syn: float) -> float:
        # NEST's IAFPropagatorExp::evaluate with the tau_m == tau_syn fallback
        if tau_syn == nrn.tau_m_ms:
            return h / nrn.c_m_pf * math.exp(-h / nrn.tau_m_ms)
        inv_beta = (nrn.tau_m_ms - tau_syn) / (tau_syn * nrn.tau_m_ms)
        gamma = tau_syn * nrn.tau_m_ms / (nrn.tau_m_ms - tau_syn) / nrn.c_m_pf
        val = gamma * math.exp(-h / tau_syn) * math.expm1(h * inv_beta)
        if math.isfinite(val) and val > 0 and abs(val) >= np.finfo(float).tiny:
            return val
        return h / nrn.c_m_pf * math.exp(-h / nrn.tau_m_ms)

    p20 = nrn.tau_m_ms / nrn.c_m_pf * (1.0 - p22)
    row = np.array([
        p22, p21(nrn.tau_syn_ex_ms), p21(nrn.tau_syn_in_ms), math.exp(-h / nrn.tau_syn_ex_ms),
        math.exp(-h / nrn.tau_syn_in_ms), p20 * nrn.i_e_pa, nrn.v_th_mv - nrn.e_l_mv,
        nrn.v_reset_mv - nrn.e_l_mv,
    ])
    return row, int(round(nrn.t_ref_ms / h))


def stick_wiring(net: NetworkSpec) -> tuple[np.ndarray, np.ndarray]:
    """The subtract block's V-synapses as (n, 4) [pre, post, delay_steps, channel] and weights."""
    s, h = net.subtract, net.resolution_ms
    we, wi = s.v_t_mv, -s.v_t_mv
    ts, tn, tmin = s.t_syn_ms, s.t_neu_ms, s.t_min_ms
    d = 3 * ts + 2 * tn
    a1, a2, s1, s2, b1, b2, op, om, z = range(9)
    table = [
        (a1, s1, 0.5 * we, ts), (a2, s2, 0.5 * we, ts),
        (s1, b1, we, ts), (s1, b2, wi, ts), (s1, op, we, tmin + d), (s1, om, we, d),
        (s1, z, 0.5 * we, tn), (s1, z, 0.5 * wi, 2 * tn),
        (s2, b2, we, ts), (s2, b1, wi, ts), (s2, om, we, tmin + d), (s2, op, we, d),
        (s2, z, 0.5 * we, tn), (s2, z, 0.5 * wi, 2 * tn),
        (z, z, we, tn), (z, b2, wi, tn), (z, om, 2 * wi, tn),
        (b1, op, 2 * wi, ts), (b2, om, 2 * wi, ts), (op, b2, 0.5 * we, ts), (om, b1, 0.5 * we, ts),
    ]
    conn = np.array([(a, b, max(1, int(round(dl / h))), K.CH_V) for a, b, _, dl in table],
                    dtype=np.int64)
    return conn, np.array([x[2] for x in table])


def output_magnitude(in_steps: np.ndarray) -> np.ndarray:
    """(G,) magnitude the subtract block outputs for these inputs, in grid steps: the interval
    between its two output spikes is T_min + |n1 - n2| steps (exact on the grid,
    ``docs/models.md``; the engine's recorded output spikes are checked against it in
    tests/snn/test_graded.py)."""
    return np.abs(in_steps[:, 0, 1] - in_steps[:, 1, 1]).astype(np.int64)


def encode_steps(net: NetworkSpec, angle_deg: np.ndarray) -> np.ndarray:
    """Grid steps between the two interval-code spikes: round((T_min + x T_cod) / h)."""
    s = net.subtract
    x = np.clip((angle_deg - s.angle_min_deg) / (s.angle_max_deg - s.angle_min_deg), 0.0, 1.0)
    return np.rint((s.t_min_ms + x * s.t_cod_ms) / net.resolution_ms).astype(np.int64)


def encode_fine_steps(net: NetworkSpec, angle_deg: np.ndarray) -> np.ndarray:
    """The fine block's interval code: round((T_min + x T_cod) / h) with x the angle's place in
    its ``fine_range_deg`` (the angle modulo the range, from ``angle_min_deg``; the engine computes
    it in one compiled call, ``kernels.fine_input_steps``, tested equal)."""
    s = net.subtract
    x = np.mod(angle_deg - s.angle_min_deg, s.fine_range_deg) / s.fine_range_deg
    return np.rint((s.t_min_ms + x * s.t_cod_ms) / net.resolution_ms).astype(np.int64)


def combine_fine(coarse_deg: np.ndarray, coarse_sign: np.ndarray, fine_raw_deg: np.ndarray,
                 fine_sign: np.ndarray, fine_range_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(|delta| in deg, sign) the state drive follows with two blocks: the coarse block's reading,
    or near the target (coarse |delta| <= fine_range / 4) the fine block's. The fine block sees
    the angles modulo its range, so a reading above half the range means angle and target lie on
    either side of a wrap: the difference is then range - reading, of the opposite sign."""
    out_deg = np.empty(np.shape(coarse_deg))
    out_sign = np.empty(np.shape(coarse_deg), dtype=np.int64)
    K.combine_arrays(np.ascontiguousarray(coarse_deg, dtype=np.float64),
                     np.ascontiguousarray(coarse_sign, dtype=np.int64),
                     np.ascontiguousarray(fine_raw_deg, dtype=np.float64),
                     np.ascontiguousarray(fine_sign, dtype=np.int64), float(fine_range_deg),
                     out_deg, out_sign)
    return out_deg, out_sign


def pathway_means(weights: np.ndarray) -> np.ndarray:
    """Mean weight of each sensory->action pathway, (B, J, 4) as (smaller->up, smaller->down,
    greater->up, greater->down), from ``weights`` (B, J, 2 N_s, 2 N_a) [pre: smaller, greater;
    post: up, down]."""
    b, j, n_pre, n_post = weights.shape
    w = weights.reshape(b, j, 2, n_pre // 2, 2, n_post // 2)
    return w.mean(axis=(3, 5)).reshape(b, j, 4)
