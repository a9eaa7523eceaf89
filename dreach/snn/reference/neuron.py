"""NEST's iaf_psc_exp in plain Python: the exact propagators and one neuron's trace, in NEST's
order of operations (docs/models.md)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .grid import (
    IAF_PSC_EXP_DEFAULTS,
    ReferenceInputError,
    delay_grid_steps,
    grid_ms,
    grid_tics,
    merged_params,
    to_grid_steps,
)


def _propagator_32(tau_syn: float, tau_m: float, c_m: float, h: float) -> float:
    """NEST's IAFPropagatorExp::evaluate(h): the I_syn -> V_m propagator, singular case included."""
    inv_beta = (tau_m - tau_syn) / (tau_syn * tau_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.float64(tau_syn * tau_m) / np.float64(tau_m - tau_syn)  # inf if tau_m == tau_syn
    gamma = float(beta) / c_m
    p32 = gamma * math.exp(-h / tau_syn) * math.expm1(h * inv_beta)
    if math.isfinite(p32) and p32 > 0 and abs(p32) >= np.finfo(float).tiny:
        return p32
    return h / c_m * math.exp(-h / tau_m)


def iaf_psc_exp_propagators(
    params: Mapping[str, float] | None = None, resolution_ms: float = 0.1
) -> dict:
    """The exact-integration propagators NEST's iaf_psc_exp computes in pre_run_hook().

    Returns a dict with P11ex, P11in (synaptic current decay), P22 (membrane decay), P21ex, P21in
    (current -> voltage, via IAFPropagatorExp with its tau_m == tau_syn fallback h/C e^{-h/tau_m}),
    P20 (constant current -> voltage) and refractory_steps.
    """
    p = merged_params(IAF_PSC_EXP_DEFAULTS, params, "iaf_psc_exp")
    _check_iaf(p)
    h = resolution_ms
    p22 = math.exp(-h / p["tau_m"])
    return {
        "P11ex": math.exp(-h / p["tau_syn_ex"]),
        "P11in": math.exp(-h / p["tau_syn_in"]),
        "P22": p22,
        "P21ex": _propagator_32(p["tau_syn_ex"], p["tau_m"], p["C_m"], h),
        "P21in": _propagator_32(p["tau_syn_in"], p["tau_m"], p["C_m"], h),
        "P20": p["tau_m"] / p["C_m"] * (1.0 - p22),
        "refractory_steps": int(round(p["t_ref"] / h)),
    }


def _check_iaf(p: Mapping[str, float]) -> None:
    if p["V_reset"] >= p["V_th"]:
        raise ReferenceInputError("iaf_psc_exp: V_reset must be smaller than V_th")
    if p["C_m"] <= 0:
        raise ReferenceInputError("iaf_psc_exp: C_m must be > 0")
    if min(p["tau_m"], p["tau_syn_ex"], p["tau_syn_in"]) <= 0:
        raise ReferenceInputError("iaf_psc_exp: tau_m, tau_syn_ex and tau_syn_in must be > 0")
    if p["t_ref"] < 0:
        raise ReferenceInputError("iaf_psc_exp: t_ref must be >= 0")


def neuron_trace(
    spike_times_ms: Sequence[float],
    weights_pa: Sequence[float],
    t_stop_ms: float,
    params: Mapping[str, float] | None = None,
    resolution_ms: float = 0.1,
    delay_ms: float = 1.0,
) -> dict:
    """Membrane trace of one NEST iaf_psc_exp driven by weighted input spikes.

    Models `spike_generator(spike_times, spike_weights) -> iaf_psc_exp` with a connection delay of
    `delay_ms` and a multimeter recording V_m every step, run by `nest.Simulate(t_stop_ms)`.

    Args:
        spike_times_ms: (n,) times of the generator spikes, on the grid; the input reaches the
            neuron at t + delay_ms (the current jumps in the step ending then; V follows a step
            later).
        weights_pa: (n,) PSC amplitudes; weight >= 0 goes to the excitatory current, < 0 inhibitory.
        t_stop_ms: simulated time (a multiple of resolution_ms).
        params: NEST parameter names (C_m, tau_m, E_L, V_th, V_reset, t_ref, tau_syn_ex, tau_syn_in,
            I_e, initial V_m); NEST defaults where absent.
        resolution_ms: simulation step h.
        delay_ms: connection delay (NEST default 1.0 ms).

    Returns:
        dict with `times_ms` (n_steps,) step ends h, 2h, ... as NEST's multimeter reports them,
        `v_m` (n_steps,) in mV at those times, `spike_times_ms` (k,) output spike times (step ends).
    """
    p = merged_params(IAF_PSC_EXP_DEFAULTS, params, "iaf_psc_exp")
    prop = iaf_psc_exp_propagators(params, resolution_ms)
    tics = grid_tics(resolution_ms)
    n_steps = int(to_grid_steps([t_stop_ms], resolution_ms, "t_stop_ms")[0])
    in_steps = to_grid_steps(spike_times_ms, resolution_ms, "spike_times_ms")
    w = np.asarray(weights_pa, dtype=float).reshape(-1)
    if w.shape != in_steps.shape:
        raise ReferenceInputError("weights_pa must have one weight per spike time")
    d = delay_grid_steps(delay_ms, resolution_ms, "delay_ms")

    # Buffers indexed by the step in which an input takes effect (step s covers (s-1)h .. s h).
    ex_in = np.zeros(n_steps + 1)
    in_in = np.zeros(n_steps + 1)
    for s, wk in zip(in_steps + d, w):
        if 1 <= s <= n_steps:
            if wk >= 0.0:
                ex_in[s] += wk
            else:
                in_in[s] += wk

    e_l = p["E_L"]
    theta = p["V_th"] - e_l  # NEST stores voltages relative to E_L
    v_reset = p["V_reset"] - e_l
    v = p["V_m"] - e_l
    i_ex = i_in = 0.0
    r_ref = 0
    v_out = np.empty(n_steps)
    spikes: list[float] = []
    for s in range(1, n_steps + 1):
        # 1. membrane update with the currents of the previous step (skipped while refractory)
        if r_ref == 0:
            v = (
                v * prop["P22"]
                + i_ex * prop["P21ex"]
                + i_in * prop["P21in"]
                + p["I_e"] * prop["P20"]
            )
        else:
            r_ref -= 1
        # 2. synaptic currents decay, 3. inputs arriving in this step are added
        i_ex *= prop["P11ex"]
        i_in *= prop["P11in"]
        i_ex += ex_in[s]
        i_in += in_in[s]
        # 4. threshold: spike stamped at the step end, reset, refractory counter
        if v >= theta:
            r_ref = prop["refractory_steps"]
            v = v_reset
            spikes.append(grid_ms(s, tics))
        v_out[s - 1] = v + e_l
    times = np.array([grid_ms(s, tics) for s in range(1, n_steps + 1)])
    return {"times_ms": times, "v_m": v_out, "spike_times_ms": np.array(spikes)}


