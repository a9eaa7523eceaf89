"""Plain-Python references (NEST iaf_psc_exp, stdp_dopamine_synapse, STICK) to check the engine.

Speed does not matter here: every function is a readable loop that follows NEST 3.10's own order of
operations (see docs/models.md). The numba engine and the NEST backend are tested against these.
One module of ~750 lines on purpose: it is the checking side, read beside NEST's sources, and its
three models share the grid, delay and parameter helpers at its top.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from dreach.exceptions import DreachError

__all__ = [
    "IAF_PSC_EXP_DEFAULTS",
    "STDP_DOPAMINE_DEFAULTS",
    "STICK_DEFAULTS",
    "ReferenceInputError",
    "iaf_psc_exp_propagators",
    "neuron_trace",
    "dopamine_synapse_trace",
    "stick_neuron",
    "SUBTRACT_NEURONS",
    "subtract",
    "subtract_spikes",
    "subtract_wiring",
]

# NEST 3.10 defaults (models/iaf_psc_exp.cpp). Absolute mV: NEST keeps V_th, V_reset and V_m at
# these absolute values when only E_L is changed.
IAF_PSC_EXP_DEFAULTS: dict[str, float] = {
    "C_m": 250.0,
    "tau_m": 10.0,
    "E_L": -70.0,
    "V_th": -55.0,
    "V_reset": -70.0,
    "t_ref": 2.0,
    "tau_syn_ex": 2.0,
    "tau_syn_in": 2.0,
    "I_e": 0.0,
    "V_m": -70.0,
}

# NEST 3.10 defaults (models/stdp_dopamine_synapse.cpp); the initial weight default is 1.0.
STDP_DOPAMINE_DEFAULTS: dict[str, float] = {
    "A_plus": 1.0,
    "A_minus": 1.5,
    "tau_plus": 20.0,
    "tau_c": 1000.0,
    "tau_n": 200.0,
    "b": 0.0,
    "Wmin": 0.0,
    "Wmax": 200.0,
}

# STICK (Lagorce & Benosman 2015) as the public implementations use it; T_neu is set per call.
STICK_DEFAULTS: dict[str, float] = {
    "V_t": 10.0,
    "tau_m": 100.0,
    "tau_f": 20.0,
    "T_min": 10.0,
    "T_cod": 100.0,
    "T_syn": 1.0,
}

_MS_PER_TIC = 1.0 / 1000.0  # NEST's default tics_per_ms = 1000; Time::get_ms() = MS_PER_TIC * tics
_STDP_EPS = 1.0e-6  # NEST's ConnectionManager stdp_eps (ms); only tie-breaking on the grid


class ReferenceInputError(DreachError):
    """Inputs to a reference model that NEST would reject (off-grid times, bad parameters)."""


# --------------------------------------------------------------------------------------------------
# time grid helpers (NEST's nest::Time arithmetic)


def _tics_per_step(resolution_ms: float) -> int:
    tics = int(round(resolution_ms / _MS_PER_TIC))
    if tics <= 0 or abs(tics * _MS_PER_TIC - resolution_ms) > 1e-12:
        raise ReferenceInputError(
            f"resolution_ms={resolution_ms} must be a positive multiple of {_MS_PER_TIC} ms"
        )
    return tics


def _step_ms(step: int, tics_per_step: int) -> float:
    """The time in ms of grid step `step`, computed exactly as NEST's Time::get_ms() does."""
    return _MS_PER_TIC * (step * tics_per_step)


def _to_steps(times_ms: Sequence[float], resolution_ms: float, name: str) -> np.ndarray:
    """Grid steps of `times_ms`; raises if a time is not on the `resolution_ms` grid."""
    t = np.asarray(times_ms, dtype=float).reshape(-1)
    steps = np.rint(t / resolution_ms).astype(np.int64)
    bad = np.abs(steps * resolution_ms - t) > 1e-9 * max(1.0, float(np.max(np.abs(t), initial=0)))
    if np.any(bad):
        raise ReferenceInputError(
            f"{name}: {t[bad][0]} ms is not on the {resolution_ms} ms grid (NEST would reject it)"
        )
    return steps


def _delay_steps(delay_ms: float, resolution_ms: float, name: str) -> int:
    d = int(_to_steps([delay_ms], resolution_ms, name)[0])
    if d < 1:
        raise ReferenceInputError(
            f"{name}={delay_ms} must be at least one step ({resolution_ms} ms)"
        )
    return d


def _merged(defaults: Mapping[str, float], params: Mapping[str, float] | None, what: str) -> dict:
    p = dict(defaults)
    for key, value in (params or {}).items():
        if key not in defaults:
            raise ReferenceInputError(
                f"{what}: unknown parameter {key!r}; allowed: {', '.join(sorted(defaults))}"
            )
        p[key] = float(value)
    return p


# --------------------------------------------------------------------------------------------------
# iaf_psc_exp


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
    p = _merged(IAF_PSC_EXP_DEFAULTS, params, "iaf_psc_exp")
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
    p = _merged(IAF_PSC_EXP_DEFAULTS, params, "iaf_psc_exp")
    prop = iaf_psc_exp_propagators(params, resolution_ms)
    tics = _tics_per_step(resolution_ms)
    n_steps = int(_to_steps([t_stop_ms], resolution_ms, "t_stop_ms")[0])
    in_steps = _to_steps(spike_times_ms, resolution_ms, "spike_times_ms")
    w = np.asarray(weights_pa, dtype=float).reshape(-1)
    if w.shape != in_steps.shape:
        raise ReferenceInputError("weights_pa must have one weight per spike time")
    d = _delay_steps(delay_ms, resolution_ms, "delay_ms")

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
            spikes.append(_step_ms(s, tics))
        v_out[s - 1] = v + e_l
    times = np.array([_step_ms(s, tics) for s in range(1, n_steps + 1)])
    return {"times_ms": times, "v_m": v_out, "spike_times_ms": np.array(spikes)}


# --------------------------------------------------------------------------------------------------
# stdp_dopamine_synapse + volume_transmitter + the postsynaptic archive


class _DopamineSynapse:
    """One NEST stdp_dopamine_synapse; method names and statement order follow the C++ header."""

    def __init__(self, cp: Mapping[str, float], weight: float, delay_ms: float):
        self.cp = cp
        self.weight = weight
        self.kplus = 0.0
        self.c = 0.0
        self.n = 0.0
        self.dopa_idx = 0
        self.t_last_update = 0.0
        self.delay = delay_ms

    def _update_weight(self, c0: float, n0: float, minus_dt: float) -> None:
        cp = self.cp
        taus = (cp["tau_c"] + cp["tau_n"]) / (cp["tau_c"] * cp["tau_n"])
        self.weight = self.weight - c0 * (
            n0 / taus * math.expm1(taus * minus_dt)
            - cp["b"] * cp["tau_c"] * math.expm1(minus_dt / cp["tau_c"])
        )
        if self.weight < cp["Wmin"]:
            self.weight = cp["Wmin"]
        if self.weight > cp["Wmax"]:
            self.weight = cp["Wmax"]

    def _update_dopamine(self, dopa: list) -> None:
        minus_dt = dopa[self.dopa_idx][0] - dopa[self.dopa_idx + 1][0]
        self.dopa_idx += 1
        self.n = (
            self.n * math.exp(minus_dt / self.cp["tau_n"])
            + dopa[self.dopa_idx][1] / self.cp["tau_n"]
        )

    def _process_dopa_spikes(self, dopa: list, t0: float, t1: float) -> None:
        """Integrate w, n, c from t0 to t1, splitting at the dopamine spikes in (t0, t1]."""
        tau_n, tau_c = self.cp["tau_n"], self.cp["tau_c"]
        if len(dopa) > self.dopa_idx + 1 and t1 - dopa[self.dopa_idx + 1][0] > -_STDP_EPS:
            n0 = self.n * math.exp((dopa[self.dopa_idx][0] - t0) / tau_n)
            self._update_weight(self.c, n0, t0 - dopa[self.dopa_idx + 1][0])
            self._update_dopamine(dopa)
            while len(dopa) > self.dopa_idx + 1 and t1 - dopa[self.dopa_idx + 1][0] > -_STDP_EPS:
                cd = self.c * math.exp((t0 - dopa[self.dopa_idx][0]) / tau_c)
                self._update_weight(cd, self.n, dopa[self.dopa_idx][0] - dopa[self.dopa_idx + 1][0])
                self._update_dopamine(dopa)
            cd = self.c * math.exp((t0 - dopa[self.dopa_idx][0]) / tau_c)
            self._update_weight(cd, self.n, dopa[self.dopa_idx][0] - t1)
        else:
            n0 = self.n * math.exp((dopa[self.dopa_idx][0] - t0) / tau_n)
            self._update_weight(self.c, n0, t0 - t1)
        self.c = self.c * math.exp((t0 - t1) / tau_c)

    def _facilitation_loop(self, dopa: list, post, t_until: float, t_spike: float | None) -> float:
        """Post spikes archived in (t_last - d, t_until - d]: integrate to each, facilitate."""
        t0 = self.t_last_update
        for t_post in post.history(self.t_last_update - self.delay, t_until - self.delay):
            self._process_dopa_spikes(dopa, t0, t_post + self.delay)
            t0 = t_post + self.delay
            minus_dt = self.t_last_update - t0
            if t_spike is None or t_spike - t_post > _STDP_EPS:
                self.c += self.cp["A_plus"] * (
                    self.kplus * math.exp(minus_dt / self.cp["tau_plus"])
                )
        return t0

    def send(self, t_spike: float, dopa: list, post) -> float:
        """A presynaptic spike stamped t_spike is delivered; returns the weight it is sent with."""
        t0 = self._facilitation_loop(dopa, post, t_spike, t_spike)
        self._process_dopa_spikes(dopa, t0, t_spike)
        self.c -= self.cp["A_minus"] * post.k_value(t_spike - self.delay)
        sent_weight = self.weight
        self.kplus = (
            self.kplus * math.exp((self.t_last_update - t_spike) / self.cp["tau_plus"]) + 1.0
        )
        self.t_last_update = t_spike
        return sent_weight

    def trigger_update_weight(self, dopa: list, post, t_trig: float) -> None:
        """The volume transmitter brings w, c, n, Kplus up to t_trig (no pre spike needed)."""
        t0 = self._facilitation_loop(dopa, post, t_trig, None)
        self._process_dopa_spikes(dopa, t0, t_trig)
        self.n = self.n * math.exp((dopa[self.dopa_idx][0] - t_trig) / self.cp["tau_n"])
        self.kplus = self.kplus * math.exp((self.t_last_update - t_trig) / self.cp["tau_plus"])
        self.t_last_update = t_trig
        self.dopa_idx = 0


class _PostArchive:
    """The postsynaptic ArchivingNode: spike history with K_minus (kept whole; NEST prunes it)."""

    def __init__(self, tau_minus_ms: float):
        self.tau_minus_inv = 1.0 / tau_minus_ms
        self.kminus = 0.0
        self.last_spike = -1.0
        self.entries: list[tuple[float, float]] = []  # (t_ms, K_minus just after the spike)

    def set_spiketime(self, t_ms: float) -> None:
        self.kminus = self.kminus * math.exp((self.last_spike - t_ms) * self.tau_minus_inv) + 1.0
        self.last_spike = t_ms
        self.entries.append((t_ms, self.kminus))

    def history(self, t1: float, t2: float) -> list[float]:
        """Spike times in (t1, t2] (NEST's get_history with stdp_eps)."""
        return [t for t, _ in self.entries if t1 + _STDP_EPS <= t < t2 + _STDP_EPS]

    def k_value(self, t: float) -> float:
        """K_minus at t from the latest spike strictly before t (0 if none)."""
        for t_sp, k in reversed(self.entries):
            if t - t_sp > _STDP_EPS:
                return k * math.exp((t_sp - t) * self.tau_minus_inv)
        return 0.0


def dopamine_synapse_trace(
    pre_times_ms: Sequence[float],
    post_times_ms: Sequence[float],
    dopa_times_ms: Sequence[float],
    t_stop_ms: float,
    params: Mapping[str, float] | None = None,
    weight: float = 1.0,
    delay_ms: float = 1.0,
    tau_minus_ms: float = 20.0,
    resolution_ms: float = 0.1,
    *,
    vt_delay_ms: float = 1.0,
    min_delay_ms: float = 1.0,
    deliver_interval: int = 1,
) -> dict:
    """Weights of one NEST stdp_dopamine_synapse between two parrots, as NEST 3.10 computes them.

    Models `nest.Simulate(t_stop_ms)` of: parrot_pre --stdp_dopamine_synapse(delay_ms, receptor
    1)--> parrot_post; parrot_dopa --static(vt_delay_ms)--> volume_transmitter(deliver_interval);
    the kernel's min_delay is `min_delay_ms` (the smallest delay in the network, e.g. of the
    generator -> parrot connections). All input times are the times **at which the parrots
    spike** (a parrot driven by a spike_generator with delay D spikes at generator time + D).
    The volume transmitter registers a dopamine spike at t_dopa + vt_delay_ms. Duplicate dopamine
    times add multiplicity.

    NEST's schedule is reproduced: time runs in slices of min_delay; a presynaptic spike emitted in
    a slice is delivered (synapse `send()`: facilitation by archived post spikes, integration,
    depression by K_minus(t_pre - delay), record the weight, Kplus += 1) at the start of the next
    slice, i.e. after the volume transmitter's update at the end of the slice in which it was
    emitted (so the weight is integrated backwards from that trigger to t_pre). Every
    deliver_interval * min_delay the volume transmitter calls trigger_update_weight(), which
    integrates w, c, n, Kplus to the trigger time and clips w to [Wmin, Wmax] at each segment.

    Args:
        pre_times_ms, post_times_ms: (n,) strictly increasing parrot spike times on the grid.
        dopa_times_ms: (m,) dopamine parrot spike times on the grid.
        t_stop_ms: simulated time; pre spikes emitted in the last slice are not yet delivered.
        params: A_plus, A_minus, tau_plus, tau_c, tau_n, b, Wmin, Wmax (NEST defaults where absent).
        weight: initial weight (NEST's default 1.0).
        delay_ms: synaptic delay, treated by NEST as purely dendritic.
        tau_minus_ms: the postsynaptic neuron's tau_minus.
        resolution_ms: simulation step.
        vt_delay_ms: delay of the dopamine parrot -> volume transmitter connection.
        min_delay_ms: NEST's min_delay (<= delay_ms and vt_delay_ms).
        deliver_interval: volume transmitter trigger period in units of min_delay.

    Returns:
        dict with `pre_times_ms` (k,) the delivered pre spikes (weight_recorder `times`),
        `weights` (k,) (weight_recorder `weights`), `final_weight` (GetStatus weight after the
        Simulate), and the final `c`, `n`, `Kplus` (GetStatus of the connection).
    """
    cp = _merged(STDP_DOPAMINE_DEFAULTS, params, "stdp_dopamine_synapse")
    if cp["Wmin"] > cp["Wmax"]:
        raise ReferenceInputError("stdp_dopamine_synapse: Wmin must be <= Wmax")
    if min(cp["tau_plus"], cp["tau_c"], cp["tau_n"], tau_minus_ms) <= 0:
        raise ReferenceInputError("stdp_dopamine_synapse: time constants must be > 0")
    tics = _tics_per_step(resolution_ms)
    n_steps = int(_to_steps([t_stop_ms], resolution_ms, "t_stop_ms")[0])
    pre = _to_steps(pre_times_ms, resolution_ms, "pre_times_ms")
    post = _to_steps(post_times_ms, resolution_ms, "post_times_ms")
    d_vt = _delay_steps(vt_delay_ms, resolution_ms, "vt_delay_ms")
    dopa_arrival = _to_steps(dopa_times_ms, resolution_ms, "dopa_times_ms") + d_vt
    d_syn = _delay_steps(delay_ms, resolution_ms, "delay_ms")
    min_d = _delay_steps(min_delay_ms, resolution_ms, "min_delay_ms")
    if min_d > min(d_syn, d_vt):
        raise ReferenceInputError("min_delay_ms must be <= delay_ms and vt_delay_ms")
    if int(deliver_interval) < 1:
        raise ReferenceInputError("deliver_interval must be >= 1")
    for name, st in (("pre_times_ms", pre), ("post_times_ms", post)):
        if np.any(np.diff(st) <= 0):
            raise ReferenceInputError(
                f"{name} must be strictly increasing (one parrot spike per step)"
            )
        if st.size and st[0] < 1:
            raise ReferenceInputError(f"{name} must be > 0")
    trigger_period = int(deliver_interval) * min_d

    syn = _DopamineSynapse(cp, float(weight), _step_ms(d_syn, tics))
    archive = _PostArchive(tau_minus_ms)
    spikecounter: list[tuple[float, float]] = [(0.0, 0.0)]  # pseudo dopamine spike at t = 0
    dopa_mult: dict[int, int] = {}
    for s in dopa_arrival:
        dopa_mult[int(s)] = dopa_mult.get(int(s), 0) + 1

    rec_t: list[float] = []
    rec_w: list[float] = []
    for origin in range(0, n_steps, min_d):
        end = min(origin + min_d, n_steps)
        # 1. deliver the pre spikes emitted in the previous slice (stamps in (origin-min_d, origin])
        if origin > 0:
            for s in pre[(pre > origin - min_d) & (pre <= origin)]:
                t_spike = _step_ms(int(s), tics)
                rec_w.append(syn.send(t_spike, spikecounter, archive))
                rec_t.append(t_spike)
        # 2. node updates: the post parrot archives its spikes, the VT collects dopamine
        for s in post[(post > origin) & (post <= end)]:
            archive.set_spiketime(_step_ms(int(s), tics))
        for s in range(origin + 1, end + 1):
            if s in dopa_mult:
                spikecounter.append((_step_ms(s, tics), float(dopa_mult[s])))
        # 3. the VT triggers the weight update every deliver_interval * min_delay
        if end % trigger_period == 0:
            t_trig = _step_ms(end, tics)
            syn.trigger_update_weight(spikecounter, archive, t_trig)
            spikecounter = [(t_trig, 0.0)]
    return {
        "pre_times_ms": np.array(rec_t),
        "weights": np.array(rec_w),
        "final_weight": syn.weight,
        "c": syn.c,
        "n": syn.n,
        "Kplus": syn.kplus,
    }


# --------------------------------------------------------------------------------------------------
# STICK (Lagorce & Benosman 2015): non-leaky neuron with V, g_e, g_f, gate; interval coding


def _stick_params(params: Mapping[str, float] | None) -> dict:
    p = _merged(STICK_DEFAULTS, params, "STICK")
    if min(p["V_t"], p["tau_m"], p["tau_f"], p["T_cod"], p["T_syn"]) <= 0 or p["T_min"] < 0:
        raise ReferenceInputError(
            "STICK: V_t, tau_m, tau_f, T_cod, T_syn must be > 0 and T_min >= 0"
        )
    return p


def _stick_first_crossing(
    v0: float, g_e: float, g_f0: float, gate: float, p: Mapping, dt_max: float
):
    """First t in [0, dt_max] with V(t) >= V_t.

    V(t) = v0 + (g_e t + gate g_f0 tau_f (1 - e^{-t/tau_f})) / tau_m.
    """
    tau_m, tau_f, v_t = p["tau_m"], p["tau_f"], p["V_t"]
    a = gate * g_f0

    def v(t: float) -> float:
        return v0 + (g_e * t - a * tau_f * math.expm1(-t / tau_f)) / tau_m

    if v0 >= v_t:
        return 0.0
    if a == 0.0:  # constant ramp: closed form, so w_acc reaches V_t exactly at T_max
        if g_e <= 0.0:
            return None
        t = (v_t - v0) * tau_m / g_e
        return t if t <= dt_max else None
    # dV/dt = (g_e + a e^{-t/tau_f}) / tau_m changes sign at most once: V is unimodal on [0, dt_max]
    t_turn = dt_max
    if g_e * a < 0:
        t_star = -tau_f * math.log(-g_e / a)
        if 0.0 < t_star < dt_max:
            t_turn = t_star
    candidates = [(0.0, t_turn), (t_turn, dt_max)]
    for lo, hi in candidates:
        if v(hi) >= v_t and v(lo) < v_t:  # V is monotone on [lo, hi]
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if v(mid) >= v_t:
                    hi = mid
                else:
                    lo = mid
                if hi - lo <= 1e-14 * max(1.0, hi):
                    break
            return hi
    return None


def stick_neuron(
    events: Sequence[tuple[float, str, float]],
    t_stop_ms: float,
    params: Mapping[str, float] | None = None,
) -> dict:
    """One STICK neuron, integrated exactly between events (event-driven, continuous time).

    tau_m dV/dt = g_e + gate g_f;  dg_e/dt = 0;  tau_f dg_f/dt = -g_f (g_f always decays, as in the
    Brian2 implementation). Synapse kinds: "V" (V += w), "ge" (g_e += w), "gf" (g_f += w), "gate"
    (gate = 1 if w > 0 else 0). Events at one time are all applied before the threshold test. A
    spike (V >= V_t) resets V, g_e, g_f and gate to 0.

    Args:
        events: (time_ms, kind, weight) input events at the neuron (delays already applied).
        t_stop_ms: end of the simulation.
        params: STICK parameters (V_t, tau_m, tau_f; the coding constants are unused here).

    Returns:
        dict with `spike_times_ms` (k,) and the final state `V`, `g_e`, `g_f`, `gate`.
    """
    p = _stick_params(params)
    kinds = {"V", "ge", "gf", "gate"}
    evs = sorted((float(t), str(k), float(w)) for t, k, w in events)
    for _, k, _ in evs:
        if k not in kinds:
            raise ReferenceInputError(
                f"stick_neuron: unknown synapse kind {k!r}; allowed: {sorted(kinds)}"
            )
    v = g_e = g_f = gate = 0.0
    t = 0.0
    spikes: list[float] = []
    i = 0
    times = sorted({e[0] for e in evs if e[0] <= t_stop_ms}) + [float(t_stop_ms)]
    for t_next in times:
        # integrate from t to t_next, looking for a threshold crossing
        while True:
            dt = t_next - t
            t_cross = _stick_first_crossing(v, g_e, g_f, gate, p, dt) if dt > 0 else None
            if t_cross is None:
                v = (
                    v
                    + (g_e * dt - gate * g_f * p["tau_f"] * math.expm1(-dt / p["tau_f"]))
                    / p["tau_m"]
                )
                g_f = g_f * math.exp(-dt / p["tau_f"])
                t = t_next
                break
            spikes.append(t + t_cross)
            v = g_e = g_f = gate = 0.0
            t = t + t_cross
        # apply all events at t_next, then test the threshold
        while i < len(evs) and evs[i][0] == t_next:
            _, kind, w = evs[i]
            if kind == "V":
                v += w
            elif kind == "ge":
                g_e += w
            elif kind == "gf":
                g_f += w
            else:
                gate = 1.0 if w > 0 else 0.0
            i += 1
        if v >= p["V_t"]:
            spikes.append(t_next)
            v = g_e = g_f = gate = 0.0
    return {"spike_times_ms": np.array(spikes), "V": v, "g_e": g_e, "g_f": g_f, "gate": gate}


SUBTRACT_NEURONS = (
    "input1",
    "input2",
    "sync1",
    "sync2",
    "inb1",
    "inb2",
    "output+",
    "output-",
    "zero",
)


def subtract_wiring(params: Mapping[str, float] | None = None, t_neu_ms: float = 0.1) -> list:
    """The STICK subtractor's V-synapses as (source, target, weight, delay_ms) (anchors 3.5)."""
    p = _stick_params(params)
    we, wi = p["V_t"], -p["V_t"]
    ts, tn, tmin = p["T_syn"], t_neu_ms, p["T_min"]
    d = 3 * ts + 2 * tn
    return [
        ("input1", "sync1", 0.5 * we, ts),
        ("input2", "sync2", 0.5 * we, ts),
        ("sync1", "inb1", we, ts),
        ("sync1", "inb2", wi, ts),
        ("sync1", "output+", we, tmin + d),
        ("sync1", "output-", we, d),
        ("sync1", "zero", 0.5 * we, tn),
        ("sync1", "zero", 0.5 * wi, 2 * tn),
        ("sync2", "inb2", we, ts),
        ("sync2", "inb1", wi, ts),
        ("sync2", "output-", we, tmin + d),
        ("sync2", "output+", we, d),
        ("sync2", "zero", 0.5 * we, tn),
        ("sync2", "zero", 0.5 * wi, 2 * tn),
        ("zero", "zero", we, tn),
        ("zero", "inb2", wi, tn),
        ("zero", "output-", 2 * wi, tn),
        ("inb1", "output+", 2 * wi, ts),
        ("inb2", "output-", 2 * wi, ts),
        ("output+", "inb2", 0.5 * we, ts),
        ("output-", "inb1", 0.5 * we, ts),
    ]


def subtract_spikes(
    x1: float,
    x2: float,
    params: Mapping[str, float] | None = None,
    t_neu_ms: float = 0.1,
    resolution_ms: float = 0.1,
    t_start_ms: float = 0.0,
) -> dict:
    """Spikes of the STICK subtract block for inputs x1, x2 in [0, 1], on a clocked grid.

    Each input neuron spikes at t_start_ms and at t_start_ms + T_min + x T_cod (rounded to the
    grid). Every other neuron is a non-leaky V-only STICK neuron: in each step it adds the V-synapse
    kicks that arrive in that step, spikes if V >= V_t (stamped at that step) and resets to 0; its
    spikes reach the targets after the integer-step delays of `subtract_wiring`.

    Returns:
        dict mapping every neuron name to its spike times (ms), plus `value` (the signed decoded
        result, see `subtract`).
    """
    p = _stick_params(params)
    for name, x in (("x1", x1), ("x2", x2)):
        if not 0.0 <= float(x) <= 1.0:
            raise ReferenceInputError(f"subtract: {name}={x} is outside [0, 1]")
    h = float(resolution_ms)
    if t_neu_ms < h - 1e-12:
        raise ReferenceInputError(
            f"subtract: t_neu_ms={t_neu_ms} is shorter than resolution_ms={h}"
        )
    wiring = [(s, t, w, int(round(dl / h))) for s, t, w, dl in subtract_wiring(params, t_neu_ms)]
    out: dict[str, list[int]] = {n: [] for n in SUBTRACT_NEURONS}
    s0 = int(round(t_start_ms / h))
    for name, x in (("input1", x1), ("input2", x2)):
        out[name] = [s0, s0 + int(round((p["T_min"] + float(x) * p["T_cod"]) / h))]
    arrivals: dict[int, dict[str, float]] = {}

    def emit(src: str, step: int) -> None:
        for s, t, w, dl in wiring:
            if s == src:
                slot = arrivals.setdefault(step + dl, {})
                slot[t] = slot.get(t, 0.0) + w

    for name in ("input1", "input2"):
        for step in out[name]:
            emit(name, step)
    v = {n: 0.0 for n in SUBTRACT_NEURONS[2:]}
    while arrivals:
        step = min(arrivals)
        kicks = arrivals.pop(step)
        for target in SUBTRACT_NEURONS[
            2:
        ]:  # fixed order; all delays >= 1 step, so order is irrelevant
            if target in kicks:
                v[target] += kicks[target]
                if v[target] >= p["V_t"]:
                    v[target] = 0.0
                    out[target].append(step)
                    emit(target, step)
        if step > s0 + 100 * int(round((p["T_min"] + p["T_cod"]) / h)):
            raise ReferenceInputError("subtract: the network did not settle (runaway activity)")
    result = {n: np.array(out[n]) * h for n in SUBTRACT_NEURONS}
    result["value"] = _decode_subtract(out["output+"], out["output-"], p, h)
    result["final_v"] = dict(v)
    return result


def _decode_subtract(plus: list[int], minus: list[int], p: Mapping[str, float], h: float) -> float:
    if len(plus) == 2 and not minus:
        return ((plus[1] - plus[0]) * h - p["T_min"]) / p["T_cod"]
    if len(minus) == 2 and not plus:
        return -((minus[1] - minus[0]) * h - p["T_min"]) / p["T_cod"]
    raise ReferenceInputError(
        f"subtract: cannot decode {len(plus)} output+ and {len(minus)} output- spikes "
        "(expected 2 on one of them)"
    )


def subtract(
    x1: float,
    x2: float,
    params: Mapping[str, float] | None = None,
    t_neu_ms: float = 0.1,
    resolution_ms: float = 0.1,
) -> float:
    """x1 - x2 computed by the STICK subtract block and decoded from its output spikes.

    Two spikes on output+ decode as +(dt - T_min)/T_cod, two on output- as -(dt - T_min)/T_cod.
    The result is exact up to the grid: |value - (x1 - x2)| <= resolution_ms / T_cod.
    """
    return subtract_spikes(x1, x2, params, t_neu_ms, resolution_ms)["value"]
