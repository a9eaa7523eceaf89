"""Plain-Python references (NEST iaf_psc_exp, stdp_dopamine_synapse, STICK) to check the engine.

Speed does not matter here: every function is a readable loop that follows NEST 3.10's own order of
operations (see docs/models.md). The numba engine and the NEST backend are tested against these.
One module per model (neuron, synapse, stick) over the grid, delay and parameter helpers they
share (grid); the models' entry points are re-exported here.
"""

from __future__ import annotations

from .grid import IAF_PSC_EXP_DEFAULTS, STDP_DOPAMINE_DEFAULTS, STICK_DEFAULTS, ReferenceInputError
from .neuron import iaf_psc_exp_propagators, neuron_trace
from .stick import SUBTRACT_NEURONS, stick_neuron, subtract, subtract_spikes, subtract_wiring
from .synapse import dopamine_synapse_trace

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
