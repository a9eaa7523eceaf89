"""The batched per-joint networks (paper Fig. 2) on the numba engine: state, step, checkpoint.

Layout of one joint's network (``g = batch * n_joints + joint`` indexes every array's first axis):
iaf_psc_exp neurons ``[smaller N_s | greater N_s | up N_a | down N_a | reward_up N_r |
reward_down N_r]``, the 9 STICK neurons of the subtract block, and the plastic synapses
sensory (2 N_s) -> action (2 N_a) stored post-major, ``w[g, post, pre]``.

Order of one cycle (see :mod:`dreach.snn.kernels.cycle` for the per-step order): the subtract block
computes sign(angle - target) from this cycle's angles; the sensory population latched by the
*previous* cycle's sign (or, in the first cycle, by the sign of the initial angles) receives the
Poisson state drive; spikes of the action populations are counted and decoded.

Over 500 lines: the engine's Python side (spec -> parameters, the state, the per-cycle inputs)
is one class. The numbers it takes from the spec (propagators, the subtract block's wiring, the
interval code) are :mod:`.coding`; its memory layout and the bytes a spec implies :mod:`.memory`;
the checkpoint's format and checks :mod:`.checkpoint`; the compiled side, by phase, kernels/.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from ..exceptions import DreachError, SpecError, WeightsError
from ..spec import NetworkSpec
from . import kernels as K
from . import rng  # (importing kernels configures numba: flags, threading layer, cache)
from .checkpoint import (
    CHECKPOINT_VERSION,
    FINE_ARRAYS,
    NETWORK_ARRAYS,
    STATE_ARRAYS,
    check_checkpoint,
    checkpoint_version,
    stored_spec,
)
from .coding import (
    StepResult,
    combine_fine,
    encode_steps,
    iaf_propagators,
    stick_wiring,
)
from .memory import aligned_zeros, check_network_memory, lane_layout, row_length
from .weight_means import pathway_means_of

# STICK neuron constants the subtract block does not depend on (it uses V-synapses only).
STICK_TAU_M_MS = 100.0
STICK_TAU_F_MS = 20.0
PARALLEL_MIN_NETWORKS = 16  # fewer networks than this run on one thread
# Every value below this many e-foldings of decay is flushed before it can turn subnormal.
_ZERO_EFOLDS = 230.0


class JointNetworks:
    """Every joint's network of every batch member (run), advanced together one cycle per step()."""

    def __init__(self, net: NetworkSpec, n_batch: int, n_joints: int, seeds: Sequence[int]):
        if n_batch < 1 or n_joints < 1:
            raise DreachError(
                f"JointNetworks: n_batch ({n_batch}) and n_joints ({n_joints}) must be >= 1")
        if len(seeds) != n_batch:
            raise DreachError(f"JointNetworks: seeds: need one seed per batch member ({n_batch}), "
                              f"got {len(seeds)}")
        check_network_memory(net, n_batch, n_joints)
        self.net = net
        self.n_batch, self.n_joints = int(n_batch), int(n_joints)
        self.seeds = rng.seeds_array(seeds)
        pops = net.populations
        self.n_s, self.n_a, self.n_r = pops.sensory, pops.action, pops.reward
        self.n_pre, self.n_post = 2 * self.n_s, 2 * self.n_a
        self.n_iaf = self.n_pre + self.n_post + 2 * self.n_r
        self.h = net.resolution_ms
        self.n_steps = net.substeps_per_step
        self.d_steps = int(round(net.synapse.delay_ms / self.h))
        # each run's own cycle counter and whether it has latched its first sign: a run that waits
        # (``step(..., active=...)``) is not stepped, so runs can be at different cycles
        self.run_cycles = np.zeros(self.n_batch, dtype=np.int64)
        self.run_started = np.zeros(self.n_batch, dtype=bool)
        # per network: whether its eligibility traces are NEST's (False once stepped with
        # ``keep_traces`` off: then it may not learn again)
        self.traces_kept = np.ones(self.n_batch * self.n_joints, dtype=bool)
        self._build_params()
        self._alloc()
        self.last_inputs: dict | None = None
        # the magnitude of the subtract block's last output, latched with its sign: the interval
        # between its two output spikes minus T_min, in grid steps (|angle - target| / deg_per_step)
        self.mag_latched = np.zeros(n_batch * n_joints, dtype=np.int64)
        s = net.subtract
        self.deg_per_step = (s.angle_max_deg - s.angle_min_deg) * self.h / s.t_cod_ms
        # a second, fine subtract block (``subtract.fine_range_deg``): its state per network, its
        # latched output (magnitude in its grid steps, sign), the first block's latched sign, and
        # the |delta| in deg and sign the drive follows (:func:`combine_fine`)
        self.fine = s.fine_range_deg is not None
        if self.fine:
            G, r = n_batch * n_joints, self.r_stick
            self.deg_per_step_fine = s.fine_range_deg * self.h / s.t_cod_ms
            self.fine_sv = np.zeros((G, 4, K.N_STICK))
            self.fine_sring = np.zeros((G, r, 4, K.N_STICK))
            self.fine_scount = np.zeros((G, r), dtype=np.int64)
            self.fine_mag = np.zeros(G, dtype=np.int64)
            self.fine_sign = np.zeros(G, dtype=np.int64)
            self.coarse_sign = np.zeros(G, dtype=np.int64)
            self.delta_deg = np.zeros(G)
            self.last_counts_fine = np.zeros((G, K.N_STICK), dtype=np.int64)
        # spikes of every neuron in the last cycle: (G, n_iaf + 9), iaf first, then the STICK block
        self.last_counts = np.zeros((n_batch * n_joints, self.n_iaf + K.N_STICK), dtype=np.int64)
        self._step_buffers()

    @property
    def cycle(self) -> int:
        """The cycle counter (the largest run's when runs were stepped apart)."""
        return int(self.run_cycles.max())

    @cycle.setter
    def cycle(self, value: int) -> None:
        self.run_cycles[:] = int(value)

    @property
    def started(self) -> bool:
        """Whether every run has done its first cycle (and latched the sign of its angles)."""
        return bool(self.run_started.all())

    @started.setter
    def started(self, value: bool) -> None:
        self.run_started[:] = bool(value)

    @property
    def steps_apart_ok(self) -> bool:
        """Whether runs may be at different cycles (``step(..., active=...)``): the kernel shares
        a block's synaptic ring slot and source-hash parity, which agree for every cycle when
        ``n_steps`` is even and a multiple of the delay in steps (every preset)."""
        return self.n_steps % 2 == 0 and self.n_steps % self.d_steps == 0

    # ------------------------------------------------------------------ build
    def _build_params(self) -> None:
        net, h = self.net, self.h
        rows, taus = [], []
        sizes = (self.n_pre, self.n_post, 2 * self.n_r)
        for nrn in (net.sensory_neuron, net.action_neuron, net.reward_neuron):
            row, nref = iaf_propagators(nrn, h)
            rows.append(np.append(row, float(nref)))  # NREF: refractory steps (exact as float)
            taus += [nrn.tau_m_ms, nrn.tau_syn_ex_ms, nrn.tau_syn_in_ms]
        self.nprm = np.ascontiguousarray(np.array(rows))  # (3 types, 9 columns P22 .. NREF)
        type_hi = np.cumsum(sizes)
        self.two_ch = any(n.tau_syn_ex_ms != n.tau_syn_in_ms for n in
                          (net.sensory_neuron, net.action_neuron, net.reward_neuron))
        self.pop_sizes = [self.n_s, self.n_s, self.n_a, self.n_a, self.n_r, self.n_r]
        self.pop_w = np.array([net.state_drive.weight_pa] * 2 + [net.exploration.weight_pa] * 2
                              + [net.reward_drive.weight_pa] * 2)
        self.stick_conn, self.stick_w = stick_wiring(net)
        self.r_stick = int(self.stick_conn[:, 2].max())
        hf = h / STICK_TAU_M_MS
        pf = STICK_TAU_F_MS / STICK_TAU_M_MS * -math.expm1(-h / STICK_TAU_F_MS)
        self.stick_prm = np.array([hf, pf,
                                   math.exp(-h / STICK_TAU_F_MS), net.subtract.v_t_mv])
        # the subtract block's whole activity must fit in one cycle
        s = net.subtract
        last_ms = (self.d_steps * h + s.t_min_ms + s.t_cod_ms + 2 * s.t_syn_ms + s.t_min_ms
                   + 3 * s.t_syn_ms + 2 * s.t_neu_ms + s.t_syn_ms + h)
        if last_ms >= net.step_ms:
            raise SpecError(
                f"network.subtract: t_min_ms + t_cod_ms ({s.t_min_ms} + {s.t_cod_ms}) leave the "
                f"subtract block's activity ({last_ms:.1f} ms) longer than step_ms ({net.step_ms})"
            )
        sy = net.synapse
        self.syn_prm = np.array([sy.w_min, sy.w_max, 1.0 / sy.tau_n_ms,
                                 sy.b * sy.tau_c_ms * -math.expm1(-h / sy.tau_c_ms)])
        t = (np.arange(self.n_steps) + 1) * h
        kappa = 1.0 / sy.tau_c_ms + 1.0 / sy.tau_n_ms
        tab = np.empty((self.n_steps, 8))
        tab[:, K.EXP_M_C] = np.exp(-t / sy.tau_c_ms)
        tab[:, K.EXP_P_C] = np.exp(t / sy.tau_c_ms)
        tab[:, K.EXP_P_PLUS] = np.exp(t / sy.tau_plus_ms)
        tab[:, K.EXP_P_MINUS] = np.exp(t / sy.tau_minus_ms)
        tab[:, K.FAC] = sy.a_plus * np.exp(t / sy.tau_c_ms - t / sy.tau_plus_ms)
        tab[:, K.DEP] = sy.a_minus * np.exp(t / sy.tau_c_ms - t / sy.tau_minus_ms)
        tab[:, K.N_DECAY] = math.exp(-kappa * h)
        tab[:, K.N_GAIN] = -math.expm1(-kappa * h) / kappa
        self.tab = tab
        self.trig_steps = max(1, int(round(1.0 / h)))
        self.flush_each = bool(sy.b != 0.0)
        # steps a value can decay before it must be flushed (0: only at the cycle end)
        every = int(_ZERO_EFOLDS * min(taus) / h)
        zero_every = max(1, every) if every < self.n_steps else 0
        G = self.n_batch * self.n_joints
        self.n_blocks, self.lanes = lane_layout(G, self.n_iaf)
        L = self.lanes
        k = np.arange(self.n_iaf * L)
        self.params = K.Params(
            n_steps=int(self.n_steps), d_steps=int(self.d_steps), n_s=int(self.n_s),
            n_a=int(self.n_a), n_r=int(self.n_r), lanes=int(L), two_ch=bool(self.two_ch),
            zero_every=int(zero_every),
            type_lo=np.ascontiguousarray(type_hi - np.array(sizes), dtype=np.int64),
            type_hi=np.ascontiguousarray(type_hi, dtype=np.int64), nprm=self.nprm,
            pop_lo=np.ascontiguousarray(np.cumsum([0] + self.pop_sizes[:-1]), dtype=np.int64),
            pop_n=np.array(self.pop_sizes, dtype=np.int64), pop_w=self.pop_w,
            w_wta=float(net.wta_weight_pa), stick_conn=self.stick_conn, stick_w=self.stick_w,
            stick_prm=self.stick_prm, syn_prm=self.syn_prm, tab=self.tab,
            trig_steps=int(self.trig_steps), flush_each=bool(self.flush_each),
            neuron_of=np.ascontiguousarray(k // L, dtype=np.int64),
            lane_of=np.ascontiguousarray(k % L, dtype=np.int64),
        )

    def _alloc(self) -> None:
        G, ni, d = self.n_batch * self.n_joints, self.n_iaf, self.d_steps
        B, L = self.n_blocks, self.lanes
        gp = B * L  # networks with the padding lanes of the last block
        sy = self.net.synapse
        w0 = rng.initial_weights(self.seeds, self.n_joints, self.n_pre, self.n_post,
                                 sy.w_init_min, sy.w_init_max)
        w = np.zeros((gp, self.n_post, self.n_pre))
        w[:G] = w0.reshape(G, self.n_pre, self.n_post).transpose(0, 2, 1)
        nr = row_length(ni, L)  # (the kernel uses the first ni * L entries of a row)
        self.state = K.State(
            S=aligned_zeros((B, 4, nr)), ring=aligned_zeros((B, d, 2, nr)),
            sv=np.zeros((gp, 4, K.N_STICK)), sring=np.zeros((gp, self.r_stick, 4, K.N_STICK)),
            scount=np.zeros((gp, self.r_stick), dtype=np.int64),
            kplus=np.zeros((gp, self.n_pre)), kminus=np.zeros((gp, self.n_post)),
            w=w, ct=np.zeros((gp, self.n_post, self.n_pre)),
            pring=np.zeros((gp, d, self.n_post), dtype=np.int64),
            pcount=np.zeros((gp, d), dtype=np.int64), dring=np.zeros((gp, d, 2)),
            n_vt=np.zeros((gp, 2)), sign_latched=np.zeros(gp, dtype=np.int64),
            src_key=aligned_zeros((B, nr), dtype=np.uint64),
            src_key_big=aligned_zeros((B, nr), dtype=np.uint64),
        )
        self._seeds_g = np.zeros(gp, dtype=np.uint64)
        self._seeds_g[:G] = np.repeat(self.seeds, self.n_joints)
        self._joints_g = np.zeros(gp, dtype=np.int64)
        self._joints_g[:G] = np.tile(np.arange(self.n_joints), self.n_batch)
        self._source_keys()

    def _step_buffers(self) -> None:
        """The compiled step's constants, bookkeeping views and per-cycle input and output arrays
        (kept across cycles: a cycle allocates only its result). Called again whenever an array
        it refers to is replaced (``load_state_dict``'s seeds)."""
        net, s, gs = self.net, self.net.subtract, self.net.graded_state
        G, gp = self.n_batch * self.n_joints, self.n_blocks * self.lanes
        full = net.state_drive.rate_hz
        self._const = K.StepConst(
            n_batch=self.n_batch, n_joints=self.n_joints, n_steps=int(self.n_steps),
            d_steps=int(self.d_steps), h_ms=float(self.h), angle_min_deg=float(s.angle_min_deg),
            angle_max_deg=float(s.angle_max_deg), t_min_ms=float(s.t_min_ms),
            t_cod_ms=float(s.t_cod_ms), deg_per_step=float(self.deg_per_step), fine=self.fine,
            fine_range_deg=float(s.fine_range_deg or 0.0),
            deg_per_step_fine=float(self.deg_per_step_fine) if self.fine else 0.0,
            graded=gs is not None, full_deg=float(gs.full_deg) if gs else 1.0,
            min_rate_hz=float(min(gs.min_rate_hz, full)) if gs else 0.0,
            graded_exploration=bool(gs is not None and gs.exploration),
            learning_floor=float(gs.learning_floor) if gs else 0.0, state_rate_hz=float(full),
            explore_rate_hz=float(net.exploration.rate_hz),
            reward_rate_hz=float(net.reward_drive.rate_hz),
            gain_deg_per_spike=float(net.gain_deg_per_spike), steps_apart_ok=self.steps_apart_ok,
            parallel_min_networks=PARALLEL_MIN_NETWORKS)
        r = self.r_stick
        none = {"fin_steps": np.zeros((0, 2, 2), dtype=np.int64),
                "fine_sv": np.zeros((0, 4, K.N_STICK)), "fine_sring": np.zeros((0, r, 4, K.N_STICK)),
                "fine_scount": np.zeros((0, r), dtype=np.int64),
                "fine_mag": np.zeros(0, dtype=np.int64), "fine_sign": np.zeros(0, dtype=np.int64),
                "coarse_sign": np.zeros(0, dtype=np.int64), "delta_deg": np.zeros(0),
                "last_counts_fine": np.zeros((0, K.N_STICK), dtype=np.int64)}
        if self.fine and not hasattr(self, "_fin_steps"):
            self._fin_steps = np.zeros((G, 2, 2), dtype=np.int64)
        fine = {k: (getattr(self, k) if k != "fin_steps" else self._fin_steps) if self.fine
                else v for k, v in none.items()}
        self._bk = K.StepState(
            seeds=self.seeds, run_cycles=self.run_cycles, run_started=self.run_started,
            traces_kept=self.traces_kept, mag_latched=self.mag_latched,
            last_counts=self.last_counts, sign_before=np.zeros(G, dtype=np.int64),
            mag_before=np.zeros(G, dtype=np.int64), **fine)
        if not hasattr(self, "_cin"):
            in_steps = np.full((gp, 2, 2), -1, dtype=np.int64)
            self._cin = K.CycleIn(
                cycles=np.zeros(gp, dtype=np.int64), block_on=np.zeros(self.n_blocks, dtype=bool),
                seeds=self._seeds_g, joints=self._joints_g, plastic=np.zeros(gp, dtype=bool),
                keep_traces=np.ones(gp, dtype=bool), lam=np.zeros((gp, 6)), in_steps=in_steps)
            self._cout = K.CycleOut(
                s_up=np.zeros(gp, dtype=np.int64), s_down=np.zeros(gp, dtype=np.int64),
                sign=np.zeros(gp, dtype=np.int64), dopa=np.zeros((gp, 2)),
                nspk=np.zeros((gp, self.n_iaf + K.N_STICK), dtype=np.int64),
                rec=np.zeros((gp, 0, 0), dtype=np.int32),
                rec_spk=np.zeros((gp, 0, 0), dtype=np.bool_))
            self._all_runs = np.ones(self.n_batch, dtype=bool)

    def _source_keys(self) -> None:
        """Each neuron's Poisson-source stream keys (seed, joint, neuron), in the block layout."""
        G, L = self.n_batch * self.n_joints, self.lanes
        K.source_keys(self._seeds_g, self._joints_g, G, L, self.n_iaf, self.state.src_key,
                      self.state.src_key_big)

    def __getattr__(self, name):
        # the per-network state arrays by name (views of the real networks, padding excluded)
        if name in NETWORK_ARRAYS and "state" in self.__dict__:
            return getattr(self.__dict__["state"], name)[: self.n_batch * self.n_joints]
        raise AttributeError(name)

    def _blocked_to_networks(self, x: np.ndarray) -> np.ndarray:
        """(B, ..., row) block array -> (G, ..., n_iaf) per network (a copy)."""
        B, L, ni = self.n_blocks, self.lanes, self.n_iaf
        mid = x.shape[1:-1]
        y = x[..., : ni * L].reshape(B, *mid, ni, L)
        y = np.moveaxis(y, -1, 1).reshape(B * L, *mid, ni)
        return np.ascontiguousarray(y[: self.n_batch * self.n_joints])

    def _networks_to_blocked(self, y: np.ndarray, out: np.ndarray) -> None:
        """Inverse of :meth:`_blocked_to_networks`, written into ``out`` (padding lanes and
        columns zero)."""
        B, L, ni = self.n_blocks, self.lanes, self.n_iaf
        mid = out.shape[1:-1]
        full = np.zeros((B * L, *mid, ni))
        full[: y.shape[0]] = y
        out[..., ni * L:] = 0.0
        out[..., : ni * L] = np.moveaxis(full.reshape(B, L, *mid, ni), 1, -1).reshape(
            (B, *mid, ni * L))

    # ------------------------------------------------------------------ inputs
    def _check_inputs(self, angle_deg, target_deg, reward_up, reward_down, plastic, active=None,
                      keep_traces=None):
        """The step's inputs checked in numpy as :meth:`step` and the compiled step check them
        (the NEST backend's): the shapes (:meth:`_shaped_inputs`, then ``active`` and
        ``keep_traces``), then the first non-finite value and the first reward outside [0, 1] in
        the compiled scan's order (run, joint, then angle, target, reward_up, reward_down), with
        its message. Returns the four (n_batch, n_joints) float arrays and ``plastic`` as (G,)
        bool, False for the networks of runs not ``active``."""
        ang, tgt, r_up, r_dn, pl = self._shaped_inputs(angle_deg, target_deg, reward_up,
                                                       reward_down, plastic)
        act = None if active is None else self._flags("active", active)
        if keep_traces is not None:
            self._flags("keep_traces", keep_traces)
        vals = np.stack((ang, tgt, r_up, r_dn), axis=-1)  # (B, J, 4): the compiled scan order
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise self._step_error(K.ERR_NONFINITE, int(bad[0] % 4))
        rewards = vals[..., 2:]
        bad = np.flatnonzero((rewards < 0.0) | (rewards > 1.0))
        if bad.size:
            raise self._step_error(K.ERR_REWARD_RANGE, 2 + int(bad[0] % 2))
        pl = np.broadcast_to(pl, (self.n_batch, self.n_joints))
        if act is not None:
            pl = pl & act[:, None]
        return [ang, tgt, r_up, r_dn, np.ascontiguousarray(pl).reshape(-1)]

    def input_steps(self, angle_deg: np.ndarray, target_deg: np.ndarray,
                    fine: bool = False) -> np.ndarray:
        """(G, 2, 2) arrival steps of the input neurons' kicks (input1 = angle, input2 = target)
        onto the subtract block, or with ``fine`` onto the fine block."""
        g = self.n_batch * self.n_joints
        if fine:  # (encode_fine_steps in one compiled call)
            s = self.net.subtract
            st = np.empty((g, 2, 2), dtype=np.int64)
            K.fine_input_steps(np.ascontiguousarray(angle_deg, dtype=np.float64).reshape(g),
                               np.ascontiguousarray(target_deg, dtype=np.float64).reshape(g),
                               s.angle_min_deg, s.fine_range_deg, s.t_min_ms, s.t_cod_ms, self.h,
                               self.d_steps, st)
            return st
        n1 = encode_steps(self.net, angle_deg).reshape(g)
        n2 = encode_steps(self.net, target_deg).reshape(g)
        st = np.empty((g, 2, 2), dtype=np.int64)
        st[:, :, 0] = self.d_steps  # first spike emitted at the first grid stamp, arrives d later
        st[:, 0, 1] = self.d_steps + n1
        st[:, 1, 1] = self.d_steps + n2
        return st

    def latched_delta_deg(self) -> np.ndarray:
        """(G,) the latched |angle - target| the drive follows, in deg: the subtract block's
        magnitude, or with a fine block :func:`combine_fine`'s."""
        return self.delta_deg if self.fine else self.mag_latched * self.deg_per_step

    def graded_fraction(self) -> np.ndarray:
        """(G,) min(1, |delta| / full_deg) of the latched subtract-block magnitude (needs
        ``graded_state``)."""
        return np.minimum(1.0, self.latched_delta_deg() / self.net.graded_state.full_deg)

    def state_rates_hz(self) -> np.ndarray:
        """(G,) rate of the state drive onto the latched sensory population: the paper's fixed
        ``state_drive.rate_hz``, or with ``graded_state`` 0 at |delta| = 0 and else
        min_rate_hz + (rate_hz - min_rate_hz) * min(1, |delta| / full_deg)."""
        net, gs = self.net, self.net.graded_state
        full = net.state_drive.rate_hz
        if gs is None:
            return np.full(self.n_batch * self.n_joints, full)
        lo = min(gs.min_rate_hz, full)
        return np.where(self.latched_delta_deg() > 0, lo + (full - lo) * self.graded_fraction(),
                        0.0)

    def source_lambdas(self, reward_up: np.ndarray, reward_down: np.ndarray,
                       plastic: np.ndarray | None = None) -> np.ndarray:
        """(G, 6) Poisson mean per step of each population's source in this cycle."""
        net, g = self.net, self.n_batch * self.n_joints
        hs = self.h / 1000.0
        lam = np.zeros((g, 6))
        state = self.state_rates_hz() * hs
        lam[:, 0] = np.where(self.sign_latched < 0, state, 0.0)
        lam[:, 1] = np.where(self.sign_latched > 0, state, 0.0)
        u = np.empty((self.n_batch, self.n_joints, 2))
        for c in np.unique(self.run_cycles):  # each run's uniforms of its own cycle
            rows = self.run_cycles == c
            u[rows] = rng.exploration_uniforms(self.seeds[rows], self.n_joints, int(c))
        u = u.reshape(g, 2)
        lam[:, 2:4] = u * net.exploration.rate_hz * hs
        if net.graded_state is not None and net.graded_state.exploration:
            frac = self.graded_fraction()
            if plastic is not None and net.graded_state.learning_floor > 0:
                frac = np.where(plastic, np.maximum(frac, net.graded_state.learning_floor), frac)
            lam[:, 2:4] *= frac[:, None]
        lam[:, 4] = reward_up.reshape(g) * net.reward_drive.rate_hz * hs
        lam[:, 5] = reward_down.reshape(g) * net.reward_drive.rate_hz * hs
        return lam

    # ------------------------------------------------------------------ step
    def _input(self, name: str, a) -> np.ndarray:
        """``a`` as a writable C-contiguous float64 (n_batch, n_joints) array (the shape checked
        here, the values in the compiled step)."""
        arr = np.asarray(a, dtype=np.float64)  # (before the copy: a scalar keeps its shape ())
        if arr.shape != (self.n_batch, self.n_joints):
            raise DreachError(f"JointNetworks.step: {name} must have shape "
                              f"{(self.n_batch, self.n_joints)}, got {arr.shape}")
        arr = np.ascontiguousarray(arr)
        return arr if arr.flags.writeable else arr.copy()

    def _flags(self, name: str, a) -> np.ndarray:
        arr = np.asarray(a, dtype=np.bool_)
        if arr.shape != (self.n_batch,):
            raise DreachError(f"JointNetworks.step: {name} must have shape ({self.n_batch},), "
                              f"got {arr.shape}")
        arr = np.ascontiguousarray(arr)
        return arr if arr.flags.writeable else arr.copy()

    def _shaped_inputs(self, angle_deg, target_deg, reward_up, reward_down, plastic):
        """The step's shape checks, in order (the four inputs, then ``plastic``): the four as
        (n_batch, n_joints) float64 arrays (:meth:`_input`), ``plastic`` as a fresh C-ordered
        bool (n_batch, 1) or (n_batch, n_joints) array (never a buffer of the caller's)."""
        B, J = self.n_batch, self.n_joints
        ang = self._input("angle_deg", angle_deg)
        tgt = self._input("target_deg", target_deg)
        r_up = self._input("reward_up", reward_up)
        r_dn = self._input("reward_down", reward_down)
        pl = np.asarray(plastic, dtype=np.bool_)
        if pl.shape == (B,):
            pl = pl.reshape(B, 1)
        elif pl.shape != (B, J):
            raise DreachError(f"JointNetworks.step: plastic must have shape ({B},) or {(B, J)}, "
                              f"got {pl.shape}")
        return ang, tgt, r_up, r_dn, np.array(pl, order="C")

    def _step_error(self, code: int, index: int) -> DreachError:
        """The message of the compiled step's error ``code`` (:mod:`.kernels.step`)."""
        names = ("angle_deg", "target_deg", "reward_up", "reward_down")
        if code == K.ERR_NONFINITE:
            return DreachError(f"JointNetworks.step: {names[index]} contains NaN or inf")
        if code == K.ERR_REWARD_RANGE:
            return DreachError(f"JointNetworks.step: {names[index]} must lie in [0, 1]")
        if code == K.ERR_STALE:
            b, j = divmod(index, self.n_joints)
            return DreachError(f"JointNetworks.step: run {b} joint {j} is plastic, but its "
                               "eligibility traces are not kept (keep_traces False now or in an "
                               "earlier cycle); a network frozen for good cannot learn again")
        return DreachError(
            f"JointNetworks.step: runs at different cycles need n_steps ({self.n_steps}) even "
            f"and a multiple of the delay ({self.d_steps} steps); use one engine per run")

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic, active=None, *,
             keep_traces=None, record_inputs: bool = False) -> StepResult:
        """Advance every (active) network by one cycle, in one compiled call
        (:func:`dreach.snn.kernels.step.engine_step`); see the module docstring for the order.

        Args:
            angle_deg, target_deg, reward_up, reward_down: float (n_batch, n_joints); rewards
                in [0, 1].
            plastic: bool (n_batch,) per run or (n_batch, n_joints) per joint network; False
                freezes that network's weights exactly (traces evolve).
            active: bool (n_batch,) or None (all): only these runs advance; the others keep their
                state and cycle counter untouched and return zero counts.
            keep_traces: bool (n_batch,) or None (all): False for a run that will never learn
                again (a frozen evaluation): its networks' eligibility traces c, K_plus, K_minus
                are then not updated, which changes none of its spikes or weights (nothing reads
                the traces while the weights are frozen) and saves the per-spike trace work. Such
                a network may not be stepped plastic afterwards (DreachError).
            record_inputs: keep the drawn source counts and subtract-block kicks in ``last_inputs``.
        """
        B, J = self.n_batch, self.n_joints
        ang, tgt, r_up, r_dn, pl = self._shaped_inputs(angle_deg, target_deg, reward_up,
                                                       reward_down, plastic)
        act = self._all_runs if active is None else self._flags("active", active)
        keep = self._all_runs if keep_traces is None else self._flags("keep_traces", keep_traces)
        out = self._cout
        if record_inputs:
            gp, cycle = out.s_up.shape[0], self.cycle
            out = out._replace(rec=np.zeros((gp, self.n_iaf, self.n_steps), dtype=np.int32),
                               rec_spk=np.zeros((gp, self.n_iaf + K.N_STICK, self.n_steps),
                                                dtype=np.bool_))
        err, index, s_up, s_down, delta, sign, dopa = K.engine_step(
            self.params, self.state, self._cin, out, self._const, self._bk, ang, tgt, r_up, r_dn,
            pl, act, keep, numba.get_num_threads())
        if err:
            raise self._step_error(err, index)
        if record_inputs:
            g, bk = B * J, self._bk
            self.last_inputs = {"counts": out.rec[:g], "spikes": out.rec_spk[:g],
                                "in_steps": self._cin.in_steps[:g].copy(),
                                "lam": self._cin.lam[:g].copy(),
                                "sign_latched": bk.sign_before.copy(),
                                "mag_latched": bk.mag_before.copy(), "cycle": cycle}
        return StepResult(s_up, s_down, delta, sign, dopa)


    def _combine_fine(self, idx: np.ndarray) -> None:
        """The |delta| and sign the drive follows for networks ``idx`` (:func:`combine_fine`)."""
        d, sg = combine_fine(self.mag_latched[idx] * self.deg_per_step, self.coarse_sign[idx],
                             self.fine_mag[idx] * self.deg_per_step_fine, self.fine_sign[idx],
                             self.net.subtract.fine_range_deg)
        self.delta_deg[idx] = d
        self.sign_latched[idx] = sg

    @property
    def v(self) -> np.ndarray:
        """(G, n_iaf) membrane potentials relative to E_L (a copy)."""
        return self._blocked_to_networks(self.state.S)[:, K.V]

    @property
    def i_ex(self) -> np.ndarray:
        """(G, n_iaf) excitatory synaptic currents (pA, a copy); the summed current when
        tau_syn_ex == tau_syn_in (every preset), where the engine keeps one."""
        return self._blocked_to_networks(self.state.S)[:, K.I_EX]

    @property
    def i_in(self) -> np.ndarray:
        """(G, n_iaf) inhibitory synaptic currents (pA, a copy; 0 when summed into ``i_ex``)."""
        return self._blocked_to_networks(self.state.S)[:, K.I_IN]

    POPULATIONS = ("smaller", "greater", "up", "down", "reward_up", "reward_down", "output+",
                   "output-")

    def population_counts(self, per_neuron: np.ndarray | None = None) -> np.ndarray:
        """(n_batch, n_joints, 8) spikes per population in the last cycle, see ``POPULATIONS``."""
        c = self.last_counts if per_neuron is None else per_neuron
        edges = np.cumsum([0] + self.pop_sizes)
        out = np.stack([c[:, edges[k] : edges[k + 1]].sum(axis=1) for k in range(6)]
                       + [c[:, self.n_iaf + K.OUT_PLUS], c[:, self.n_iaf + K.OUT_MINUS]], axis=1)
        return out.reshape(self.n_batch, self.n_joints, 8)

    # ------------------------------------------------------------------ weights
    def weights(self) -> np.ndarray:
        """(n_batch, n_joints, 2 N_s, 2 N_a) weights [pre: smaller, greater; post: up, down]."""
        w = self.w.reshape(self.n_batch, self.n_joints, self.n_post, self.n_pre)
        return np.ascontiguousarray(w.transpose(0, 1, 3, 2))

    def weight_means(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean weight onto up and onto down, each (n_batch, n_joints): two new arrays (the means
        of a view of the weights, which are not copied)."""
        w = self.w.reshape(self.n_batch, self.n_joints, self.n_post, self.n_pre)
        return w[:, :, : self.n_a].mean(axis=(2, 3)), w[:, :, self.n_a :].mean(axis=(2, 3))

    def pathway_means(self, runs: np.ndarray | None = None) -> np.ndarray:
        """(n_batch, n_joints, 4) mean weight of each sensory -> action pathway of the ``runs``
        (bool (n_batch,); None: all; the others zeros), read in place
        (:func:`.weight_means.pathway_means_of`: :func:`.coding.pathway_means` of
        :meth:`weights`, bit for bit)."""
        B, J = self.n_batch, self.n_joints
        rows = np.ones(B, dtype=bool) if runs is None else np.asarray(runs, dtype=bool)
        networks = (np.flatnonzero(rows)[:, None] * J + np.arange(J)).reshape(-1)
        means = np.empty((networks.size, 4))
        pathway_means_of(self.w, networks, self.n_s, self.n_a, means)
        out = np.zeros((B, J, 4))
        out[rows] = means.reshape(-1, J, 4)
        return out

    # ------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict[str, np.ndarray]:
        """Every state array (per network), cycle counter, seeds and spec fingerprint (copies)."""
        d = {k: getattr(self, k).copy() for k in NETWORK_ARRAYS}
        d["st"] = self._blocked_to_networks(self.state.S)
        d["ring"] = self._blocked_to_networks(self.state.ring)
        d["cycle"] = np.array(self.cycle, dtype=np.int64)
        d["run_cycles"] = self.run_cycles.copy()
        d["started"] = np.array(bool(self.run_started[0]))
        if not np.all(self.run_started == self.run_started[0]):
            d["per_run/started"] = self.run_started.copy()
        d["traces_kept"] = self.traces_kept.copy()
        d["mag_latched"] = self.mag_latched.copy()
        if self.fine:
            for k in FINE_ARRAYS:
                d[f"fine/{k}"] = getattr(self, k).copy()
        d["seeds"] = self.seeds.copy()
        d["shape"] = np.array([self.n_batch, self.n_joints], dtype=np.int64)
        d["spec"] = np.array(stored_spec(self.net))
        d["version"] = np.array(CHECKPOINT_VERSION)
        return d

    def load_state_dict(self, d) -> None:
        """Restore a state_dict bit-exactly; WeightsError if it belongs to another network or is
        of a format version this engine does not read."""
        checkpoint_version(d)
        check_checkpoint(d, (*STATE_ARRAYS, "cycle", "seeds"), self.n_batch, self.n_joints,
                         self.net)
        G, ni, d_steps = self.n_batch * self.n_joints, self.n_iaf, self.d_steps
        expect = {"st": ((G, 4, ni), np.float64), "ring": ((G, d_steps, 2, ni), np.float64)}
        for k in NETWORK_ARRAYS:
            cur = getattr(self, k)
            expect[k] = (cur.shape, cur.dtype)
        if self.fine:
            for k in FINE_ARRAYS:
                if f"fine/{k}" not in d:
                    raise WeightsError(f"checkpoint: missing array fine/{k} (the fine block)")
                cur = getattr(self, k)
                expect[f"fine/{k}"] = (cur.shape, cur.dtype)
        for k, (shape, dtype) in expect.items():
            new = np.asarray(d[k])
            if new.shape != shape or new.dtype != dtype:
                raise WeightsError(f"checkpoint: array {k} has shape {new.shape} {new.dtype}, "
                                   f"expected {shape} {np.dtype(dtype)}")
        try:  # every check before anything is written: a bad checkpoint leaves the engine as it was
            cycles = np.asarray(d.get("run_cycles", np.full(self.n_batch, int(np.asarray(d["cycle"])))),
                                dtype=np.int64).reshape(-1)
            started = np.asarray(d.get("per_run/started",
                                       np.full(self.n_batch, bool(np.asarray(d.get("started", True))))),
                                 dtype=bool).reshape(-1)
            kept = np.asarray(d.get("traces_kept", np.ones(G, dtype=bool)))
            mag = np.asarray(d.get("mag_latched", np.zeros(G, dtype=np.int64)), dtype=np.int64)
        except (TypeError, ValueError):
            cycles = started = kept = mag = np.zeros(0)
        if cycles.shape != (self.n_batch,) or started.shape != (self.n_batch,) or cycles.min() < 0:
            raise WeightsError(f"checkpoint: run_cycles/started must hold {self.n_batch} values "
                               f"(cycles integers >= 0)")
        if mag.shape != (G,) or mag.min(initial=0) < 0:
            raise WeightsError(f"checkpoint: mag_latched must be {G} integers >= 0")
        if kept.shape != (G,) or kept.dtype != np.bool_:
            raise WeightsError(f"checkpoint: traces_kept must be {G} booleans, got {kept.shape} "
                               f"{kept.dtype}")
        for k in NETWORK_ARRAYS:
            getattr(self, k)[...] = np.asarray(d[k])
        self._networks_to_blocked(np.asarray(d["st"]), self.state.S)
        self._networks_to_blocked(np.asarray(d["ring"]), self.state.ring)
        self.run_cycles[:] = cycles
        self.run_started[:] = started
        self.traces_kept[:] = kept
        self.mag_latched[:] = mag
        if self.fine:
            for k in FINE_ARRAYS:
                getattr(self, k)[...] = np.asarray(d[f"fine/{k}"])
        self.seeds = np.ascontiguousarray(np.asarray(d["seeds"], dtype=np.uint64))
        self._seeds_g[:G] = np.repeat(self.seeds, self.n_joints)
        self._source_keys()
        self._step_buffers()

    @classmethod
    def load(cls, path, net: NetworkSpec) -> JointNetworks:
        """A network restored from an .npz checkpoint (:func:`dreach.loop.build.save_weights` writes them)."""
        try:
            with np.load(Path(path), allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise WeightsError(f"{path}: checkpoint not found") from None
        except (OSError, ValueError) as exc:
            raise WeightsError(f"{path}: not a readable .npz checkpoint ({exc})") from None
        if "shape" not in d or "seeds" not in d:
            raise WeightsError(f"{path}: not a dreach engine checkpoint (no shape/seeds)")
        n_batch, n_joints = (int(x) for x in d["shape"])
        obj = cls(net, n_batch, n_joints, [int(s) for s in d["seeds"]])
        obj.load_state_dict(d)
        return obj
