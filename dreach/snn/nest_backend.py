"""The same per-joint networks built in NEST 3.10, fed the engine's own random input trains.

Every Poisson source of the numba engine becomes one ``spike_generator`` per target neuron whose
spike times and multiplicities are drawn by :func:`dreach.snn.rng.draw_source_counts` (the very
draws the engine makes in-kernel), set between ``nest.Run`` calls. The subtract block is 9
``iaf_psc_delta`` neurons with E_L = 0, V_reset = 0, V_th = V_t, C_m = 1, t_ref = 0 and a tau_m
so large that NEST's propagator exp(-h/tau_m) is exactly 1.0: V-synapses without any leak.
``nest.Prepare()`` once, ``nest.Run(step_ms)`` per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..exceptions import DreachError
from ..spec import NetworkSpec, NeuronSpec
from . import rng
from .network import JointNetworks, StepResult, decode

NEST_MAX_NETWORKS = 200  # each VT needs its own stdp_dopamine_synapse copy (NEST: 511 models)
STICK_NEST_TAU_M_MS = 1.0e300  # exp(-0.1 / 1e300) == 1.0 in double precision: no leak at all


def _iaf_params(nrn: NeuronSpec) -> dict:
    return {
        "C_m": nrn.c_m_pf, "tau_m": nrn.tau_m_ms, "E_L": nrn.e_l_mv, "V_th": nrn.v_th_mv,
        "V_reset": nrn.v_reset_mv, "t_ref": nrn.t_ref_ms, "tau_syn_ex": nrn.tau_syn_ex_ms,
        "tau_syn_in": nrn.tau_syn_in_ms, "I_e": nrn.i_e_pa, "V_m": nrn.e_l_mv,
    }


class NestJointNetworks:
    """NEST twin of :class:`~dreach.snn.network.JointNetworks` (same constructor, step, weights)."""

    def __init__(self, net: NetworkSpec, n_batch: int, n_joints: int, seeds: Sequence[int],
                 threads: int = 1):
        import nest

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
        self.G = self.n_batch * self.n_joints
        self.cycle = 0
        self.started = False
        self.sign_latched = np.zeros(self.G, dtype=np.int64)
        self.n_vt = np.zeros((self.G, 2))
        self.pending_dopa = np.zeros((self.G, 2, self.aux.d_steps + 1))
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
        act_params = {**_iaf_params(net.action_neuron), "tau_minus": sy.tau_minus_ms}
        s = net.subtract
        stick_params = {"E_L": 0.0, "V_th": s.v_t_mv, "V_reset": 0.0, "V_m": 0.0, "C_m": 1.0,
                        "tau_m": STICK_NEST_TAU_M_MS, "t_ref": 0.0, "I_e": 0.0}
        pop_w = np.repeat(a.pop_w, a.pop_sizes)
        self.iaf, self.stick, self.gens, self.in_gens, self.vts = [], [], [], [], []
        self.syn_models = []
        for g in range(self.G):
            sens = nest.Create("iaf_psc_exp", a.n_pre, params=_iaf_params(net.sensory_neuron))
            act = nest.Create("iaf_psc_exp", a.n_post, params=act_params)
            rew = nest.Create("iaf_psc_exp", 2 * a.n_r, params=_iaf_params(net.reward_neuron))
            iaf = sens + act + rew
            stick = nest.Create("iaf_psc_delta", 9, params=stick_params)
            gens = nest.Create("spike_generator", a.n_iaf)
            nest.Connect(gens, iaf, "one_to_one", {"weight": pop_w, "delay": d})
            in_gens = nest.Create("spike_generator", 2)
            nest.Connect(in_gens, stick[0:2], "one_to_one", {"weight": s.v_t_mv, "delay": d})
            for (pre, post, dl, _), wt in zip(a.stick_conn, a.stick_w):
                nest.Connect(stick[int(pre)], stick[int(post)], "one_to_one",
                             {"weight": float(wt), "delay": float(dl) * a.h})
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
            self.gens.append(gens)
            self.in_gens.append(in_gens)
            self.vts.append(vts)
        all_iaf = self.iaf[0]
        all_stick = self.stick[0]
        for g in range(1, self.G):
            all_iaf = all_iaf + self.iaf[g]
            all_stick = all_stick + self.stick[g]
        self.rec = nest.Create("spike_recorder")
        nest.Connect(all_iaf, self.rec)
        nest.Connect(all_stick, self.rec)
        # node id -> (g, local index); iaf locals 0..n_iaf-1, stick locals n_iaf..n_iaf+8
        ids = np.array(all_iaf.tolist() + all_stick.tolist())
        self.id_min = int(ids.min())
        lut_g = np.full(int(ids.max()) - self.id_min + 1, -1, dtype=np.int64)
        lut_i = np.full_like(lut_g, -1)
        for g in range(self.G):
            lut_g[np.array(self.iaf[g].tolist()) - self.id_min] = g
            lut_i[np.array(self.iaf[g].tolist()) - self.id_min] = np.arange(a.n_iaf)
            lut_g[np.array(self.stick[g].tolist()) - self.id_min] = g
            lut_i[np.array(self.stick[g].tolist()) - self.id_min] = a.n_iaf + np.arange(9)
        self.lut_g, self.lut_i = lut_g, lut_i
        # volume transmitters update all their synapses every 1 ms, as in the paper's setup
        min_delay = nest.GetKernelStatus("min_delay")
        self.deliver_interval = max(1, int(round(1.0 / min_delay)))
        for vts in self.vts:
            vts.set({"deliver_interval": self.deliver_interval})
        self.conns = []
        for g in range(self.G):
            sens_ids = np.array(self.iaf[g].tolist()[: a.n_pre])
            act_ids = np.array(self.iaf[g].tolist()[a.n_pre : a.n_pre + a.n_post])
            per = []
            for v in range(2):
                c = nest.GetConnections(synapse_model=self.syn_models[2 * g + v])
                src = np.array(c.get("source"))
                tgt = np.array(c.get("target"))
                per.append((c, np.searchsorted(sens_ids, src), np.searchsorted(act_ids, tgt)))
            self.conns.append(per)
        nest.Prepare()

    # ------------------------------------------------------------------ step
    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic) -> StepResult:
        """One cycle in NEST with the engine's input trains; same result layout as the engine."""
        nest, a = self.nest, self.aux
        ang, tgt, r_up, r_dn, pl = a._check_inputs(angle_deg, target_deg, reward_up, reward_down,
                                                   plastic)
        h, S, d = a.h, a.n_steps, a.d_steps
        in_steps = a.input_steps(ang, tgt)
        if not self.started:
            self.sign_latched[:] = np.where(in_steps[:, 0, 1] >= in_steps[:, 1, 1], 1, -1)
            self.started = True
        a.sign_latched[:] = self.sign_latched
        a.cycle = self.cycle
        lam = a.source_lambdas(r_up, r_dn)
        counts = rng.draw_source_counts(a.seeds, a.n_joints, self.cycle, S, lam, a.pop_sizes)
        g0 = self.cycle * S
        for g in range(self.G):
            stat = []
            for i in range(a.n_iaf):
                js = np.nonzero(counts[g, i])[0]
                js = np.repeat(js, counts[g, i, js])  # a count of k is k spikes at one time
                stat.append({"spike_times": np.round((g0 + js + 1) * h, 9).tolist()})
            self.gens[g].set(stat)
            self.in_gens[g].set([
                {"spike_times": np.round((g0 + in_steps[g, k] - d + 1) * h, 9).tolist()}
                for k in range(2)])
        frozen = [g for g in range(self.G) if not pl[g // a.n_joints]]
        saved = {g: [c.get("weight") for c, _, _ in self.conns[g]] for g in frozen}
        nest.Run(self.net.step_ms)
        for g, ws in saved.items():
            for (c, _, _), wv in zip(self.conns[g], ws):
                c.set({"weight": wv})
        # n_events cannot be reset inside Prepare/Run, and with several threads the events come in
        # one block per thread, not in time order: select this cycle's spikes by their time.
        ev = self.rec.get("events")
        t_end = (self.cycle + 1) * self.net.step_ms
        all_times = np.asarray(ev["times"], dtype=float)
        new = (all_times > t_end - self.net.step_ms + 1e-9) & (all_times <= t_end + 1e-9)
        senders = np.asarray(ev["senders"], dtype=np.int64)[new]
        times = all_times[new]
        gg = self.lut_g[senders - self.id_min]
        ii = self.lut_i[senders - self.id_min]
        self.last_spikes = (gg, ii, times)
        self.last_counts = np.zeros((self.G, a.n_iaf + 9), dtype=np.int64)
        np.add.at(self.last_counts, (gg, ii), 1)
        s_up = np.zeros(self.G, dtype=np.int64)
        s_dn = np.zeros(self.G, dtype=np.int64)
        up0 = a.n_pre
        m_up = (ii >= up0) & (ii < up0 + a.n_a)
        m_dn = (ii >= up0 + a.n_a) & (ii < up0 + a.n_post)
        np.add.at(s_up, gg[m_up], 1)
        np.add.at(s_dn, gg[m_dn], 1)
        sign = np.zeros(self.G, dtype=np.int64)
        first = np.full(self.G, np.inf)
        for loc, sg in ((a.n_iaf + 6, 1), (a.n_iaf + 7, -1)):
            m = ii == loc
            for g, t in zip(gg[m], times[m]):
                if t < first[g]:
                    first[g], sign[g] = t, sg
        self.sign_latched[sign != 0] = sign[sign != 0]
        dopa = self._dopamine_mean(gg, ii, times)
        self.cycle += 1
        return decode(self.net, self.n_batch, self.n_joints, s_up, s_dn, sign, dopa)

    def _dopamine_mean(self, gg, ii, times) -> np.ndarray:
        """Mean over the cycle's step ends of each VT's n, computed from the reward spikes."""
        a = self.aux
        S, d, h = a.n_steps, a.d_steps, a.h
        t0 = self.cycle * self.net.step_ms
        arr = np.zeros((self.G, 2, S + d + 1))
        arr[:, :, : d + 1] += self.pending_dopa
        rw0 = a.n_pre + a.n_post
        m = ii >= rw0
        m &= ii < rw0 + 2 * a.n_r
        stamp_step = np.rint((times[m] - t0) / h).astype(np.int64)  # 1..S
        vt = (ii[m] - rw0) // a.n_r
        np.add.at(arr, (gg[m], vt, stamp_step + d - 1), 1.0)  # arrives at stamp + d = end of step
        decay = math.exp(-h / self.net.synapse.tau_n_ms)
        inv = 1.0 / self.net.synapse.tau_n_ms
        n = self.n_vt.copy()
        acc = np.zeros((self.G, 2))
        for j in range(S):
            n = n * decay + arr[:, :, j] * inv
            acc += n
        self.n_vt = n
        self.pending_dopa = np.zeros_like(self.pending_dopa)
        self.pending_dopa[:, :, : d + 1] = arr[:, :, S : S + d + 1]
        return acc / S

    def population_counts(self) -> np.ndarray:
        """(n_batch, n_joints, 8) spikes per population in the last cycle (engine's order)."""
        return self.aux.population_counts(self.last_counts)

    # ------------------------------------------------------------------ weights
    def weights(self) -> np.ndarray:
        """(n_batch, n_joints, 2 N_s, 2 N_a) weights as NEST holds them after the last trigger."""
        a = self.aux
        out = np.zeros((self.G, a.n_pre, a.n_post))
        for g in range(self.G):
            for c, p, q in self.conns[g]:
                out[g, p, q] = np.asarray(c.get("weight"))
        return out.reshape(self.n_batch, self.n_joints, a.n_pre, a.n_post)

    def weight_means(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean weight onto up and onto down, each (n_batch, n_joints)."""
        w = self.weights()
        return w[..., : self.aux.n_a].mean(axis=(2, 3)), w[..., self.aux.n_a :].mean(axis=(2, 3))

    # ------------------------------------------------------------------ checkpoints (weights)
    def state_dict(self) -> dict[str, np.ndarray]:
        """The weights (post-major, like the engine's ``w``), shape, seeds, cycle and spec.

        NEST's other state (potentials, traces, queued spikes) is not captured: restoring such a
        checkpoint restores the weights only.
        """
        from .network import spec_fingerprint

        a = self.aux
        w = self.weights().reshape(self.G, a.n_pre, a.n_post).transpose(0, 2, 1)
        return {"w": np.ascontiguousarray(w), "shape": np.array([self.n_batch, self.n_joints]),
                "seeds": a.seeds.copy(), "cycle": np.array(self.cycle),
                "spec": np.array(spec_fingerprint(self.net)), "backend": np.array("nest")}

    def load_state_dict(self, d) -> None:
        """Set the weights from an engine or NEST checkpoint; WeightsError if it does not fit."""
        from ..exceptions import WeightsError
        from .network import check_checkpoint

        a = self.aux
        check_checkpoint(d, ("w",), self.n_batch, self.n_joints, self.net)
        w = np.asarray(d["w"], dtype=float)
        if w.shape != (self.G, a.n_post, a.n_pre):
            raise WeightsError(f"checkpoint: w has shape {w.shape}, expected "
                               f"{(self.G, a.n_post, a.n_pre)}")
        for g in range(self.G):
            for c, p, q in self.conns[g]:
                c.set({"weight": w[g][q, p].tolist()})

    def save(self, path) -> None:
        """Write :meth:`state_dict` to an .npz (atomically)."""
        from pathlib import Path

        from ..io import atomic_open

        with atomic_open(Path(path), "wb") as fh:
            np.savez(fh, **self.state_dict())

    def close(self) -> None:
        """End the prepared NEST simulation."""
        try:
            self.nest.Cleanup()
        except Exception as exc:  # noqa: BLE001 - NEST raises its own types
            raise DreachError(f"NEST Cleanup failed: {exc}") from None
