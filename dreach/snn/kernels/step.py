"""One whole cycle of the engine in one compiled call: the inputs, every block's cycle, the outputs.

:func:`engine_step` does what ``JointNetworks.step`` used to do in numpy around the block
kernel, in this order:

1. checks that need the values (finite inputs, rewards in [0, 1], no learning without kept
   traces, runs at different cycles only where the layout allows): an error code, nothing changed;
2. the interval code of angle and target onto the subtract block (and the fine block), the sign
   and magnitude latched by a run's first cycle;
3. each source's Poisson mean (:func:`source_lambdas`): the state drive onto the latched sensory
   population (graded by the latched |delta|), the exploration of up and down (one uniform per
   run, joint and population from the run's own cycle), the reward drive;
4. the networks to advance (those of active runs) and their blocks; waiting networks that share
   a block with active ones are copied, computed and put back (:func:`run_blocks_keeping`);
5. every block's cycle (:func:`.cycle.run_cycle`, threads from ``PARALLEL_MIN_NETWORKS``
   networks on, else :func:`.cycle.run_cycle_serial`);
6. the outputs: the magnitude latched where the block answered, the spike counts kept, the fine
   block's cycle and the drive's |delta| and sign (:func:`.stick.fine_cycle`), each run's cycle
   counter, and the decode of the counts into dtheta = gain (S_up - S_down) (paper eq. 1).

The Python side keeps only the shape checks. ``dreach.snn.network.JointNetworks`` keeps its numpy
versions of steps 2-3 (``input_steps``, ``source_lambdas``), which the NEST backend uses and
``tests/snn/test_step_kernel.py`` holds equal to these.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...jit import kernel
from .cycle import run_cycle, run_cycle_serial
from .layout import N_STICK, STREAM_EXPLORE
from .rng import stream_key, uniform
from .stick import combine_one, fine_cycle, fine_input_steps

# engine_step's error codes (0: none); ``JointNetworks.step`` turns them into messages.
ERR_NONFINITE = 1  # an input is NaN or inf (index: which input, 0-3)
ERR_REWARD_RANGE = 2  # a reward outside [0, 1] (index: 2 reward_up, 3 reward_down)
ERR_STALE = 3  # a plastic network whose traces were not kept (index: the network)
ERR_CYCLES_APART = 4  # runs at different cycles where the layout does not allow it


class StepConst(NamedTuple):
    """What the spec fixes for the cycle's inputs and outputs (scalars)."""

    n_batch: int
    n_joints: int
    n_steps: int
    d_steps: int
    h_ms: float  # the grid step (resolution_ms)
    angle_min_deg: float
    angle_max_deg: float
    t_min_ms: float
    t_cod_ms: float
    deg_per_step: float
    fine: bool
    fine_range_deg: float
    deg_per_step_fine: float
    graded: bool
    full_deg: float
    min_rate_hz: float  # min(graded_state.min_rate_hz, state_drive.rate_hz)
    graded_exploration: bool
    learning_floor: float
    state_rate_hz: float
    explore_rate_hz: float
    reward_rate_hz: float
    gain_deg_per_spike: float
    steps_apart_ok: bool
    parallel_min_networks: int


class StepState(NamedTuple):
    """The engine's per-run and per-network bookkeeping around the block state (G = n_batch x
    n_joints networks; the fine arrays have no rows without a fine block)."""

    seeds: np.ndarray  # (B,) uint64 run seeds
    run_cycles: np.ndarray  # (B,) int64 each run's cycle counter
    run_started: np.ndarray  # (B,) bool: latched its first sign
    traces_kept: np.ndarray  # (G,) bool
    mag_latched: np.ndarray  # (G,) int64 the subtract block's last magnitude (grid steps)
    last_counts: np.ndarray  # (G, n_iaf + 9) int64 spikes of the last cycle
    sign_before: np.ndarray  # (G,) int64 the latched sign this cycle's drive follows
    mag_before: np.ndarray  # (G,) int64 the latched magnitude it follows
    fin_steps: np.ndarray  # (Gf, 2, 2) int64 the fine block's input steps (scratch)
    fine_sv: np.ndarray  # (Gf, 4, 9)
    fine_sring: np.ndarray  # (Gf, R, 4, 9)
    fine_scount: np.ndarray  # (Gf, R) int64
    fine_mag: np.ndarray  # (Gf,) int64
    fine_sign: np.ndarray  # (Gf,) int64
    coarse_sign: np.ndarray  # (Gf,) int64
    delta_deg: np.ndarray  # (Gf,) the |delta| the drive follows (deg)
    last_counts_fine: np.ndarray  # (Gf, 9) int64


@kernel
def encode_steps_one(a, C):
    """Grid steps between the two interval-code spikes of angle ``a`` (deg):
    round((T_min + x T_cod) / h), x the angle's place in [angle_min, angle_max] (clipped)."""
    x = (a - C.angle_min_deg) / (C.angle_max_deg - C.angle_min_deg)
    x = min(max(x, 0.0), 1.0)
    return np.int64(np.rint((C.t_min_ms + x * C.t_cod_ms) / C.h_ms))


@kernel
def check_inputs(C, T, ang, tgt, r_up, r_dn, pl, act, keep):
    """Step 1: (error code, index) of the first bad input (0, 0: none); changes nothing."""
    B, J = C.n_batch, C.n_joints
    for b in range(B):
        for j in range(J):
            if not np.isfinite(ang[b, j]):
                return ERR_NONFINITE, 0
            if not np.isfinite(tgt[b, j]):
                return ERR_NONFINITE, 1
            if not np.isfinite(r_up[b, j]):
                return ERR_NONFINITE, 2
            if not np.isfinite(r_dn[b, j]):
                return ERR_NONFINITE, 3
    for b in range(B):
        for j in range(J):
            if r_up[b, j] < 0.0 or r_up[b, j] > 1.0:
                return ERR_REWARD_RANGE, 2
            if r_dn[b, j] < 0.0 or r_dn[b, j] > 1.0:
                return ERR_REWARD_RANGE, 3
    per_joint = pl.shape[1] > 1
    for b in range(B):
        if not act[b]:
            continue
        for j in range(J):
            g = b * J + j
            if pl[b, j if per_joint else 0] and not (T.traces_kept[g] and keep[b]):
                return ERR_STALE, g
    lo = np.int64(-1)
    hi = np.int64(-1)
    for b in range(B):
        if act[b]:
            c = T.run_cycles[b]
            if lo < 0 or c < lo:
                lo = c
            if c > hi:
                hi = c
    if lo != hi and not C.steps_apart_ok:
        return ERR_CYCLES_APART, 0
    return 0, 0


@kernel
def latched_delta(C, T, g):
    """The latched |angle - target| (deg) the drive of network g follows."""
    if C.fine:
        return T.delta_deg[g]
    return T.mag_latched[g] * C.deg_per_step


@kernel
def source_lambdas(C, T, sign_latched, r_up, r_dn, pl, lam):
    """Step 3: lam[g, pop] (G, 6), the Poisson mean per step of each population's source
    (``JointNetworks.source_lambdas``, the same operations in the same order)."""
    B, J = C.n_batch, C.n_joints
    hs = C.h_ms / 1000.0
    per_joint = pl.shape[1] > 1
    for b in range(B):
        cyc = T.run_cycles[b]
        for j in range(J):
            g = b * J + j
            delta = latched_delta(C, T, g)
            frac = min(1.0, delta / C.full_deg) if C.graded else 0.0
            if C.graded:
                rate = C.min_rate_hz + (C.state_rate_hz - C.min_rate_hz) * frac if delta > 0 \
                    else 0.0
            else:
                rate = C.state_rate_hz
            state = rate * hs
            lam[g, 0] = state if sign_latched[g] < 0 else 0.0
            lam[g, 1] = state if sign_latched[g] > 0 else 0.0
            if C.graded and C.graded_exploration and C.learning_floor > 0 \
                    and pl[b, j if per_joint else 0]:
                frac = max(frac, C.learning_floor)
            for i in range(2):
                u = uniform(stream_key(T.seeds[b], j, i, STREAM_EXPLORE), cyc)
                x = u * C.explore_rate_hz * hs
                if C.graded and C.graded_exploration:
                    x *= frac
                lam[g, 2 + i] = x
            lam[g, 4] = r_up[b, j] * C.reward_rate_hz * hs
            lam[g, 5] = r_dn[b, j] * C.reward_rate_hz * hs


@kernel
def save_rows(a, idle):
    """Copies of rows ``idle`` of a per-network array viewed as (Gp, row)."""
    out = np.empty((idle.shape[0], a.shape[1]), dtype=a.dtype)
    for m in range(idle.shape[0]):
        for x in range(a.shape[1]):
            out[m, x] = a[idle[m], x]
    return out


@kernel
def restore_rows(a, idle, saved):
    """Inverse of :func:`save_rows`."""
    for m in range(idle.shape[0]):
        for x in range(a.shape[1]):
            a[idle[m], x] = saved[m, x]


@kernel
def save_lanes(x, idle, L, n_iaf):
    """Copies of the lanes of networks ``idle`` of a block array x (B, rows, n_iaf L + pad)."""
    out = np.empty((idle.shape[0], x.shape[1], n_iaf))
    for m in range(idle.shape[0]):
        blk = idle[m] // L
        lane = idle[m] - blk * L
        for r in range(x.shape[1]):
            for i in range(n_iaf):
                out[m, r, i] = x[blk, r, i * L + lane]
    return out


@kernel
def restore_lanes(x, idle, L, n_iaf, saved):
    """Inverse of :func:`save_lanes`."""
    for m in range(idle.shape[0]):
        blk = idle[m] // L
        lane = idle[m] - blk * L
        for r in range(x.shape[1]):
            for i in range(n_iaf):
                x[blk, r, i * L + lane] = saved[m, r, i]


@kernel
def run_blocks_keeping(P, St, In, Out, idle, parallel):
    """Step 5 when networks ``idle`` wait in blocks that run: their state is copied, their
    blocks run, and it is put back (a waiting run is not stepped)."""
    Gp = In.cycles.shape[0]
    L = P.lanes
    n_iaf = P.type_hi[2]
    ring3 = St.ring.reshape(St.ring.shape[0], -1, St.ring.shape[3])
    s_sv = save_rows(St.sv.reshape(Gp, -1), idle)
    s_sring = save_rows(St.sring.reshape(Gp, -1), idle)
    s_scount = save_rows(St.scount.reshape(Gp, -1), idle)
    s_kplus = save_rows(St.kplus.reshape(Gp, -1), idle)
    s_kminus = save_rows(St.kminus.reshape(Gp, -1), idle)
    s_w = save_rows(St.w.reshape(Gp, -1), idle)
    s_ct = save_rows(St.ct.reshape(Gp, -1), idle)
    s_pring = save_rows(St.pring.reshape(Gp, -1), idle)
    s_pcount = save_rows(St.pcount.reshape(Gp, -1), idle)
    s_dring = save_rows(St.dring.reshape(Gp, -1), idle)
    s_nvt = save_rows(St.n_vt.reshape(Gp, -1), idle)
    s_sl = save_rows(St.sign_latched.reshape(Gp, 1), idle)
    s_S = save_lanes(St.S, idle, L, n_iaf)
    s_ring = save_lanes(ring3, idle, L, n_iaf)
    if parallel:
        run_cycle(P, St, In, Out)
    else:
        run_cycle_serial(P, St, In, Out)
    restore_rows(St.sv.reshape(Gp, -1), idle, s_sv)
    restore_rows(St.sring.reshape(Gp, -1), idle, s_sring)
    restore_rows(St.scount.reshape(Gp, -1), idle, s_scount)
    restore_rows(St.kplus.reshape(Gp, -1), idle, s_kplus)
    restore_rows(St.kminus.reshape(Gp, -1), idle, s_kminus)
    restore_rows(St.w.reshape(Gp, -1), idle, s_w)
    restore_rows(St.ct.reshape(Gp, -1), idle, s_ct)
    restore_rows(St.pring.reshape(Gp, -1), idle, s_pring)
    restore_rows(St.pcount.reshape(Gp, -1), idle, s_pcount)
    restore_rows(St.dring.reshape(Gp, -1), idle, s_dring)
    restore_rows(St.n_vt.reshape(Gp, -1), idle, s_nvt)
    restore_rows(St.sign_latched.reshape(Gp, 1), idle, s_sl)
    restore_lanes(St.S, idle, L, n_iaf, s_S)
    restore_lanes(ring3, idle, L, n_iaf, s_ring)


@kernel
def engine_step(P, St, In, Out, C, T, ang, tgt, r_up, r_dn, pl, act, keep, n_threads):
    """One cycle of every active run (see the module docstring for the steps).

    ``ang``, ``tgt``, ``r_up``, ``r_dn``: (B, J) float64; ``pl``: (B, 1) or (B, J) bool;
    ``act``, ``keep``: (B,) bool; ``n_threads``: numba's thread count (read in the caller: read
    in here, it would keep numba from caching this function). Returns (error code, index, s_up, s_down, delta_deg, sign,
    dopamine), the last five shaped (B, J[, 2]); on an error nothing has changed.
    """
    B, J = C.n_batch, C.n_joints
    G = B * J
    L = P.lanes
    Gp = In.cycles.shape[0]
    n_blocks = In.block_on.shape[0]
    s_up = np.zeros((B, J), dtype=np.int64)
    s_down = np.zeros((B, J), dtype=np.int64)
    delta = np.zeros((B, J))
    sign = np.zeros((B, J), dtype=np.int8)
    dopa = np.zeros((B, J, 2))
    err, idx = check_inputs(C, T, ang, tgt, r_up, r_dn, pl, act, keep)
    if err != 0:
        return err, idx, s_up, s_down, delta, sign, dopa
    per_joint = pl.shape[1] > 1
    sl = St.sign_latched
    # ---- 2. input codes; a run's first cycle latches the sign and magnitude of its inputs
    for b in range(B):
        for j in range(J):
            g = b * J + j
            In.in_steps[g, 0, 0] = C.d_steps  # first spike at the first grid stamp, d later
            In.in_steps[g, 1, 0] = C.d_steps
            In.in_steps[g, 0, 1] = C.d_steps + encode_steps_one(ang[b, j], C)
            In.in_steps[g, 1, 1] = C.d_steps + encode_steps_one(tgt[b, j], C)
    if C.fine:
        fine_input_steps(ang.reshape(G), tgt.reshape(G), C.angle_min_deg, C.fine_range_deg,
                         C.t_min_ms, C.t_cod_ms, C.h_ms, C.d_steps, T.fin_steps)
    for b in range(B):
        if not act[b] or T.run_started[b]:
            continue
        for j in range(J):
            g = b * J + j
            sl[g] = 1 if In.in_steps[g, 0, 1] >= In.in_steps[g, 1, 1] else -1
            T.mag_latched[g] = abs(In.in_steps[g, 0, 1] - In.in_steps[g, 1, 1])
            if C.fine:
                T.coarse_sign[g] = sl[g]
                T.fine_sign[g] = 1 if T.fin_steps[g, 0, 1] >= T.fin_steps[g, 1, 1] else -1
                T.fine_mag[g] = abs(T.fin_steps[g, 0, 1] - T.fin_steps[g, 1, 1])
                T.delta_deg[g], sl[g] = combine_one(
                    T.mag_latched[g] * C.deg_per_step, T.coarse_sign[g],
                    T.fine_mag[g] * C.deg_per_step_fine, T.fine_sign[g], C.fine_range_deg)
    for b in range(B):
        if act[b]:
            T.run_started[b] = True
    for g in range(G):
        T.sign_before[g] = sl[g]
        T.mag_before[g] = T.mag_latched[g]
    # ---- 3. the sources' means
    source_lambdas(C, T, sl, r_up, r_dn, pl, In.lam)
    # ---- 4. the networks and blocks to advance; the cycle counters and flags per network
    n_on = 0
    cyc0 = np.int64(0)
    for b in range(B):
        if act[b]:
            if n_on == 0:
                cyc0 = T.run_cycles[b]
            n_on += J
    for blk in range(n_blocks):
        In.block_on[blk] = False
    for g in range(Gp):
        In.cycles[g] = cyc0  # (padding and waiting lanes: the slot and parity of active runs)
    for b in range(B):
        for j in range(J):
            g = b * J + j
            In.plastic[g] = pl[b, j if per_joint else 0]
            In.keep_traces[g] = keep[b] or not act[b]
            if act[b]:
                In.cycles[g] = T.run_cycles[b]
                In.block_on[g // L] = True
    n_idle = 0
    for g in range(G):
        if not act[g // J] and In.block_on[g // L]:
            n_idle += 1
    idle = np.empty(n_idle, dtype=np.int64)
    n_idle = 0
    for g in range(G):
        if not act[g // J] and In.block_on[g // L]:
            idle[n_idle] = g
            n_idle += 1
    # ---- 5. every block's cycle
    parallel = n_on >= C.parallel_min_networks and n_threads > 1
    if n_idle > 0:
        run_blocks_keeping(P, St, In, Out, idle, parallel)
    elif parallel:
        run_cycle(P, St, In, Out)
    else:
        run_cycle_serial(P, St, In, Out)
    # ---- 6. outputs: latched magnitudes, counts, the fine block, counters, the decode
    on = np.zeros(G, dtype=np.bool_)
    out_sign = np.zeros(G, dtype=np.int64)
    for b in range(B):
        if not act[b]:
            continue
        for j in range(J):
            g = b * J + j
            on[g] = True
            out_sign[g] = Out.sign[g]
            if Out.sign[g] != 0:  # the block answered: latch its magnitude beside the sign
                T.mag_latched[g] = abs(In.in_steps[g, 0, 1] - In.in_steps[g, 1, 1])
            for i in range(T.last_counts.shape[1]):
                T.last_counts[g, i] = Out.nspk[g, i]
            s_up[b, j] = Out.s_up[g]
            s_down[b, j] = Out.s_down[g]
            delta[b, j] = C.gain_deg_per_spike * np.float64(Out.s_up[g] - Out.s_down[g])
            sign[b, j] = Out.sign[g]
            dopa[b, j, 0] = Out.dopa[g, 0]
            dopa[b, j, 1] = Out.dopa[g, 1]
    if C.fine:
        step0 = np.empty(G, dtype=np.int64)
        for g in range(G):
            step0[g] = T.run_cycles[g // J] * C.n_steps
            if on[g]:
                for i in range(N_STICK):
                    T.last_counts_fine[g, i] = 0
        fine_cycle(T.fine_sv, T.fine_sring, T.fine_scount, T.fin_steps, P.stick_prm,
                   P.stick_conn, P.stick_w, on, step0, C.n_steps, out_sign, T.mag_latched,
                   T.coarse_sign, T.fine_mag, T.fine_sign, T.delta_deg, sl,
                   C.deg_per_step, C.deg_per_step_fine, C.fine_range_deg, T.last_counts_fine)
    for b in range(B):
        if act[b]:
            T.run_cycles[b] += 1
        if not keep[b] and act[b]:
            for j in range(J):
                T.traces_kept[b * J + j] = False
    return 0, 0, s_up, s_down, delta, sign, dopa

