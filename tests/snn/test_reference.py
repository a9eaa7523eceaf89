"""dreach.snn.reference against closed forms: PSPs, decay, ISI, dopamine STDP pairings, STICK."""

import math

import numpy as np
import pytest

from dreach.snn.reference import (
    STICK_DEFAULTS,
    ReferenceInputError,
    dopamine_synapse_trace,
    iaf_psc_exp_propagators,
    neuron_trace,
    stick_neuron,
    subtract,
    subtract_spikes,
)


def _psp_mv(t_ms, w_pa, tau_m, tau_s, c_m):
    """Analytic PSP of an exponential PSC of amplitude w starting at t = 0 (0 for t < 0)."""
    t = np.maximum(t_ms, 0.0)
    if tau_m == tau_s:
        return w_pa / c_m * t * np.exp(-t / tau_m)
    return (
        w_pa * tau_s * tau_m / (c_m * (tau_m - tau_s)) * (np.exp(-t / tau_m) - np.exp(-t / tau_s))
    )


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"C_m": 100.0, "tau_m": 10.0},
        {"C_m": 50.0, "tau_m": 50.0},
        {"tau_m": 2.0},
        {"tau_syn_in": 7.0},
    ],
)
@pytest.mark.parametrize("w_pa", [150.0, -220.0])
def test_single_input_gives_the_analytic_psp(params, w_pa):
    """Subthreshold V after one input equals E_L + the PSC->PSP closed form (exact integration)."""
    p = {"C_m": 250.0, "tau_m": 10.0, "tau_syn_ex": 2.0, "tau_syn_in": 2.0, **params}
    tau_s = p["tau_syn_ex"] if w_pa >= 0 else p["tau_syn_in"]
    ref = neuron_trace([3.0], [w_pa], 60.0, params)
    t_arrive = 3.0 + 1.0  # the current jumps in the step ending at t + delay
    expected = -70.0 + _psp_mv(ref["times_ms"] - t_arrive, w_pa, p["tau_m"], tau_s, p["C_m"])
    np.testing.assert_allclose(ref["v_m"], expected, rtol=0, atol=1e-12)
    assert ref["spike_times_ms"].size == 0


def test_free_decay_and_constant_current_relaxation():
    """V(t) = E_L + (V0 - E_L) e^{-t/tau} + I_e R (1 - e^{-t/tau}), subthreshold."""
    ref = neuron_trace([], [], 50.0, {"V_m": -60.0, "I_e": 200.0, "E_L": -70.0})
    t = ref["times_ms"]
    expected = -70.0 + 10.0 * np.exp(-t / 10.0) + 200.0 * 10.0 / 250.0 * (1 - np.exp(-t / 10.0))
    np.testing.assert_allclose(ref["v_m"], expected, rtol=0, atol=1e-11)


def test_constant_current_isi_is_t_ref_plus_grid_crossing_time():
    """Above rheobase the ISI is t_ref + tau ln(IR/(IR-theta)) rounded up to the grid."""
    i_e, tau_m, c_m, t_ref = 500.0, 10.0, 250.0, 2.0
    ref = neuron_trace([], [], 200.0, {"I_e": i_e, "t_ref": t_ref})
    ir, theta = i_e * tau_m / c_m, 15.0
    t_cross = tau_m * math.log(ir / (ir - theta))
    first = math.ceil(t_cross / 0.1 - 1e-9) * 0.1
    spikes = ref["spike_times_ms"]
    assert spikes[0] == pytest.approx(first, abs=1e-9)
    np.testing.assert_allclose(np.diff(spikes), t_ref + first, atol=1e-9)
    # while refractory V is clamped at V_reset
    k = int(round(spikes[0] / 0.1))
    np.testing.assert_array_equal(ref["v_m"][k - 1 : k + 20], -70.0)
    assert ref["v_m"][k + 20] > -70.0


def test_singular_propagator_is_the_limit_of_the_regular_one():
    """P21 at tau_m == tau_syn (h/C e^{-h/tau}) is the limit of the regular formula."""
    sing = iaf_psc_exp_propagators({"tau_m": 2.0}, 0.1)["P21ex"]
    near = iaf_psc_exp_propagators({"tau_m": 2.0 + 1e-6}, 0.1)["P21ex"]
    assert sing == pytest.approx(0.1 / 250.0 * math.exp(-0.1 / 2.0), rel=1e-15)
    assert near == pytest.approx(sing, rel=1e-6)


def test_off_grid_times_are_rejected():
    with pytest.raises(ReferenceInputError, match="grid"):
        neuron_trace([1.05], [10.0], 10.0)
    with pytest.raises(ReferenceInputError, match="unknown parameter"):
        neuron_trace([], [], 10.0, {"tau": 3.0})


# ------------------------------------------------------------------------------------------------
# stdp_dopamine_synapse


def test_zero_dopamine_leaves_the_weight_unchanged():
    """b = 0 and no dopamine: c moves with every pairing, but w never does."""
    rng = np.random.default_rng(5)
    pre = (
        np.unique(rng.integers(11, 2900, 40)) / 10.0
    )  # none in the last 1 ms slice (not yet delivered)
    post = np.unique(rng.integers(11, 3000, 40)) / 10.0
    ref = dopamine_synapse_trace(pre, post, [], 300.0, {"A_plus": 1.2, "A_minus": 1.1}, weight=17.0)
    np.testing.assert_allclose(ref["pre_times_ms"], pre, atol=1e-9)
    np.testing.assert_array_equal(ref["weights"], 17.0)
    assert ref["final_weight"] == 17.0
    assert ref["c"] != 0.0


def test_one_pairing_then_dopamine_changes_w_by_the_closed_form():
    """pre 10, post 20 (at the synapse 21), dopamine parrot 30 (VT at 31); weight at 100 ms."""
    cp = {
        "A_plus": 1.2,
        "A_minus": 1.1,
        "tau_plus": 20.0,
        "tau_c": 150.0,
        "tau_n": 10.0,
        "Wmin": 0.0,
        "Wmax": 1000.0,
    }
    ref = dopamine_synapse_trace([10.0], [20.0], [30.0], 100.0, cp, weight=50.0)
    c_pair = cp["A_plus"] * math.exp(-(21.0 - 10.0) / cp["tau_plus"])
    c_at_dopa = c_pair * math.exp(-(31.0 - 21.0) / cp["tau_c"])
    k = 1 / cp["tau_c"] + 1 / cp["tau_n"]
    dw = c_at_dopa * (1 / cp["tau_n"]) * (1 - math.exp(-k * (100.0 - 31.0))) / k
    np.testing.assert_array_equal(ref["weights"], [50.0])  # the pre spike is sent before any change
    assert ref["final_weight"] == pytest.approx(50.0 + dw, rel=1e-12)
    assert ref["c"] == pytest.approx(c_pair * math.exp(-(100.0 - 21.0) / cp["tau_c"]), rel=1e-12)
    assert ref["n"] == pytest.approx(
        math.exp(-(100.0 - 31.0) / cp["tau_n"]) / cp["tau_n"], rel=1e-12
    )


def test_post_before_pre_depresses_by_a_minus_k_minus():
    """post 10 then pre 25: c = -A_minus exp(-(25 - 1 - 10)/tau_minus) at the pre spike."""
    ref = dopamine_synapse_trace([25.0], [10.0], [], 30.0, {"A_minus": 1.5}, tau_minus_ms=20.0)
    assert ref["c"] == pytest.approx(
        -1.5 * math.exp(-14.0 / 20.0) * math.exp(-5.0 / 1000.0), rel=1e-12
    )


def test_baseline_b_without_dopamine_drifts_w_by_minus_b_integral_of_c():
    """n = 0 and b > 0: dw = -b c0 tau_c (1 - e^{-T/tau_c}) after a pairing."""
    cp = {"A_plus": 1.0, "tau_c": 100.0, "b": 0.01, "Wmin": -1e9, "Wmax": 1e9}
    ref = dopamine_synapse_trace([10.0], [20.0], [], 80.0, cp, weight=5.0)
    c0 = math.exp(-11.0 / 20.0)
    dw = -cp["b"] * c0 * cp["tau_c"] * (1 - math.exp(-(80.0 - 21.0) / cp["tau_c"]))
    assert ref["final_weight"] == pytest.approx(5.0 + dw, rel=1e-12)


def test_weight_is_clipped_at_each_trigger():
    cp = {"A_plus": 50.0, "tau_c": 150.0, "tau_n": 10.0, "Wmin": 0.0, "Wmax": 2.0}
    ref = dopamine_synapse_trace([10.0], [20.0], [30.0, 30.0, 31.0], 100.0, cp, weight=1.0)
    assert ref["final_weight"] == 2.0


# ------------------------------------------------------------------------------------------------
# STICK


def test_w_acc_charges_v_to_threshold_in_exactly_t_max():
    p = STICK_DEFAULTS
    t_max = p["T_min"] + p["T_cod"]
    w_acc = p["V_t"] * p["tau_m"] / t_max
    out = stick_neuron([(5.0, "ge", w_acc)], 300.0)
    np.testing.assert_allclose(out["spike_times_ms"], [5.0 + t_max], rtol=0, atol=1e-12)
    w_bar = p["V_t"] * p["tau_m"] / p["T_cod"]
    out = stick_neuron([(0.0, "ge", w_bar)], 300.0)
    np.testing.assert_allclose(out["spike_times_ms"], [p["T_cod"]], rtol=0, atol=1e-12)
    assert out["V"] == 0.0 and out["g_e"] == 0.0  # reset after the spike


def test_gated_gf_charges_along_the_exponential_closed_form():
    """V(t) = g_f tau_f (1 - e^{-t/tau_f}) / tau_m once the gate opens: closed-form crossing."""
    p = STICK_DEFAULTS
    g_f = 80.0  # g_f tau_f / tau_m = 16 > V_t
    out = stick_neuron([(2.0, "gf", g_f), (2.0, "gate", 1.0)], 100.0)
    t_cross = -p["tau_f"] * math.log(1 - p["V_t"] * p["tau_m"] / (g_f * p["tau_f"]))
    np.testing.assert_allclose(out["spike_times_ms"], [2.0 + t_cross], rtol=1e-12)
    closed = stick_neuron([(2.0, "gf", g_f)], 100.0)  # gate closed: no charge
    assert closed["spike_times_ms"].size == 0 and closed["V"] == 0.0


def test_v_synapses_sum_and_reset():
    out = stick_neuron([(1.0, "V", 5.0), (2.0, "V", 5.0), (3.0, "V", 9.99)], 10.0)
    np.testing.assert_allclose(out["spike_times_ms"], [2.0])
    assert out["V"] == pytest.approx(9.99)


def test_subtract_worked_example():
    """x1 = 0.73, x2 = 0.62: output+ at 76.02 and 97.02 ms with T_neu = 0.01 ms (0.01 ms grid)."""
    fine = subtract_spikes(0.73, 0.62, t_neu_ms=0.01, resolution_ms=0.01)
    np.testing.assert_allclose(fine["output+"], [76.02, 97.02], atol=1e-9)
    assert fine["output-"].size == 0 and fine["value"] == pytest.approx(0.11, abs=1e-12)
    coarse = subtract_spikes(0.73, 0.62)  # T_neu = resolution = 0.1 ms: latency 4 T_syn + 2 T_neu
    np.testing.assert_allclose(coarse["output+"], [76.2, 97.2], atol=1e-9)
    assert all(v == 0.0 for v in coarse["final_v"].values())


def test_subtract_on_random_pairs():
    rng = np.random.default_rng(11)
    for x1, x2 in rng.uniform(0, 1, (60, 2)):
        g1, g2 = round(x1, 3), round(x2, 3)  # on the grid (h / T_cod = 0.001): exact
        out = subtract_spikes(g1, g2)
        assert out["value"] == pytest.approx(g1 - g2, abs=1e-9)
        assert (out["output-"].size == 0) == (g1 >= g2)
        assert all(v == 0.0 for v in out["final_v"].values())
        # off the grid: each input interval is rounded, so the error is at most one step / T_cod
        assert abs(subtract(x1, x2) - (x1 - x2)) <= 0.1 / 100.0 + 1e-12
    assert subtract(0.4, 0.4) == 0.0 and subtract(1.0, 0.0) == pytest.approx(1.0)
    assert subtract(0.0, 1.0) == pytest.approx(-1.0)


def test_subtract_rejects_values_outside_unit_interval():
    with pytest.raises(ReferenceInputError, match="outside"):
        subtract(1.2, 0.3)


def test_synapse_inputs_nest_would_reject_are_rejected():
    with pytest.raises(ReferenceInputError, match="strictly increasing"):
        dopamine_synapse_trace([5.0, 5.0], [], [], 10.0)
    with pytest.raises(ReferenceInputError, match="Wmin"):
        dopamine_synapse_trace([], [], [], 10.0, {"Wmin": 5.0, "Wmax": 1.0})
    with pytest.raises(ReferenceInputError, match="min_delay_ms"):
        dopamine_synapse_trace([], [], [], 10.0, delay_ms=0.5)
