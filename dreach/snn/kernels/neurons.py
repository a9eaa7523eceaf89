"""Phase 1 of a step (:mod:`.cycle`): the iaf_psc_exp update, one flat SIMD loop per neuron type
over a block's lanes, and the once-per-cycle choice of the types to update.

iaf_psc_exp in NEST 3.10's order, V relative to E_L: if not refractory
``V <- P22 V + P21ex I_ex + P21in I_in + P20 I_e`` else count down; ``I <- P11 I + arrivals``;
``V >= theta`` -> spike stamped at the step end, ``V <- V_reset``, refractory for t_ref/h steps.
When tau_syn_ex == tau_syn_in (every preset) the two currents obey the same equation and are kept
as one sum ``I = I_ex + I_in`` (``Params.two_ch`` False): the same law, differing from NEST's
two-current sum in the last bits only.

A neuron type whose only input is its own sources (sensory, reward) is not updated in a cycle in
which those sources are off in every lane of the block and its state and pending inputs are all
exactly 0 (:func:`types_on`): its update would be the identity. Potentials and currents below
ZERO_BELOW in magnitude are set to 0 every ``Params.zero_every`` steps and at the cycle end
(:func:`zero_tiny`: never reaching subnormal numbers, on which every operation costs ~100
cycles).

:func:`iaf_step` and :func:`iaf_step_2ch` stay two functions: one choosing by a flag would have a
branch around its loop, and numba then keeps a reference-count atomic per array and call (every
step and type).
"""

from __future__ import annotations

import numpy as np

from ...jit import kernel
from .layout import I_EX, I_IN, N_POPS, N_TYPES, P20IE, REFR, T_REWARD, T_SENSORY, THETA, ZERO_BELOW, V


@kernel(noalias=True)
def iaf_step(S, ring, slot, spk, lo, hi, p22, p21, p11, p20ie, theta, v_reset, nref):
    """One grid step of iaf_psc_exp for k in [lo, hi), one summed current (NEST's order).

    Unsigned indices: numba's negative-index wraparound would keep LLVM from vectorising.
    """
    for k in range(np.uint64(lo), np.uint64(hi)):
        r = S[REFR, k]
        v = S[V, k]
        cur = S[I_EX, k]
        vn = v * p22 + cur * p21 + p20ie
        v = vn if r == 0.0 else v
        r = r - 1.0 if r > 0.0 else 0.0
        S[I_EX, k] = cur * p11 + ring[slot, 0, k]
        ring[slot, 0, k] = 0.0
        f = v >= theta
        S[V, k] = v_reset if f else v
        S[REFR, k] = nref if f else r
        spk[k] = f


@kernel(noalias=True)
def iaf_step_2ch(S, ring, slot, spk, lo, hi, p22, p21ex, p21in, p11ex, p11in, p20ie, theta,
                 v_reset, nref):
    """:func:`iaf_step` with separate excitatory and inhibitory currents (tau_syn_ex != _in)."""
    for k in range(np.uint64(lo), np.uint64(hi)):
        r = S[REFR, k]
        v = S[V, k]
        ie = S[I_EX, k]
        ii = S[I_IN, k]
        vn = v * p22 + ie * p21ex + ii * p21in + p20ie
        v = vn if r == 0.0 else v
        r = r - 1.0 if r > 0.0 else 0.0
        S[I_EX, k] = ie * p11ex + ring[slot, 0, k]
        S[I_IN, k] = ii * p11in + ring[slot, 1, k]
        ring[slot, 0, k] = 0.0
        ring[slot, 1, k] = 0.0
        f = v >= theta
        S[V, k] = v_reset if f else v
        S[REFR, k] = nref if f else r
        spk[k] = f


@kernel
def types_on(nprm, type_lo, type_hi, L, S, ring, pop_on, pop_lo):
    """Which neuron types must be updated this cycle. The sensory and reward neurons' only input
    is their own Poisson sources, so a type whose sources are all off for the block (rate 0 in
    every lane) and whose state and pending inputs are all exactly 0, with no constant current
    and a positive threshold, stays exactly at rest for the whole cycle: skipping its update
    changes no bit. The action neurons receive synapses and are always updated."""
    on = np.ones(N_TYPES, dtype=np.bool_)
    for t in (T_SENSORY, T_REWARD):
        if nprm[t, P20IE] != 0.0 or not nprm[t, THETA] > 0.0:
            continue
        quiet = True
        for pop in range(N_POPS):
            if pop_on[pop] and type_lo[t] <= pop_lo[pop] < type_hi[t]:
                quiet = False
        lo = np.uint64(type_lo[t] * L)
        hi = np.uint64(type_hi[t] * L)
        for row in range(S.shape[0]):
            for k in range(lo, hi):
                if S[row, k] != 0.0:
                    quiet = False
        for a in range(ring.shape[0]):
            for c in range(ring.shape[1]):
                for k in range(lo, hi):
                    if ring[a, c, k] != 0.0:
                        quiet = False
        on[t] = not quiet
    return on


@kernel
def zero_tiny(S, two_ch):
    """Set |V|, |I| < ZERO_BELOW to 0 (see the module docstring)."""
    rows = 3 if two_ch else 2
    for row in range(rows):
        for k in range(np.uint64(S.shape[1])):
            x = S[row, k]
            S[row, k] = x if abs(x) >= ZERO_BELOW else 0.0
