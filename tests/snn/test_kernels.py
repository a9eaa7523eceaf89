"""Kernel pieces against independent references: reference.neuron_trace, STICK subtract, RNG."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dreach.snn import kernels as K
from dreach.snn import rng
from dreach.snn.coding import iaf_propagators
from dreach.snn.kernels import layout, neurons, spikes, stick
from dreach.snn.kernels import rng as krng
from dreach.snn.network import JointNetworks
from dreach.snn.reference import neuron_trace, subtract
from dreach.spec import NetworkSpec, NeuronSpec


def _kernel_trace(nrn: NeuronSpec, times_ms, weights_pa, t_stop_ms, two_ch, h=0.1, delay_ms=1.0):
    """Drive the engine's hot-loop neuron update (kernels.iaf_step / iaf_step_2ch, on a one-neuron
    block) step by step with spike_generator-like inputs (delay d)."""
    row, nref = iaf_propagators(nrn, h)
    n = int(round(t_stop_ms / h))
    ex = np.zeros(n + 1)
    inh = np.zeros(n + 1)
    d = int(round(delay_ms / h))
    for t, w in zip(times_ms, weights_pa):
        s = int(round(t / h)) + d  # the step (1-based) that ends at t + d
        if s <= n:
            (ex if w >= 0 else inh)[s] += w
    S = np.zeros((4, 1))
    ring = np.zeros((1, 2, 1))
    spk = np.zeros(8, dtype=np.bool_)
    p22, p21ex, p21in, p11ex, p11in, p20ie, theta, v_reset = row
    vs, spikes = [], []
    for s in range(1, n + 1):
        if two_ch:
            ring[0, 0, 0], ring[0, 1, 0] = ex[s], inh[s]
            neurons.iaf_step_2ch(S, ring, 0, spk, 0, 1, p22, p21ex, p21in, p11ex, p11in, p20ie, theta,
                           v_reset, float(nref))
        else:
            ring[0, 0, 0] = ex[s] + inh[s]
            K.iaf_step(S, ring, 0, spk, 0, 1, p22, p21ex, p11ex, p20ie, theta, v_reset, float(nref))
        if spk[0]:
            spikes.append(s * h)
        vs.append(S[K.V, 0] + nrn.e_l_mv)
    return np.array(vs), np.array(spikes)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kind", ["sensory", "action", "two_currents"])
def test_iaf_update_equals_reference_neuron_trace(seed, kind):
    """V_m within 1e-9 mV and identical spike times on random mixed-sign input trains: the summed
    current (tau_syn_ex == tau_syn_in, every preset) and two currents (tau_syn_in 5 ms)."""
    net = NetworkSpec(preset="paper")
    nrn = net.sensory_neuron if kind == "sensory" else net.action_neuron
    if kind == "two_currents":
        nrn = nrn.model_copy(update={"tau_syn_in_ms": 5.0})
    rs = np.random.default_rng(seed)
    times = np.sort(rs.integers(1, 3000, 400)) * 0.1
    weights = rs.uniform(-150, 450, times.size)
    v_k, sp_k = _kernel_trace(nrn, times, weights, 300.0, two_ch=kind == "two_currents")
    params = {"C_m": nrn.c_m_pf, "tau_m": nrn.tau_m_ms, "E_L": nrn.e_l_mv, "V_th": nrn.v_th_mv,
              "V_reset": nrn.v_reset_mv, "t_ref": nrn.t_ref_ms, "tau_syn_ex": nrn.tau_syn_ex_ms,
              "tau_syn_in": nrn.tau_syn_in_ms, "I_e": nrn.i_e_pa}
    ref = neuron_trace(times, weights, 300.0, params)
    assert len(sp_k) > 3  # the trains do make it spike
    np.testing.assert_allclose(v_k, ref["v_m"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(sp_k, ref["spike_times_ms"], atol=1e-9)


def test_stick_update_charges_linearly_with_ge():
    """A g_e of V_t tau_m / T charges a STICK neuron from 0 to V_t in exactly T (no leak)."""
    h, tau_m, v_t, t_ms = 0.1, 100.0, 10.0, 25.0
    ge_w = v_t * tau_m / t_ms
    v = ge = gf = gate = 0.0
    fired_at = None
    for s in range(1, 400):
        v, ge, gf, gate, fired = stick.stick_update(v, ge, gf, gate, 0.0, ge_w if s == 1 else 0.0,
                                                0.0, 0.0, h / tau_m, 0.0, 1.0, v_t)
        if fired:
            fired_at = s
            break
    # input at step 1, charge from step 2 on: V_t reached after T / h steps of charging; the sum
    # of 250 rounded increments may land just below V_t, so one step late is allowed
    assert fired_at in (1 + int(round(t_ms / h)), 2 + int(round(t_ms / h)))


@pytest.mark.parametrize("angle,target", [(10.0, 30.0), (30.0, 10.0), (5.0, 5.0), (-200.0, 150.0),
                                          (359.0, -359.0), (1.0, 0.0)])
def test_subtract_block_sign_matches_reference_subtract(angle, target):
    """The engine's subtract block sign (+1 greater, -1 smaller) is reference.subtract's sign."""
    net = NetworkSpec(preset="paper")
    eng = JointNetworks(net, 1, 1, [0])
    z = np.zeros((1, 1))
    res = eng.step(z + angle, z + target, z, z, np.ones(1, bool))
    s = net.subtract
    x1 = (angle - s.angle_min_deg) / (s.angle_max_deg - s.angle_min_deg)
    x2 = (target - s.angle_min_deg) / (s.angle_max_deg - s.angle_min_deg)
    value = subtract(x1, x2)
    assert int(res.sign[0, 0]) == (1 if value >= 0 else -1)
    counts = eng.population_counts()[0, 0]
    # exactly one output neuron fires, twice (interval code of |x1 - x2|)
    assert sorted(counts[6:].tolist()) == [0, 2]


def test_uniforms_are_uniform_and_streams_independent():
    """Mean 1/2, variance 1/12 within 5 sigma; two streams uncorrelated."""
    n = 50_000
    a = np.array([krng.uniform(krng.stream_key(1, 0, 0, 1), c) for c in range(n)])
    b = np.array([krng.uniform(krng.stream_key(1, 0, 1, 1), c) for c in range(n)])
    assert a.min() >= 0.0 and a.max() < 1.0
    assert abs(a.mean() - 0.5) < 5 * math.sqrt(1 / 12 / n)
    assert abs(a.var() - 1 / 12) < 5 * 0.0745 / math.sqrt(n)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(n)


@pytest.mark.parametrize("lam", [0.003, 0.2, 5.0, 80.0])
def test_poisson_counts_mean_and_variance(lam):
    """Mean and variance of the per-step counts equal lam within 5 standard errors."""
    n = 40_000
    key = np.uint64(krng.stream_key(3, 1, 2, layout.STREAM_POISSON))
    kb = np.uint64(krng.stream_key(3, 1, 2, layout.STREAM_POISSON_BIG))
    x = np.array([krng.poisson_count(key, kb, c, lam, math.exp(-lam)) for c in range(n)], float)
    assert abs(x.mean() - lam) < 5 * math.sqrt(lam / n)
    assert abs(x.var() - lam) < 5 * lam * math.sqrt(2.0 / n) + 5 * math.sqrt(lam / n)


def test_shared_draws_equal_in_kernel_draws():
    """rng.draw_source_counts (what the NEST backend gets) equals the engine's in-kernel draws."""
    net = NetworkSpec(preset="paper")
    eng = JointNetworks(net, 2, 3, [5, 6])
    z = np.zeros((2, 3))
    for c in range(2):
        if c == 1:  # second cycle: a huge reward rate (mean 45 per step: the normal branch)
            eng.net = NetworkSpec.model_validate({"reward_drive": {"rate_hz": 450000.0,
                                                                   "weight_pa": 100.0}})
        eng.step(z, z + 20.0, z + 0.7, z + 0.2, np.ones(2, bool), record_inputs=True)
        li = eng.last_inputs
        counts = rng.draw_source_counts(eng.seeds, 3, li["cycle"], eng.n_steps, li["lam"],
                                        eng.pop_sizes)
        np.testing.assert_array_equal(counts, li["counts"])
        assert counts.sum() > 1000


def test_initial_weights_seeded_and_in_range():
    """Same seed -> same weights; other seed -> other weights; all in [w_init_min, w_init_max]."""
    a = rng.initial_weights([1, 2], 3, 40, 40, 10.0, 40.0)
    b = rng.initial_weights([1], 3, 40, 40, 10.0, 40.0)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], a[1])
    assert a.min() >= 10.0 and a.max() <= 40.0


def test_update_of_a_neuron_at_rest_without_input_is_the_identity():
    """What lets the engine skip a quiet type: at V = I = 0, not refractory, no input, every
    type's update leaves the state exactly 0 and fires nothing."""
    nets = JointNetworks(NetworkSpec(preset="dreach"), 1, 1, [0])
    P = nets.params
    for t in range(layout.N_TYPES):
        S = np.zeros((4, 16))
        ring = np.zeros((1, 2, 16))
        spk = np.zeros(16, dtype=np.bool_)
        p = P.nprm[t]
        for _ in range(50):
            K.iaf_step(S, ring, 0, spk, 0, 16, p[layout.P22], p[layout.P21EX], p[layout.P11EX], p[layout.P20IE],
                       p[layout.THETA], p[layout.V_RESET], p[layout.NREF])
        assert not S.any() and not spk.any()


def test_quiet_types_are_those_at_rest_with_every_source_off():
    """Sensory and reward neurons (whose only input is their sources) are skipped exactly when
    their sources are off in every lane and their state and pending inputs are all 0."""
    nets = JointNetworks(NetworkSpec(preset="dreach"), 3, 1, [0, 1, 2])
    P, St = nets.params, nets.state
    S, ring = St.S[0].copy(), St.ring[0].copy()
    L = P.lanes
    off = np.zeros(layout.N_POPS, dtype=np.bool_)

    def on(S, ring, pop_on):
        return list(neurons.types_on(P.nprm, P.type_lo, P.type_hi, L, S, ring, pop_on, P.pop_lo))

    assert not S.any() and not ring.any()
    assert on(S, ring, off) == [False, True, False]  # action neurons always updated
    for pop, want in ((layout.SMALLER, [True, True, False]), (layout.REWARD_DOWN, [False, True, True])):
        pop_on = off.copy()
        pop_on[pop] = True
        assert on(S, ring, pop_on) == want
    k = P.type_lo[layout.T_REWARD] * L + L - 1  # last lane of the first reward neuron
    for row in (K.V, K.I_EX, layout.REFR):
        S2 = S.copy()
        S2[row, k] = 1e-250 if row != layout.REFR else 1.0
        assert on(S2, ring, off) == [False, True, True]
    ring2 = ring.copy()
    ring2[ring.shape[0] - 1, 0, k] = 50.0  # a source spike still on its way
    assert on(S, ring2, off) == [False, True, True]
    nprm = P.nprm.copy()
    nprm[layout.T_REWARD, layout.P20IE] = 1e-3  # a constant current moves a neuron at rest
    assert list(neurons.types_on(nprm, P.type_lo, P.type_hi, L, S, ring, off, P.pop_lo)) == \
        [False, True, True]


@pytest.mark.parametrize("density", [0.0, 0.02, 0.3, 1.0])
def test_collect_spikes_lists_every_set_flag_in_order(density):
    """The mask-and-table spike list equals np.flatnonzero of the flags inside the scanned words
    (sparse, dense, all set; every 8-bit mask occurs in the dense cases), and nothing outside."""
    rs = np.random.default_rng(int(density * 100))
    n_words = 300
    spk = rs.random(8 * n_words) < density
    spk[8 * 40: 8 * 40 + 8 * 256] |= np.unpackbits(np.arange(256, dtype=np.uint8),
                                                   bitorder="little").astype(bool) & (density > 0)
    w_lo, w_hi = 3, n_words - 5
    nz = np.empty(n_words + 1, dtype=np.int64)
    fired = np.empty(8 * n_words + 8, dtype=np.int64)
    n = spikes.collect_spikes(spk.view(np.uint64), w_lo, w_hi, nz, fired)
    expect = np.flatnonzero(spk[8 * w_lo: 8 * w_hi]) + 8 * w_lo
    np.testing.assert_array_equal(fired[:n], expect)
