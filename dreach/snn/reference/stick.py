"""STICK (Lagorce & Benosman 2015) in plain Python: the non-leaky neuron with V, g_e, g_f and the
gate, and the subtract block of nine of them that the engine's interval code runs on."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from .grid import STICK_DEFAULTS, ReferenceInputError, merged_params


def _stick_params(params: Mapping[str, float] | None) -> dict:
    p = merged_params(STICK_DEFAULTS, params, "STICK")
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
