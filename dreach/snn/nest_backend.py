"""The same per-joint networks built in NEST 3.10, fed the engine's own random input trains.

Every Poisson source of the numba engine becomes one ``spike_generator`` per target neuron whose
spike times and multiplicities are drawn by :func:`dreach.snn.rng.draw_source_counts` (the very
draws the engine makes in-kernel), set between cycles. The subtract block is 9 ``iaf_psc_delta``
neurons with E_L = 0, V_reset = 0, V_th = V_t, C_m = 1, t_ref = 0 and a tau_m so large that
NEST's propagator exp(-h/tau_m) is exactly 1.0: V-synapses without any leak.

One cycle is ``nest.Prepare(); nest.Run(step_ms); nest.Cleanup()`` (NEST's own ``Simulate`` in
three calls), so that the spike recorder can be emptied after each cycle: the cost of a cycle does
not grow with the cycles already run.

Frozen cycles (``plastic = False``), exactly as the engine freezes them: the run's synapse models
are pointed at a volume transmitter that receives no spikes, with their synapses' dopamine trace
``n`` set to 0 and the baseline ``b`` to 0. NEST's weight change over an interval is
``-c0 (n0 / kappa expm1(-kappa dt) - b tau_c expm1(-dt/tau_c))`` (kappa = 1/tau_c + 1/tau_n),
exactly 0 with n0 = b = 0, while the eligibility ``c`` and ``K_plus`` evolve as in a plastic
cycle. The true ``n`` of each volume transmitter is carried on meanwhile by
:func:`nest_dopamine_trace` (NEST's own sequence of operations) and written back into the
synapses when learning resumes.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Sequence

import numpy as np

from ..exceptions import DreachError, WeightsError
from ..spec import NetworkSpec
from . import rng
from .checkpoint import check_checkpoint, stored_spec
from .coding import StepResult, decode, output_magnitude, pathway_means
from .nest_support import block_output, iaf_params, nest_dopamine_trace, syn_set, syn_values, vt_step_means
from .network import JointNetworks


def import_nest():
    """The nest module, imported with its start-up banner on stderr: stdout is the command's
    output (a table, a JSON line), the banner is not (its C++ and Python prints both move)."""
    if sys.modules.get("nest") is not None:  # (None there: blocked, the import below raises)
        return sys.modules["nest"]
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        # deferred: nest is optional (the package works without it); it loads when a NEST engine is used
        import nest
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    return nest


NEST_MAX_NETWORKS = 200  # each VT needs its own stdp_dopamine_synapse copy (NEST: 511 models)
STICK_NEST_TAU_M_MS = 1.0e300  # exp(-0.1 / 1e300) == 1.0 in double precision: no leak at all
OUT_PLUS, OUT_MINUS = 6, 7  # subtract-block neurons whose first spike gives the sign


class NestJointNetworks:
    """NEST twin of :class:`~dreach.snn.network.JointNetworks` (same constructor, step, weights).

    Only one instance can live in a process (building one resets the NEST kernel).
    """

    # The closed loop's step log takes the weight means every this many cycles on this backend:
    # reading NEST's weights costs ~3 us per synapse, a fifth of a cycle's simulation.
    weights_every = 10

    def __init__(self, net: NetworkSpec, n_batch: int, n_joints: int, seeds: Sequence[int],
                 threads: int = 1):
        nest = import_nest()

        if n_batch * n_joints > NEST_MAX_NETWORKS:
            raise DreachError(
                f"NEST backend: {n_batch} runs x {n_joints} joints = {n_batch * n_joints} "
                f"networks; allowed at most {NEST_MAX_NETWORKS} (two synapse models per network, "
                "NEST's limit is 511 models)")
        self.nest = nest
        self.net = net
        # the numba engine object only supplies parameters, encodings and source rates here
        self.aux = JointNetworks(net, n_batch, n_joints, seeds)
        self.n_batch, self.n_joints = self.aux.n_batch, self.aux.n_joints
        self.seeds = self.aux.seeds
        self.G = self.n_batch * self.n_joints
        self.cycle = 0
        self.started = False
        self.sign_latched = np.zeros(self.G, dtype=np.int64)
        self.mag_latched = np.zeros(self.G, dtype=np.int64)  # output interval - T_min, in steps
        self.n_vt = np.zeros((self.G, 2))
        self.pending_dopa = np.zeros((self.G, 2, self.aux.d_steps + 1))
        self.frozen = np.zeros(self.G, dtype=bool)  # synapses on the silent VT
        self.n_frozen = np.zeros((self.G, 2))  # NEST's n of each VT, carried while frozen
        self.last_run_s = math.nan  # wall seconds of the last nest.Run alone
        self.last_counts = np.zeros((self.G, self.aux.n_iaf + 9), dtype=np.int64)
        # the fine subtract block (``subtract.fine_range_deg``): its latched sign and magnitude
        self.fine = self.aux.fine
        self.fine_sign = np.zeros(self.G, dtype=np.int64)
        self.fine_mag = np.zeros(self.G, dtype=np.int64)
        self._build(threads)

    # ------------------------------------------------------------------ build
    def _build(self, threads: int) -> None:
        nest, net, a = self.nest, self.net, self.aux
        nest.verbosity = nest.VerbosityLevel.ERROR
        nest.ResetKernel()
        nest.SetKernelStatus({"resolution": a.h, "local_num_threads": int(threads),
                              "print_time": False})
        d = net.synapse.delay_ms
        sy = net.synapse
        w0 = rng.initial_weights(a.seeds, a.n_joints, a.n_pre, a.n_post, sy.w_init_min,
                                 sy.w_init_max).reshape(self.G, a.n_pre, a.n_post)
        act_params = {**iaf_params(net.action_neuron), "tau_minus": sy.tau_minus_ms}
        s = net.subtract
        stick_params = {"E_L": 0.0, "V_th": s.v_t_mv, "V_reset": 0.0, "V_m": 0.0, "C_m": 1.0,
                        "tau_m": STICK_NEST_TAU_M_MS, "t_ref": 0.0, "I_e": 0.0}
        pop_w = np.repeat(a.pop_w, a.pop_sizes)
        self.iaf, self.stick, self.vts, self.syn_models = [], [], [], []
        gen_ids, in_gen_ids, fine_blocks, fine_gen_ids = [], [], [], []
        for g in range(self.G):
            sens = nest.Create("iaf_psc_exp", a.n_pre, params=iaf_params(net.sensory_neuron))
            act = nest.Create("iaf_psc_exp", a.n_post, params=act_params)
            rew = nest.Create("iaf_psc_exp", 2 * a.n_r, params=iaf_params(net.reward_neuron))
            iaf = sens + act + rew
            stick = nest.Create("iaf_psc_delta", 9, params=stick_params)
            gens = nest.Create("spike_generator", a.n_iaf)
            nest.Connect(gens, iaf, "one_to_one", {"weight": pop_w, "delay": d})
            in_gens = nest.Create("spike_generator", 2)
            nest.Connect(in_gens, stick[0:2], "one_to_one", {"weight": s.v_t_mv, "delay": d})
            for (pre, post, dl, _), wt in zip(a.stick_conn, a.stick_w):
                nest.Connect(stick[int(pre)], stick[int(post)], "one_to_one",
                             {"weight": float(wt), "delay": float(dl) * a.h})
            if self.fine:  # the second block: the same neurons and wiring, its own inputs
                fine = nest.Create("iaf_psc_delta", 9, params=stick_params)
                f_gens = nest.Create("spike_generator", 2)
                nest.Connect(f_gens, fine[0:2], "one_to_one", {"weight": s.v_t_mv, "delay": d})
                for (pre, post, dl, _), wt in zip(a.stick_conn, a.stick_w):
                    nest.Connect(fine[int(pre)], fine[int(post)], "one_to_one",
                                 {"weight": float(wt), "delay": float(dl) * a.h})
                fine_blocks.append(fine)
                fine_gen_ids.append(np.array(f_gens.tolist()))
            vts = nest.Create("volume_transmitter", 2)
            nest.Connect(rew[: a.n_r], vts[0], "all_to_all", {"delay": d})
            nest.Connect(rew[a.n_r :], vts[1], "all_to_all", {"delay": d})
            for v in range(2):
                name = f"dreach_da_{g}_{v}"
                nest.CopyModel("stdp_dopamine_synapse", name, {
                    "volume_transmitter": vts[v], "A_plus": sy.a_plus, "A_minus": sy.a_minus,
                    "tau_plus": sy.tau_plus_ms, "tau_c": sy.tau_c_ms, "tau_n": sy.tau_n_ms,
                    "b": sy.b, "Wmin": sy.w_min, "Wmax": sy.w_max})
                self.syn_models.append(name)
                q = np.arange(a.n_a) + v * a.n_a
                pre_i, post_i = np.meshgrid(np.arange(a.n_pre), q, indexing="ij")
                pre_ids = np.array(sens.tolist())[pre_i.ravel()]
                post_ids = np.array(act.tolist())[post_i.ravel()]
                nest.Connect(pre_ids, post_ids, "one_to_one",
                             {"synapse_model": name,
                              "weight": np.ascontiguousarray(w0[g][pre_i.ravel(), post_i.ravel()]),
                              "delay": np.full(pre_ids.size, d)})
            up, down = act[: a.n_a], act[a.n_a :]
            nest.Connect(up, down, "all_to_all", {"weight": net.wta_weight_pa, "delay": d})
            nest.Connect(down, up, "all_to_all", {"weight": net.wta_weight_pa, "delay": d})
            self.iaf.append(iaf)
            self.stick.append(stick)
            self.vts.append(vts)
            gen_ids.append(np.array(gens.tolist()))
            in_gen_ids.append(np.array(in_gens.tolist()))
        # a volume transmitter that never receives a spike: frozen runs' synapses point at it
        self.vt_silent = nest.Create("volume_transmitter")
        self.gen_ids = np.stack(gen_ids)  # (G, n_iaf)
        self.in_gen_ids = np.stack(in_gen_ids)  # (G, 2)
        all_iaf = self.iaf[0]
        all_stick = self.stick[0]
        for g in range(1, self.G):
            all_iaf = all_iaf + self.iaf[g]
            all_stick = all_stick + self.stick[g]
        self.rec = nest.Create("spike_recorder")
        nest.Connect(all_iaf, self.rec)
        nest.Connect(all_stick, self.rec)
        # node id -> flat (g, local index); iaf locals 0..n_iaf-1, stick locals n_iaf..n_iaf+8
        n_loc = a.n_iaf + 9
        ids = np.array(all_iaf.tolist() + all_stick.tolist())
        self.id_min = int(ids.min())
        lut = np.full(int(ids.max()) - self.id_min + 1, -1, dtype=np.int64)
        for g in range(self.G):
            lut[np.array(self.iaf[g].tolist()) - self.id_min] = g * n_loc + np.arange(a.n_iaf)
            lut[np.array(self.stick[g].tolist()) - self.id_min] = g * n_loc + a.n_iaf + np.arange(9)
        self.lut = lut
        if self.fine:
            self.fine_gen_ids = np.stack(fine_gen_ids)  # (G, 2)
            all_fine = fine_blocks[0]
            for g in range(1, self.G):
                all_fine = all_fine + fine_blocks[g]
            self.rec_fine = nest.Create("spike_recorder")
            nest.Connect(all_fine, self.rec_fine)
            f_ids = np.array(all_fine.tolist())
            self.fine_id_min = int(f_ids.min())
            self.fine_lut = np.full(int(f_ids.max()) - self.fine_id_min + 1, -1, dtype=np.int64)
            for g in range(self.G):
                self.fine_lut[np.array(fine_blocks[g].tolist()) - self.fine_id_min] = (
                    g * 9 + np.arange(9))
        # volume transmitters update all their synapses every 1 ms, as in the paper's setup
        min_delay = nest.GetKernelStatus("min_delay")
        min_delay_steps = int(round(min_delay / a.h))
        self.deliver_interval = max(1, int(round(1.0 / min_delay)))
        self.trig_steps = self.deliver_interval * min_delay_steps
        if a.n_steps % self.trig_steps:
            raise DreachError(f"NEST backend: step_ms ({net.step_ms}) is not a whole number of "
                              f"volume-transmitter intervals ({self.trig_steps * a.h:g} ms)")
        for vts in self.vts:
            vts.set({"deliver_interval": self.deliver_interval})
        self.vt_silent.set({"deliver_interval": self.deliver_interval})
        ks = nest.GetKernelStatus()
        self.tics_per_step = int(ks["tics_per_step"])
        self.ms_per_tic = 1.0 / float(ks["tics_per_ms"])
        # the plastic synapses: per network all of them (weights), per VT (n, switching)
        self.syn, self.syn_vt = [], []
        for g in range(self.G):
            sens_ids = np.array(self.iaf[g].tolist()[: a.n_pre])
            act_ids = np.array(self.iaf[g].tolist()[a.n_pre : a.n_pre + a.n_post])
            c = nest.GetConnections(source=nest.NodeCollection(sens_ids.tolist()),
                                    target=nest.NodeCollection(act_ids.tolist()))
            src = np.asarray(c.get("source"))
            tgt = np.asarray(c.get("target"))
            self.syn.append((c, np.searchsorted(act_ids, tgt), np.searchsorted(sens_ids, src)))
            self.syn_vt.append([nest.GetConnections(synapse_model=self.syn_models[2 * g + v])
                                for v in range(2)])
        # weights as NEST holds them, re-read only for networks that learned since the last read
        self._w = np.ascontiguousarray(w0.transpose(0, 2, 1))  # (G, n_post, n_pre), as set
        self._w_stale = np.zeros(self.G, dtype=bool)

    # ------------------------------------------------------------------ step
    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic, active=None, *,
             keep_traces=None) -> StepResult:
        """One cycle in NEST with the engine's input trains; the engine's signature and result
        layout. NEST steps every run: an inactive one (``active`` False) has its learning off.
        ``keep_traces`` is accepted and ignored (NEST keeps its traces; the rows are the same)."""
        nest, a = self.nest, self.aux
        ang, tgt, r_up, r_dn, pl = a._check_inputs(angle_deg, target_deg, reward_up, reward_down,
                                                   plastic, active, keep_traces)
        in_steps = a.input_steps(ang, tgt)
        fin_steps = a.input_steps(ang, tgt, fine=True) if self.fine else None
        if not self.started:
            self.sign_latched[:] = np.where(in_steps[:, 0, 1] >= in_steps[:, 1, 1], 1, -1)
            self.mag_latched[:] = output_magnitude(in_steps)
            if self.fine:
                self.fine_sign[:] = np.where(fin_steps[:, 0, 1] >= fin_steps[:, 1, 1], 1, -1)
                self.fine_mag[:] = output_magnitude(fin_steps)
            self.started = True
        a.sign_latched[:] = self.sign_latched
        a.mag_latched[:] = self.mag_latched
        if self.fine:  # the drive follows the fine block near the target (as the engine's)
            a.coarse_sign[:] = self.sign_latched
            a.fine_sign[:] = self.fine_sign
            a.fine_mag[:] = self.fine_mag
            a._combine_fine(np.ones(self.G, dtype=bool))
        a.cycle = self.cycle
        lam = a.source_lambdas(r_up, r_dn, pl)
        counts = rng.draw_source_counts(a.seeds, a.n_joints, self.cycle, a.n_steps, lam,
                                        a.pop_sizes)
        self._set_generators(counts, in_steps, fin_steps)
        self._set_frozen(~pl)  # (G,): per joint network
        nest.Prepare()
        t0 = time.perf_counter()
        nest.Run(self.net.step_ms)
        self.last_run_s = time.perf_counter() - t0
        nest.Cleanup()
        # only this cycle's events are held (the recorder is emptied below); with several
        # threads they come in one block per thread, not in time order
        ev = self.rec.get("events")
        senders = np.asarray(ev["senders"], dtype=np.int64)
        times = np.asarray(ev["times"], dtype=np.float64)
        self.rec.n_events = 0
        if self.fine:
            ev = self.rec_fine.get("events")
            f_flat = self.fine_lut[np.asarray(ev["senders"], dtype=np.int64) - self.fine_id_min]
            self.rec_fine.n_events = 0
            sign = block_output(f_flat // 9, f_flat % 9, np.asarray(ev["times"], dtype=np.float64),
                                 OUT_PLUS, OUT_MINUS, self.G, self.fine_mag, a.h,
                                 int(round(self.net.subtract.t_min_ms / a.h)))
            self.fine_sign[sign != 0] = sign[sign != 0]
        self._w_stale |= ~self.frozen
        return self._read_cycle(senders, times)

    def _set_generators(self, counts: np.ndarray, in_steps: np.ndarray,
                        fin_steps: np.ndarray | None = None) -> None:
        """One SetStatus for every generator that fires this cycle (the others' times are past)."""
        a = self.aux
        h, d = a.h, a.d_steps
        g0 = self.cycle * a.n_steps
        gi, ni, js = np.nonzero(counts)
        reps = counts[gi, ni, js]
        flat = np.repeat(gi * a.n_iaf + ni, reps)  # a count of k is k spikes at one time
        t_ms = np.round((g0 + np.repeat(js, reps) + 1) * h, 9)
        gens, starts = np.unique(flat, return_index=True)
        ids = list(self.gen_ids.reshape(-1)[gens])
        chunks = np.split(t_ms, starts[1:]) if gens.size else []
        params = [{"spike_times": c.tolist()} for c in chunks]
        in_t = np.round((g0 + in_steps - d + 1) * h, 9)  # (G, 2 inputs, 2 spikes)
        ids += list(self.in_gen_ids.reshape(-1))
        params += [{"spike_times": in_t[g, k].tolist()} for g in range(self.G) for k in range(2)]
        if fin_steps is not None:
            f_t = np.round((g0 + fin_steps - d + 1) * h, 9)
            ids += list(self.fine_gen_ids.reshape(-1))
            params += [{"spike_times": f_t[g, k].tolist()} for g in range(self.G) for k in range(2)]
        order = np.argsort(ids, kind="stable")
        nodes = self.nest.NodeCollection([int(ids[i]) for i in order])
        nodes.set([params[i] for i in order])

    def _set_frozen(self, frozen: np.ndarray) -> None:
        """Move the networks whose plastic flag changed onto / off the silent VT (see module doc)."""
        nest = self.nest
        for g in np.flatnonzero(frozen & ~self.frozen):
            for v in range(2):
                conns = self.syn_vt[g][v]
                self.n_frozen[g, v] = float(syn_values(conns[0], "n")[0])
                nest.SetDefaults(self.syn_models[2 * g + v],
                                 {"volume_transmitter": self.vt_silent, "b": 0.0})
                syn_set(conns, {"n": 0.0})
        for g in np.flatnonzero(~frozen & self.frozen):
            for v in range(2):
                nest.SetDefaults(self.syn_models[2 * g + v],
                                 {"volume_transmitter": self.vts[g][v], "b": self.net.synapse.b})
                syn_set(self.syn_vt[g][v], {"n": float(self.n_frozen[g, v])})
        self.frozen[:] = frozen

    def _read_cycle(self, senders: np.ndarray, times: np.ndarray) -> StepResult:
        a = self.aux
        n_loc = a.n_iaf + 9
        flat = self.lut[senders - self.id_min]
        counts = np.bincount(flat, minlength=self.G * n_loc).reshape(self.G, n_loc)
        self.last_counts = counts
        s_up = counts[:, a.n_pre : a.n_pre + a.n_a].sum(axis=1)
        s_dn = counts[:, a.n_pre + a.n_a : a.n_pre + a.n_post].sum(axis=1)
        gg, ii = flat // n_loc, flat % n_loc
        sign = block_output(gg, ii, times, a.n_iaf + OUT_PLUS, a.n_iaf + OUT_MINUS, self.G,
                             self.mag_latched, a.h, int(round(self.net.subtract.t_min_ms / a.h)))
        self.sign_latched[sign != 0] = sign[sign != 0]
        dopa = self._dopamine(gg, ii, times)
        self.cycle += 1
        return decode(self.net, self.n_batch, self.n_joints, s_up, s_dn, sign, dopa)

    def _dopamine(self, gg, ii, times) -> np.ndarray:
        """Mean over the cycle's step ends of each VT's n, computed from the reward spikes.

        Also carries NEST's exact n of the frozen networks' VTs (:func:`nest_dopamine_trace`).
        """
        a = self.aux
        S, d, h = a.n_steps, a.d_steps, a.h
        t0 = self.cycle * self.net.step_ms
        arr = np.zeros((self.G, 2, S + d + 1))
        arr[:, :, : d + 1] += self.pending_dopa
        rw0 = a.n_pre + a.n_post
        m = (ii >= rw0) & (ii < rw0 + 2 * a.n_r)
        stamp_step = np.rint((times[m] - t0) / h).astype(np.int64)  # 1..S
        vt = (ii[m] - rw0) // a.n_r
        np.add.at(arr, (gg[m], vt, stamp_step + d - 1), 1.0)  # arrives at stamp + d = end of step
        tau_n = self.net.synapse.tau_n_ms
        self.n_vt, mean = vt_step_means(self.n_vt, arr, math.exp(-h / tau_n), 1.0 / tau_n, S)
        if self.frozen.any():
            f = np.flatnonzero(self.frozen)
            self.n_frozen[f] = nest_dopamine_trace(
                self.n_frozen[f], arr[f, :, :S], self.cycle * S, self.trig_steps, tau_n,
                self.tics_per_step, self.ms_per_tic)
        self.pending_dopa = np.ascontiguousarray(arr[:, :, S : S + d + 1])
        return mean

    def population_counts(self) -> np.ndarray:
        """(n_batch, n_joints, 8) spikes per population in the last cycle (engine's order)."""
        return self.aux.population_counts(self.last_counts)

    # ------------------------------------------------------------------ weights
    def _weights_post_major(self) -> np.ndarray:
        """(G, n_post, n_pre) weights, reading NEST only for the networks that learned since."""
        for g in np.flatnonzero(self._w_stale):
            c, q, p = self.syn[g]
            self._w[g, q, p] = syn_values(c, "weight").astype(np.float64)
        self._w_stale[:] = False
        return self._w

    def weights(self) -> np.ndarray:
        """(n_batch, n_joints, 2 N_s, 2 N_a) weights as NEST holds them after the last cycle."""
        a = self.aux
        w = self._weights_post_major().reshape(self.n_batch, self.n_joints, a.n_post, a.n_pre)
        return np.ascontiguousarray(w.transpose(0, 1, 3, 2))

    def weight_means(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean weight onto up and onto down, each (n_batch, n_joints)."""
        a = self.aux
        w = self._weights_post_major().reshape(self.n_batch, self.n_joints, a.n_post, a.n_pre)
        return w[:, :, : a.n_a].mean(axis=(2, 3)), w[:, :, a.n_a :].mean(axis=(2, 3))

    def pathway_means(self, active=None) -> np.ndarray:
        """(n_batch, n_joints, 4) mean weight of each sensory -> action pathway of the ``active``
        runs (the others: zeros), as :meth:`dreach.snn.batch.RunNetworks.pathway_means`."""
        rows = np.ones(self.n_batch, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        return np.where(rows[:, None, None], pathway_means(np.asarray(self.weights())), 0.0)

    # ------------------------------------------------------------------ checkpoints (weights)
    def state_dict(self) -> dict[str, np.ndarray]:
        """The weights (post-major, like the engine's ``w``), shape, seeds, cycle and spec.

        NEST's other state (potentials, traces, queued spikes) is not captured: restoring such a
        checkpoint restores the weights only.
        """
        return {"w": self._weights_post_major().copy(),
                "shape": np.array([self.n_batch, self.n_joints]),
                "seeds": self.seeds.copy(), "cycle": np.array(self.cycle),
                "spec": np.array(stored_spec(self.net)), "backend": np.array("nest")}

    def load_state_dict(self, d) -> None:
        """Set the weights from an engine or NEST checkpoint; WeightsError if it does not fit."""
        a = self.aux
        check_checkpoint(d, ("w",), self.n_batch, self.n_joints, self.net)
        w = np.asarray(d["w"], dtype=np.float64)
        if w.shape != (self.G, a.n_post, a.n_pre):
            raise WeightsError(f"checkpoint: w has shape {w.shape}, expected "
                               f"{(self.G, a.n_post, a.n_pre)}")
        for g in range(self.G):
            c, q, p = self.syn[g]
            syn_set(c, [{"weight": x} for x in w[g][q, p].tolist()])
        self._w = np.ascontiguousarray(w.copy())
        self._w_stale[:] = False

    def close(self) -> None:
        """Nothing to end: every cycle closes its own Prepare/Run/Cleanup."""
