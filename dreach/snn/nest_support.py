"""What the NEST backend computes outside NEST: neuron parameters in NEST's names, synapse values
read and set, NEST's own dopamine trace between updates (for frozen networks), and the subtract
block's output read from a cycle's spikes."""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import DreachError
from ..jit import kernel
from ..spec import NeuronSpec


def iaf_params(nrn: NeuronSpec) -> dict:
    return {
        "C_m": nrn.c_m_pf, "tau_m": nrn.tau_m_ms, "E_L": nrn.e_l_mv, "V_th": nrn.v_th_mv,
        "V_reset": nrn.v_reset_mv, "t_ref": nrn.t_ref_ms, "tau_syn_ex": nrn.tau_syn_ex_ms,
        "tau_syn_in": nrn.tau_syn_in_ms, "I_e": nrn.i_e_pa, "V_m": nrn.e_l_mv,
    }


def syn_values(conns, key: str) -> np.ndarray:
    """``conns.get(key)`` as an array. SynapseCollection.get and .set first query the whole
    kernel status, whose cost grows with the simulated time (~0.1 s after 300 cycles here);
    the low-level call they wrap does not."""
    # deferred: nest is optional (the package works without it); it loads when a NEST engine is used
    from nest import nestkernel_api

    return np.array([st[key] for st in nestkernel_api.llapi_get_connection_status(conns._datum)])


def syn_set(conns, params) -> None:
    """``conns.set(params)`` (one dict for all, or one per connection) without that query."""
    # deferred: nest is optional (the package works without it); it loads when a NEST engine is used
    from nest import nestkernel_api

    nestkernel_api.llapi_set_connection_status(conns._datum, params)


@kernel
def vt_step_means(n0, arr, decay, inv_tau_n, n_steps):
    """Each VT's n after every step of the cycle (decay, then arrivals / tau_n); (n_end, mean)."""
    n_end = np.empty_like(n0)
    mean = np.empty_like(n0)
    for g in range(n0.shape[0]):
        for v in range(2):
            x = n0[g, v]
            acc = 0.0
            for j in range(n_steps):
                x = x * decay + arr[g, v, j] * inv_tau_n
                acc += x
            n_end[g, v] = x
            mean[g, v] = acc / n_steps
    return n_end, mean


def nest_dopamine_trace(n0: np.ndarray, arrivals: np.ndarray, first_step: int, trig_steps: int,
                        tau_n_ms: float, tics_per_step: int, ms_per_tic: float) -> np.ndarray:
    """The n of NEST's stdp_dopamine_synapse at the end of a cycle, from n0 at its start.

    ``arrivals[..., j]`` is the dopamine multiplicity reaching the VT at the end of step j of the
    cycle (global step ``first_step + j + 1``); the VT triggers its synapses every ``trig_steps``.
    NEST's sequence, with times in ms as NEST computes them (tics * ms_per_tic): per spike at s
    after the previous spike or trigger p, ``n <- n exp((p - s)/tau_n) + m/tau_n``; per trigger
    at T, ``n <- n exp((p - T)/tau_n)``. Every synapse of a VT holds this same n.
    """
    n = np.array(n0, dtype=np.float64, copy=True)
    flat_n = n.reshape(-1)
    flat_a = arrivals.reshape(flat_n.size, arrivals.shape[-1])
    n_steps = arrivals.shape[-1]
    if n_steps % trig_steps:
        raise DreachError(f"NEST backend: {n_steps} steps per cycle are not a whole number of "
                          f"volume-transmitter intervals ({trig_steps} steps)")
    n_int = n_steps // trig_steps
    hits = flat_a.reshape(flat_n.size, n_int, trig_steps) != 0

    def ms(step: int) -> float:
        return float(step * tics_per_step) * ms_per_tic

    any_hit = hits.any(axis=(0, 2))
    for k in range(n_int):
        lo = k * trig_steps
        t_prev, t_trig = ms(first_step + lo), ms(first_step + lo + trig_steps)
        quiet = math.exp((t_prev - t_trig) / tau_n_ms)
        if not any_hit[k]:
            flat_n *= quiet
            continue
        rows = hits[:, k].any(axis=1)
        flat_n[~rows] *= quiet
        for r in np.flatnonzero(rows):
            x, p = float(flat_n[r]), t_prev
            for j in np.flatnonzero(hits[r, k]):
                s = ms(first_step + lo + int(j) + 1)
                x = x * math.exp((p - s) / tau_n_ms) + float(flat_a[r, lo + j]) / tau_n_ms
                p = s
            flat_n[r] = x * math.exp((p - t_trig) / tau_n_ms)
    return n


def block_output(gg, ii, times, loc_plus: int, loc_minus: int, n_networks: int, mag: np.ndarray,
                  h: float, t_min_steps: int) -> np.ndarray:
    """(G,) sign of a subtract block's first output spike per network (output+ wins a tie, the
    engine's order; 0: none) from its spikes (network ``gg``, local index ``ii``, ``times``);
    writes the magnitude (interval between the answering output's two spikes - T_min, in steps)
    into ``mag`` where it answered."""
    first = np.full((2, n_networks), np.inf)
    for k, loc in enumerate((loc_plus, loc_minus)):
        m = ii == loc
        np.minimum.at(first[k], gg[m], times[m])
    sign = np.where(np.isfinite(first[0]) & (first[0] <= first[1]), 1,
                    np.where(np.isfinite(first[1]) & (first[1] < first[0]), -1, 0))
    for g in np.flatnonzero(sign != 0):
        t = np.sort(times[(gg == g) & (ii == (loc_plus if sign[g] > 0 else loc_minus))])
        if t.size >= 2:
            mag[g] = int(round((t[1] - t[0]) / h)) - t_min_steps
    return sign


