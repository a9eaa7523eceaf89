"""The engine's dopamine-modulated STDP against reference.dopamine_synapse_trace (NEST 3.10's
stdp_dopamine_synapse in plain Python), directly, without NEST: the engine runs a whole network
and records its spikes; the reference is fed the spike times of one pre neuron, one post neuron
and the reward neurons of that synapse's volume transmitter, and must end with the same weight,
eligibility c and K_plus."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.snn.network import JointNetworks
from dreach.snn.reference import dopamine_synapse_trace
from dreach.spec import NetworkSpec

CYCLES = 4
N_SYNAPSES = 12  # per preset: six onto `up`, six onto `down`
W_ATOL_PA = 1e-7  # the NEST parity test's tolerance; the two differ by rounding only


def _run(preset: str, seed: int):
    """One joint learning for CYCLES cycles, reward on `up` in odd and `down` in even cycles;
    (engine, initial weights (post, pre), spike raster (neuron, global step))."""
    net = NetworkSpec(preset=preset)
    eng = JointNetworks(net, 1, 1, [seed])
    w0 = eng.w[0].copy()
    rs = np.random.default_rng(seed)
    raster = []
    for c in range(CYCLES):
        one = np.ones((1, 1))
        eng.step(one * rs.uniform(-60, 60), one * rs.uniform(-60, 60), one * (c % 2),
                 one * (1 - c % 2), np.ones(1, bool), record_inputs=True)
        raster.append(eng.last_inputs["spikes"][0])
    return eng, w0, np.concatenate(raster, axis=1)


def _times_ms(row: np.ndarray, h: float) -> np.ndarray:
    """Spike stamps (step s ends at (s + 1) h), one per spike of the neurons in ``row``."""
    counts = np.atleast_2d(row).sum(axis=0)
    return np.repeat((np.flatnonzero(counts) + 1) * h, counts[counts > 0])


@pytest.mark.parametrize("preset", ["paper", "dreach"])  # b = 0 and b = 0.05
def test_synapses_end_with_the_reference_weight_c_and_k_plus(preset):
    eng, w0, raster = _run(preset, seed=3)
    net, h = eng.net, eng.h
    sy = net.synapse
    n_pre, n_a, n_r = eng.n_pre, eng.n_a, eng.n_r
    rw0 = n_pre + 2 * n_a
    n_steps_total = raster.shape[1]
    params = {"A_plus": sy.a_plus, "A_minus": sy.a_minus, "tau_plus": sy.tau_plus_ms,
              "tau_c": sy.tau_c_ms, "tau_n": sy.tau_n_ms, "b": sy.b, "Wmin": sy.w_min,
              "Wmax": sy.w_max}
    dopa = [_times_ms(raster[rw0:rw0 + n_r], h), _times_ms(raster[rw0 + n_r:rw0 + 2 * n_r], h)]
    assert min(len(d) for d in dopa) > 30  # both volume transmitters got dopamine
    # pre neurons that spiked, but not in the last step (the reference, like NEST, delivers a
    # spike of the last 0.1 ms slice only in the next one)
    pre_counts = raster[:n_pre].sum(axis=1)
    usable = np.flatnonzero((pre_counts > 3) & ~raster[:n_pre, -1])
    post_counts = raster[n_pre:rw0].sum(axis=1)
    rs = np.random.default_rng(0)
    pres = rs.choice(usable, N_SYNAPSES)
    posts = np.concatenate([rs.choice(np.flatnonzero(post_counts[:n_a] > 3), N_SYNAPSES // 2),
                            n_a + rs.choice(np.flatnonzero(post_counts[n_a:] > 3),
                                            N_SYNAPSES // 2)])
    moved = 0
    for p, q in zip(pres, posts, strict=True):
        ref = dopamine_synapse_trace(
            _times_ms(raster[p], h), _times_ms(raster[n_pre + q], h), dopa[0 if q < n_a else 1],
            n_steps_total * h, params, weight=float(w0[q, p]), delay_ms=sy.delay_ms,
            tau_minus_ms=sy.tau_minus_ms, resolution_ms=h,
            vt_delay_ms=sy.delay_ms, min_delay_ms=h, deliver_interval=int(round(1.0 / h)))
        w = eng.w[0, q, p]
        assert abs(w - ref["final_weight"]) <= W_ATOL_PA, (p, q, w, ref["final_weight"])
        assert eng.ct[0, q, p] == pytest.approx(ref["c"], rel=1e-9, abs=1e-12), (p, q)
        assert eng.kplus[0, p] == pytest.approx(ref["Kplus"], rel=1e-9, abs=1e-12), p
        moved += abs(w - w0[q, p]) > 1.0
    assert moved >= N_SYNAPSES // 2  # the weights did move (by more than 1 pA)
