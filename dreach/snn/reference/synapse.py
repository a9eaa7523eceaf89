"""NEST's stdp_dopamine_synapse with its volume transmitter and the postsynaptic spike archive, in
plain Python, method names and statement order as in NEST's C++ header."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .grid import (
    STDP_DOPAMINE_DEFAULTS,
    STDP_EPS,
    ReferenceInputError,
    delay_grid_steps,
    grid_ms,
    grid_tics,
    merged_params,
    to_grid_steps,
)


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
        if len(dopa) > self.dopa_idx + 1 and t1 - dopa[self.dopa_idx + 1][0] > -STDP_EPS:
            n0 = self.n * math.exp((dopa[self.dopa_idx][0] - t0) / tau_n)
            self._update_weight(self.c, n0, t0 - dopa[self.dopa_idx + 1][0])
            self._update_dopamine(dopa)
            while len(dopa) > self.dopa_idx + 1 and t1 - dopa[self.dopa_idx + 1][0] > -STDP_EPS:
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
            if t_spike is None or t_spike - t_post > STDP_EPS:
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
        return [t for t, _ in self.entries if t1 + STDP_EPS <= t < t2 + STDP_EPS]

    def k_value(self, t: float) -> float:
        """K_minus at t from the latest spike strictly before t (0 if none)."""
        for t_sp, k in reversed(self.entries):
            if t - t_sp > STDP_EPS:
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
    cp = merged_params(STDP_DOPAMINE_DEFAULTS, params, "stdp_dopamine_synapse")
    if cp["Wmin"] > cp["Wmax"]:
        raise ReferenceInputError("stdp_dopamine_synapse: Wmin must be <= Wmax")
    if min(cp["tau_plus"], cp["tau_c"], cp["tau_n"], tau_minus_ms) <= 0:
        raise ReferenceInputError("stdp_dopamine_synapse: time constants must be > 0")
    tics = grid_tics(resolution_ms)
    n_steps = int(to_grid_steps([t_stop_ms], resolution_ms, "t_stop_ms")[0])
    pre = to_grid_steps(pre_times_ms, resolution_ms, "pre_times_ms")
    post = to_grid_steps(post_times_ms, resolution_ms, "post_times_ms")
    d_vt = delay_grid_steps(vt_delay_ms, resolution_ms, "vt_delay_ms")
    dopa_arrival = to_grid_steps(dopa_times_ms, resolution_ms, "dopa_times_ms") + d_vt
    d_syn = delay_grid_steps(delay_ms, resolution_ms, "delay_ms")
    min_d = delay_grid_steps(min_delay_ms, resolution_ms, "min_delay_ms")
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

    syn = _DopamineSynapse(cp, float(weight), grid_ms(d_syn, tics))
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
                t_spike = grid_ms(int(s), tics)
                rec_w.append(syn.send(t_spike, spikecounter, archive))
                rec_t.append(t_spike)
        # 2. node updates: the post parrot archives its spikes, the VT collects dopamine
        for s in post[(post > origin) & (post <= end)]:
            archive.set_spiketime(grid_ms(int(s), tics))
        for s in range(origin + 1, end + 1):
            if s in dopa_mult:
                spikecounter.append((grid_ms(s, tics), float(dopa_mult[s])))
        # 3. the VT triggers the weight update every deliver_interval * min_delay
        if end % trigger_period == 0:
            t_trig = grid_ms(end, tics)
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


