"""dreach.snn.reference against NEST 3.10: iaf_psc_exp traces and stdp_dopamine_synapse weights."""

import warnings

import numpy as np
import pytest

nest = pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it; CI runs these tests)")

from dreach.snn.reference import dopamine_synapse_trace, neuron_trace  # noqa: E402

PAPER_SYNAPSE = {
    "Wmin": 10.0,
    "Wmax": 1000.0,
    "A_plus": 1.2,
    "A_minus": 1.1,
    "tau_plus": 20.0,
    "tau_c": 150.0,
    "tau_n": 10.0,
    "b": 0.0,
}


def _reset_nest(resolution_ms: float) -> None:
    nest.ResetKernel()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nest.set_verbosity("M_ERROR")
    nest.resolution = resolution_ms


def _nest_neuron(times_ms, weights_pa, t_stop_ms, params, resolution_ms=0.1):
    """spike_generator --(delay 1.0)--> iaf_psc_exp; returns multimeter times, V_m and spikes."""
    _reset_nest(resolution_ms)
    neuron = nest.Create("iaf_psc_exp", params=params)
    gen = nest.Create(
        "spike_generator", params={"spike_times": list(times_ms), "spike_weights": list(weights_pa)}
    )
    nest.Connect(gen, neuron, syn_spec={"delay": 1.0, "weight": 1.0})
    mm = nest.Create("multimeter", params={"record_from": ["V_m"], "interval": resolution_ms})
    nest.Connect(mm, neuron)
    sr = nest.Create("spike_recorder")
    nest.Connect(neuron, sr)
    # The multimeter hands over the samples of a min_delay slice one slice later: run one more ms.
    nest.Simulate(t_stop_ms + 1.0)
    n = int(round(t_stop_ms / resolution_ms))
    spikes = sr.events["times"]
    return mm.events["times"][:n], mm.events["V_m"][:n], spikes[spikes <= t_stop_ms + 1e-9]


def _nest_dopamine_synapse(
    pre,
    post,
    dopa,
    t_stop_ms,
    params,
    weight,
    delay_ms=1.0,
    tau_minus_ms=20.0,
    deliver_interval=1,
    resolution_ms=0.1,
):
    """Two parrots joined by an stdp_dopamine_synapse (receptor 1), dopamine via a parrot into a VT.

    Every generator -> parrot and the dopamine parrot -> VT connection has delay 1.0 ms
    (= min_delay): a parrot spikes at generator time + 1.0, the VT registers dopamine at
    dopamine-parrot time + 1.0.
    """
    _reset_nest(resolution_ms)

    def parrot(times):
        node = nest.Create("parrot_neuron")
        gen = nest.Create(
            "spike_generator", params={"spike_times": [round(t - 1.0, 6) for t in times]}
        )
        nest.Connect(gen, node, syn_spec={"delay": 1.0})
        return node

    pre_p, post_p, dopa_p = parrot(pre), parrot(post), parrot(dopa)
    post_p.set({"tau_minus": tau_minus_ms})
    vt = nest.Create("volume_transmitter", params={"deliver_interval": deliver_interval})
    nest.Connect(dopa_p, vt, syn_spec={"delay": 1.0})
    wr = nest.Create("weight_recorder")
    nest.CopyModel(
        "stdp_dopamine_synapse",
        "dreach_test_dopa",
        {**params, "volume_transmitter": vt, "weight_recorder": wr},
    )
    nest.Connect(
        pre_p,
        post_p,
        syn_spec={
            "synapse_model": "dreach_test_dopa",
            "weight": weight,
            "delay": delay_ms,
            "receptor_type": 1,
        },
    )
    nest.Simulate(t_stop_ms)
    state = nest.GetConnections(pre_p, post_p).get(["weight", "c", "n", "Kplus"])
    return wr.events["times"], wr.events["weights"], state


def _train(rng, rate_hz, t0_ms, t1_ms):
    """Sorted unique grid times (0.1 ms) of a Poisson-like train in [t0, t1)."""
    k = rng.poisson(rate_hz * (t1_ms - t0_ms) / 1000.0)
    return np.unique(rng.integers(int(round(t0_ms * 10)), int(round(t1_ms * 10)), k)) / 10.0


NEURON_CASES = [
    ("defaults", {}),
    ("paper sensory", {"C_m": 100.0, "tau_m": 10.0}),
    ("paper action", {"C_m": 50.0, "tau_m": 50.0}),
    ("singular tau_m == tau_syn_ex", {"tau_m": 2.0, "C_m": 100.0}),
    (
        "singular tau_m == tau_syn_in, E_L, I_e, t_ref",
        {
            "tau_m": 5.0,
            "tau_syn_in": 5.0,
            "E_L": -65.0,
            "I_e": 120.0,
            "t_ref": 3.3,
            "V_reset": -72.0,
        },
    ),
]


@pytest.mark.nest
@pytest.mark.parametrize(
    "seed,case", list(enumerate(NEURON_CASES)), ids=[c[0] for c in NEURON_CASES]
)
def test_neuron_trace_matches_nest(seed, case):
    """V_m within 1e-9 mV at every step and identical spike times, mixed exc./inh. random input."""
    _, params = case
    rng = np.random.default_rng(seed)
    times = np.sort(rng.integers(1, 1500, 250)) / 10.0  # duplicates allowed: they add up
    weights = rng.normal(250.0, 600.0, times.size)  # about a third inhibitory, some strong
    t_nest, v_nest, s_nest = _nest_neuron(times, weights, 160.0, params)
    ref = neuron_trace(times, weights, 160.0, params)
    np.testing.assert_array_equal(ref["times_ms"], t_nest)
    assert np.max(np.abs(ref["v_m"] - v_nest)) <= 1e-9
    np.testing.assert_array_equal(ref["spike_times_ms"], s_nest)
    assert s_nest.size >= 2, "the case must make the neuron fire"


SYNAPSE_CASES = [
    # (name, params, initial weight, rates pre/post/dopa in Hz, extra kwargs)
    ("NEST defaults, b=0, hits Wmin", {}, 1.0, (60, 60, 40), {}),
    ("paper, b=0", PAPER_SYNAPSE, 20.0, (80, 80, 60), {}),
    ("paper, b=0.02 crossed by dopamine", {**PAPER_SYNAPSE, "b": 0.02}, 30.0, (80, 80, 20), {}),
    (
        "paper, dopamine-driven to Wmax",
        {**PAPER_SYNAPSE, "A_minus": 0.2},
        900.0,
        (150, 150, 300),
        {},
    ),
    (
        "defaults b=0.05, deliver_interval 2, delay 1.5",
        {"b": 0.05, "Wmax": 5.0},
        2.0,
        (120, 120, 100),
        {"deliver_interval": 2, "delay_ms": 1.5},
    ),
    (
        "defaults, t_stop off the slice grid",
        {"tau_n": 20.0},
        1.0,
        (100, 100, 100),
        {"t_stop_ms": 123.4},
    ),
]


@pytest.mark.nest
@pytest.mark.parametrize(
    "seed,case", list(enumerate(SYNAPSE_CASES)), ids=[c[0] for c in SYNAPSE_CASES]
)
def test_dopamine_synapse_trace_matches_nest(seed, case):
    """weight_recorder weights and final GetStatus weight, c, n, Kplus within 1e-9 relative."""
    _, params, w0, (r_pre, r_post, r_dopa), extra = case
    extra = dict(extra)
    t_stop = extra.pop("t_stop_ms", 300.0)
    rng = np.random.default_rng(1000 + seed)
    pre, post = _train(rng, r_pre, 1.1, t_stop), _train(rng, r_post, 1.1, t_stop)
    dopa = _train(rng, r_dopa, 1.1, t_stop)
    t_nest, w_nest, state = _nest_dopamine_synapse(
        pre,
        post,
        dopa,
        t_stop,
        params,
        w0,
        delay_ms=extra.get("delay_ms", 1.0),
        deliver_interval=extra.get("deliver_interval", 1),
    )
    ref = dopamine_synapse_trace(pre, post, dopa, t_stop, params, weight=w0, **extra)
    assert w_nest.size >= 10
    np.testing.assert_array_equal(ref["pre_times_ms"], t_nest)
    np.testing.assert_allclose(ref["weights"], w_nest, rtol=1e-9, atol=1e-12)
    for key in ("c", "n", "Kplus"):
        assert ref[key] == pytest.approx(state[key], rel=1e-9, abs=1e-12), key
    assert ref["final_weight"] == pytest.approx(state["weight"], rel=1e-9, abs=1e-12)


@pytest.mark.nest
def test_dopamine_cases_reach_the_bounds():
    """The random cases above do reach Wmin and Wmax (checked on the reference)."""
    hit = set()
    for seed, (_, params, w0, (r_pre, r_post, r_dopa), extra) in enumerate(SYNAPSE_CASES):
        extra = dict(extra)
        t_stop = extra.pop("t_stop_ms", 300.0)
        rng = np.random.default_rng(1000 + seed)
        pre, post = _train(rng, r_pre, 1.1, t_stop), _train(rng, r_post, 1.1, t_stop)
        dopa = _train(rng, r_dopa, 1.1, t_stop)
        ref = dopamine_synapse_trace(pre, post, dopa, t_stop, params, weight=w0, **extra)
        p = {"Wmin": 0.0, "Wmax": 200.0, **params}
        if np.any(ref["weights"] == p["Wmin"]):
            hit.add("Wmin")
        if np.any(ref["weights"] == p["Wmax"]) or ref["final_weight"] == p["Wmax"]:
            hit.add("Wmax")
    assert hit == {"Wmin", "Wmax"}


@pytest.mark.nest
def test_late_pre_spike_refacilitates_like_nest():
    """NEST quirk: a post spike archived before a late-delivered pre spike is facilitated twice."""
    params = {"tau_c": 1000.0, "tau_n": 200.0}
    _, _, state = _nest_dopamine_synapse([2.0, 5.3], [4.8], [], 10.0, params, 1.0)
    ref = dopamine_synapse_trace([2.0, 5.3], [4.8], [], 10.0, params)
    # one facilitation at 5.8 ms (post 4.8 + delay) with Kplus of both pre spikes would give:
    single = 1.0 * (np.exp(-3.8 / 20) + np.exp(-0.5 / 20)) * np.exp(-4.2 / 1000)
    # NEST adds the contribution of the pre spike at 2.0 once more:
    twice = single + np.exp(-3.8 / 20) * np.exp(-4.2 / 1000)
    assert state["c"] == pytest.approx(twice, rel=1e-12)
    assert ref["c"] == pytest.approx(state["c"], rel=1e-12)
