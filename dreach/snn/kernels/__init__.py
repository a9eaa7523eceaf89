"""Numba kernels of the engine: iaf_psc_exp, STICK, lazy dopamine-STDP, Poisson sources, RNG.

Every compiled function works on flat contiguous arrays; no I/O, no Python objects besides the
NamedTuples of arrays that group them (:class:`Params`, :class:`State`, :class:`CycleIn`,
:class:`CycleOut`). One module per phase of a step; :mod:`.cycle` numbers the phases in the order
they run and holds the block's cycle and the entry points :func:`run_cycle` and
:func:`run_cycle_serial`.

| module | what |
|---|---|
| :mod:`dreach.jit` | (outside the package) numba's flags, threading layer, a cache that cannot go stale |
| :mod:`.layout` | indices, sizes, the NamedTuples |
| :mod:`.rng` | splitmix64 streams, Poisson counts by inversion |
| :mod:`.neurons` | phase 1: iaf_psc_exp |
| :mod:`.spikes` | phase 2: the spike list |
| :mod:`.plasticity` | phases 3, 5-8: volume transmitters, stdp_dopamine_synapse |
| :mod:`.stick` | phase 4: the STICK subtract block |
| :mod:`.sources` | phase 10: Poisson sources |
| :mod:`.cycle` | the phases in order, a block's cycle, the entry points |

The names other modules use are re-exported here (``from dreach.snn import kernels as K``).
"""

from __future__ import annotations

from ...jit import NJIT_FLAGS, kernel, source_stamp
from .cycle import _block_cycle, run_cycle, run_cycle_serial
from .layout import (
    B_INC,
    CH_GATE,
    CH_GE,
    CH_GF,
    CH_V,
    DECAY_F,
    DEP,
    DOWN,
    EXP_M_C,
    EXP_P_C,
    EXP_P_MINUS,
    EXP_P_PLUS,
    FAC,
    GREATER,
    H_OVER_TAU_M,
    I_EX,
    I_IN,
    IN1,
    IN2,
    INB1,
    INB2,
    INV_TAU_N,
    MAX_LANES,
    N_DECAY,
    N_GAIN,
    N_POPS,
    N_STICK,
    N_THRESH,
    N_TYPES,
    NREF,
    OUT_MINUS,
    OUT_PLUS,
    P11EX,
    P11IN,
    P20IE,
    P21EX,
    P21IN,
    P22,
    P_F,
    REFR,
    REWARD_DOWN,
    REWARD_UP,
    SMALLER,
    STREAM_EXPLORE,
    STREAM_POISSON,
    STREAM_POISSON_BIG,
    STREAM_WEIGHTS,
    SYNC1,
    SYNC2,
    T_ACTION,
    T_REWARD,
    T_SENSORY,
    THETA,
    TINY,
    UP,
    V_RESET,
    V_T,
    W_MAX,
    W_MIN,
    ZERO,
    ZERO_BELOW,
    CycleIn,
    CycleOut,
    Params,
    State,
    V,
)
from .neurons import _types_on, _zero_tiny, iaf_step, iaf_step_2ch
from .plasticity import _integrate_vt, _post_arrivals, _pre_spike, _transmit, _vt_step
from .rng import half_uniform, mix64, poisson_count, poisson_from_u, stream_key, uniform, uniform_block
from .sources import (
    _source_fix,
    _source_fix_split,
    _source_hash,
    _source_pop,
    _source_pop_split,
    _source_record,
    draw_counts,
    source_keys,
    source_thresholds,
    threshold_u32,
)
from .spikes import _collect_spikes
from .stick import _stick_step, stick_update

__all__ = [
    "_block_cycle", "run_cycle", "run_cycle_serial", "NJIT_FLAGS", "kernel", "source_stamp",
    "B_INC", "CH_GATE", "CH_GE", "CH_GF", "CH_V", "DECAY_F", "DEP", "DOWN", "EXP_M_C", "EXP_P_C",
    "EXP_P_MINUS", "EXP_P_PLUS", "FAC", "ZERO_BELOW", "GREATER", "H_OVER_TAU_M", "I_EX", "I_IN",
    "IN1", "IN2", "INB1", "INB2", "INV_TAU_N", "MAX_LANES", "N_DECAY", "N_GAIN", "N_POPS",
    "N_STICK", "N_THRESH", "N_TYPES", "NREF", "OUT_MINUS", "OUT_PLUS", "P11EX", "P11IN", "P20IE",
    "P21EX", "P21IN", "P22", "P_F", "REFR", "REWARD_DOWN", "REWARD_UP", "SMALLER",
    "STREAM_EXPLORE", "STREAM_POISSON", "STREAM_POISSON_BIG", "STREAM_WEIGHTS", "SYNC1", "SYNC2",
    "T_ACTION", "T_REWARD", "T_SENSORY", "THETA", "TINY", "UP", "V_RESET", "V_T", "W_MAX",
    "W_MIN", "ZERO", "CycleIn", "CycleOut", "Params", "State", "V", "_zero_tiny", "_types_on",
    "iaf_step", "iaf_step_2ch", "_integrate_vt", "_post_arrivals", "_pre_spike", "_transmit",
    "_vt_step", "half_uniform", "mix64", "poisson_count", "poisson_from_u", "stream_key",
    "uniform", "uniform_block", "_source_fix", "_source_fix_split", "_source_hash", "_source_pop",
    "_source_pop_split", "_source_record", "draw_counts", "source_keys", "source_thresholds",
    "threshold_u32", "_collect_spikes", "_stick_step", "stick_update",
]
