"""What the three reference models share: NEST 3.10's defaults, its time grid (tics, steps, delays)
and the parameter merge that refuses an unknown or out-of-range value."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ...exceptions import DreachError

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

MS_PER_TIC = 1.0 / 1000.0  # NEST's default tics_per_ms = 1000; Time::get_ms() = MS_PER_TIC * tics
STDP_EPS = 1.0e-6  # NEST's ConnectionManager stdp_eps (ms); only tie-breaking on the grid


class ReferenceInputError(DreachError):
    """Inputs to a reference model that NEST would reject (off-grid times, bad parameters)."""


# --------------------------------------------------------------------------------------------------
# time grid helpers (NEST's nest::Time arithmetic)


def grid_tics(resolution_ms: float) -> int:
    tics = int(round(resolution_ms / MS_PER_TIC))
    if tics <= 0 or abs(tics * MS_PER_TIC - resolution_ms) > 1e-12:
        raise ReferenceInputError(
            f"resolution_ms={resolution_ms} must be a positive multiple of {MS_PER_TIC} ms"
        )
    return tics


def grid_ms(step: int, tics_per_step: int) -> float:
    """The time in ms of grid step `step`, computed exactly as NEST's Time::get_ms() does."""
    return MS_PER_TIC * (step * tics_per_step)


def to_grid_steps(times_ms: Sequence[float], resolution_ms: float, name: str) -> np.ndarray:
    """Grid steps of `times_ms`; raises if a time is not on the `resolution_ms` grid."""
    t = np.asarray(times_ms, dtype=float).reshape(-1)
    steps = np.rint(t / resolution_ms).astype(np.int64)
    bad = np.abs(steps * resolution_ms - t) > 1e-9 * max(1.0, float(np.max(np.abs(t), initial=0)))
    if np.any(bad):
        raise ReferenceInputError(
            f"{name}: {t[bad][0]} ms is not on the {resolution_ms} ms grid (NEST would reject it)"
        )
    return steps


def delay_grid_steps(delay_ms: float, resolution_ms: float, name: str) -> int:
    d = int(to_grid_steps([delay_ms], resolution_ms, name)[0])
    if d < 1:
        raise ReferenceInputError(
            f"{name}={delay_ms} must be at least one step ({resolution_ms} ms)"
        )
    return d


def merged_params(defaults: Mapping[str, float], params: Mapping[str, float] | None, what: str) -> dict:
    p = dict(defaults)
    for key, value in (params or {}).items():
        if key not in defaults:
            raise ReferenceInputError(
                f"{what}: unknown parameter {key!r}; allowed: {', '.join(sorted(defaults))}"
            )
        p[key] = float(value)
    return p


