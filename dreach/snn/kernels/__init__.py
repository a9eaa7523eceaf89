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
| :mod:`.step` | the whole cycle of every run: inputs, every block's cycle, outputs (one call) |

The names the engine's other modules use (:mod:`dreach.snn.network`, :mod:`dreach.snn.rng`,
the floor of the bench) are re-exported here (``from dreach.snn import kernels as K``), nothing
more; the phases' own helpers are imported from their modules.
"""

from __future__ import annotations

from .cycle import run_cycle, run_cycle_serial
from .layout import (
    CH_V,
    DEP,
    EXP_M_C,
    EXP_P_C,
    EXP_P_MINUS,
    EXP_P_PLUS,
    FAC,
    I_EX,
    I_IN,
    MAX_LANES,
    N_DECAY,
    N_GAIN,
    N_STICK,
    N_THRESH,
    OUT_MINUS,
    OUT_PLUS,
    STREAM_EXPLORE,
    STREAM_WEIGHTS,
    CycleIn,
    CycleOut,
    Params,
    State,
    V,
)
from .neurons import iaf_step
from .rng import uniform_block
from .sources import draw_counts, source_hash, source_keys, source_pop, source_thresholds, threshold_u32
from .step import (
    ERR_CYCLES_APART,
    ERR_NONFINITE,
    ERR_REWARD_RANGE,
    ERR_STALE,
    StepConst,
    StepState,
    engine_step,
)
from .stick import combine_arrays, fine_cycle, fine_input_steps, stick_block_cycle

__all__ = [
    "run_cycle", "run_cycle_serial", "CH_V", "DEP", "EXP_M_C", "EXP_P_C", "EXP_P_MINUS", "EXP_P_PLUS",
    "FAC", "I_EX", "I_IN", "MAX_LANES", "N_DECAY", "N_GAIN", "N_STICK", "N_THRESH", "OUT_MINUS",
    "OUT_PLUS", "STREAM_EXPLORE", "STREAM_WEIGHTS", "CycleIn", "CycleOut", "Params", "State", "V",
    "iaf_step", "uniform_block", "draw_counts", "source_hash", "source_keys", "source_pop",
    "source_thresholds", "threshold_u32", "combine_arrays", "fine_cycle", "fine_input_steps",
    "stick_block_cycle", "ERR_CYCLES_APART", "ERR_NONFINITE", "ERR_REWARD_RANGE", "ERR_STALE",
    "StepConst", "StepState", "engine_step",
]
