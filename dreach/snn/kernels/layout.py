"""The engine's data layout: sizes and indices, and the NamedTuples of arrays a cycle takes.

Networks ``g`` are grouped in blocks of ``L`` lanes (``g = block * L + lane``). The iaf neurons
of a block are stored neuron-major with the lane innermost, ``k = i * L + lane``, so one neuron
update is the same SIMD instruction for L networks; the arithmetic of each lane is that of one
network alone (no cross-lane operation), so a network's result never depends on its block, its
lane or its batch-mates. Synapses, traces, the STICK block and the volume transmitters are per
network (``[g, ...]``). Times within a cycle are relative to its start T0, step j ending at
``T_j = (j + 1) h``.

Words, one meaning each: a *step* is one 0.1 ms grid step, a *cycle* one 150 ms control cycle
(``JointNetworks.step`` advances one cycle); to *zero* a tiny value is to set it to 0 before it
turns subnormal; to *flush* a synapse is to integrate its weight up to now and clip it;
*keep_traces*: whether a network's eligibility traces are updated in this cycle (False only for a
network that will never learn again; ``JointNetworks.traces_kept``, also a checkpoint key, says
whether they have been kept so far).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Decaying values below these are zeroed (:mod:`.neurons`, :mod:`.plasticity`); a difference of
# 1e-200 mV or pA cannot move a spike.
TINY = 1e-300
ZERO_BELOW = 1e-200

# Most networks per block (one SIMD lane each): 16 measured ~8 % faster per network than 8 and as
# fast as 32 (more SIMD iterations per step share the per-step work of a block).
MAX_LANES = 16

# iaf state rows S[row, k] and parameter columns nprm[type, col].
V, I_EX, I_IN, REFR = range(4)
P22, P21EX, P21IN, P11EX, P11IN, P20IE, THETA, V_RESET, NREF = range(9)
N_TYPES = 3  # sensory, action, reward (one parameter row each)
T_SENSORY, T_ACTION, T_REWARD = range(N_TYPES)
# Populations: [smaller, greater, up, down, reward_up, reward_down].
SMALLER, GREATER, UP, DOWN, REWARD_UP, REWARD_DOWN = range(6)
N_POPS = 6
# Per-step table columns tab[j, col] (T = T_j).
EXP_M_C, EXP_P_C, EXP_P_PLUS, EXP_P_MINUS, FAC, DEP, N_DECAY, N_GAIN = range(8)
# Synapse parameters syn_prm[col]: Wmin, Wmax, 1/tau_n, b tau_c (1 - e^{-h/tau_c}).
W_MIN, W_MAX, INV_TAU_N, B_INC = range(4)
# STICK parameters stick_prm[col]: h/tau_m, tau_f/tau_m (1 - e^{-h/tau_f}), e^{-h/tau_f}, V_t.
H_OVER_TAU_M, P_F, DECAY_F, V_T = range(4)

# STICK subtract block: neuron indices (anchors section 3.5).
IN1, IN2, SYNC1, SYNC2, INB1, INB2, OUT_PLUS, OUT_MINUS, ZERO = range(9)
N_STICK = 9
# STICK synapse channels.
CH_V, CH_GE, CH_GF, CH_GATE = range(4)

# RNG streams.
STREAM_POISSON = 1  # per neuron (populations drawn neuron by neuron)
STREAM_POISSON_BIG = 2  # per neuron, second uniform of the normal approximation
STREAM_WEIGHTS = 3
STREAM_EXPLORE = 4

# Sources: counts below N_THRESH come from branch-free threshold compares.
N_THRESH = 4


class Params(NamedTuple):
    """What the spec fixes: sizes, propagators, wiring, per-step tables (read only)."""

    n_steps: int
    d_steps: int
    n_s: int
    n_a: int
    n_r: int
    lanes: int
    two_ch: bool  # separate I_ex / I_in (tau_syn_ex != tau_syn_in in some type)
    zero_every: int  # steps between zeroings of tiny potentials/currents (0: only at the cycle end)
    type_lo: np.ndarray  # (3,) first neuron of each type
    type_hi: np.ndarray  # (3,) one past its last neuron
    nprm: np.ndarray  # (3, 9) columns P22 .. NREF
    pop_lo: np.ndarray  # (6,) first neuron of each population
    pop_n: np.ndarray  # (6,) its size
    pop_w: np.ndarray  # (6,) weight (pA) of each population's source
    w_wta: float
    stick_conn: np.ndarray  # (n_conn, 4) pre, post, delay_steps, channel
    stick_w: np.ndarray  # (n_conn,)
    stick_prm: np.ndarray  # (4,)
    syn_prm: np.ndarray  # (4,)
    tab: np.ndarray  # (n_steps, 8); row n_steps-1 also gives the end-of-cycle rescaling
    trig_steps: int  # volume-transmitter trigger interval in steps (flushes when flush_each)
    flush_each: bool  # b != 0: flush every synapse at each trigger and dopamine arrival
    neuron_of: np.ndarray  # (n_iaf * L,) k -> i
    lane_of: np.ndarray  # (n_iaf * L,) k -> lane


class State(NamedTuple):
    """Everything that evolves (B blocks of L lanes, Gp = B L networks)."""

    S: np.ndarray  # (B, 4, n_iaf L) rows V (rel. E_L), I_ex, I_in, refractory steps left
    ring: np.ndarray  # (B, d, 2, n_iaf L) inputs (pA) per arrival slot, ex / in
    sv: np.ndarray  # (Gp, 4, 9) STICK V, g_e, g_f, gate
    sring: np.ndarray  # (Gp, R, 4, 9) STICK inputs per slot and channel
    scount: np.ndarray  # (Gp, R) STICK inputs pending per slot (idle steps are skipped)
    kplus: np.ndarray  # (Gp, n_pre) K_plus, scaled by e^{T/tau_plus}
    kminus: np.ndarray  # (Gp, n_post) K_minus, scaled by e^{T/tau_minus}
    w: np.ndarray  # (Gp, n_post, n_pre) weights (pA), post-major
    ct: np.ndarray  # (Gp, n_post, n_pre) eligibility, scaled by e^{T/tau_c}
    pring: np.ndarray  # (Gp, d, n_post) action neurons that spiked per slot (arrive d later)
    pcount: np.ndarray  # (Gp, d) how many
    dring: np.ndarray  # (Gp, d, 2) reward spikes per slot and VT
    src_key: np.ndarray  # (B, n_iaf L) uint64 key of each neuron's Poisson source
    src_key_big: np.ndarray  # (B, n_iaf L) uint64 key of its second uniform (normal branch)
    n_vt: np.ndarray  # (Gp, 2) dopamine concentration n of each VT (at the cycle start)
    sign_latched: np.ndarray  # (Gp,) sensory population driven: -1 smaller, +1 greater


class CycleIn(NamedTuple):
    """The inputs of one cycle, per network."""

    cycles: np.ndarray  # (Gp,) int64 each network's own cycle (RNG counter base cycle * n_steps)
    block_on: np.ndarray  # (B,) bool: advance this block (False: its networks are left untouched)
    seeds: np.ndarray  # (Gp,) uint64 run seed of each network
    joints: np.ndarray  # (Gp,) joint index of each network
    plastic: np.ndarray  # (Gp,) bool: integrate the weights
    keep_traces: np.ndarray  # (Gp,) bool: keep the eligibility traces (False only if never plastic again)
    lam: np.ndarray  # (Gp, 6) Poisson mean per neuron and step of each population's source
    in_steps: np.ndarray  # (Gp, 2, 2) arrival steps of the V_t kicks onto input1/input2 (-1: none)


class CycleOut(NamedTuple):
    """What one cycle returns, per network."""

    s_up: np.ndarray  # (Gp,) spikes of `up`
    s_down: np.ndarray  # (Gp,)
    sign: np.ndarray  # (Gp,) first output of the subtract block (+1, -1, 0)
    dopa: np.ndarray  # (Gp, 2) mean n of each VT over the cycle
    nspk: np.ndarray  # (Gp, n_iaf + 9) spikes of every neuron
    rec: np.ndarray  # (Gp, n_iaf, n_steps) int32 source counts when recording, else (Gp, 0, 0)
    rec_spk: np.ndarray  # (Gp, n_iaf + 9, n_steps) bool spike raster when recording
