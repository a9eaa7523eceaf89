"""JointNetworks: delays, plasticity switches, bounds, determinism, checkpoints and bad input."""

from __future__ import annotations

import json

import numba
import numpy as np
import pytest

from dreach.exceptions import DreachError, WeightsError
from dreach.loop.build import save_weights
from dreach.snn import network as network_module
from dreach.snn.memory import aligned_zeros, lane_layout, row_length
from dreach.snn.network import PARALLEL_MIN_NETWORKS, JointNetworks
from dreach.spec import NetworkSpec


def _net(**kw) -> NetworkSpec:
    return NetworkSpec.model_validate(kw)


def _drive(eng: JointNetworks, n_cycles: int, reward: float = 1.0, plastic=True, seed=0,
           keep_traces=None, after_first=None):
    """Run n_cycles with moving targets and rewards; return the stacked StepResults
    (``after_first``: called with the engine after the first cycle)."""
    rs = np.random.default_rng(seed)
    shape = (eng.n_batch, eng.n_joints)
    angle = np.zeros(shape)
    out = []
    for c in range(n_cycles):
        target = np.full(shape, 40.0 if (c // 10) % 2 == 0 else -40.0)
        r_up = reward * (rs.random(shape) < 0.5)
        r_dn = reward * (rs.random(shape) < 0.5)
        pl = np.full(eng.n_batch, plastic, dtype=bool) if np.ndim(plastic) == 0 else plastic
        res = eng.step(angle, target, r_up, r_dn, pl, keep_traces=keep_traces)
        angle = angle + res.delta_deg
        out.append(res)
        if c == 0 and after_first is not None:
            after_first(eng)
    return out


def test_spike_reaches_targets_exactly_one_delay_later():
    """With one sensory spike enough to fire an action neuron, the action spike comes d + 1 steps
    after it: the input lands in the step ending at t + d and V responds in the next step."""
    net = _net(action_neuron={"c_m_pf": 1.0, "tau_m_ms": 50.0},
               synapse={"w_init_min": 900.0, "w_init_max": 1000.0},
               exploration={"rate_hz": 0.0, "weight_pa": 30.0}, wta_weight_pa=0.0)
    eng = JointNetworks(net, 1, 1, [0])
    z = np.zeros((1, 1))
    eng.step(z, z + 50.0, z, z, np.zeros(1, bool), record_inputs=True)
    spk = eng.last_inputs["spikes"][0]
    first_sensory = np.nonzero(spk[: eng.n_pre].any(axis=0))[0][0]
    first_action = np.nonzero(spk[eng.n_pre : eng.n_pre + eng.n_post].any(axis=0))[0][0]
    assert first_action - first_sensory == eng.d_steps + 1


def test_zero_dopamine_leaves_weights_unchanged():
    """No reward ever: n stays 0, so no weight moves (bit for bit), though STDP traces do."""
    eng = JointNetworks(NetworkSpec(preset="paper"), 2, 2, [0, 1])
    w0 = eng.weights()
    _drive(eng, 20, reward=0.0)
    np.testing.assert_array_equal(eng.weights(), w0)
    assert np.abs(eng.ct).max() > 0.0


def test_plastic_false_freezes_weights_bit_for_bit():
    """plastic=False with reward on: weights identical; the plastic twin's weights do move."""
    frozen = JointNetworks(NetworkSpec(preset="paper"), 1, 2, [3])
    learning = JointNetworks(NetworkSpec(preset="paper"), 1, 2, [3])
    w0 = frozen.weights()
    _drive(frozen, 20, plastic=False)
    _drive(learning, 20, plastic=True)
    np.testing.assert_array_equal(frozen.weights(), w0)
    assert np.abs(learning.weights() - w0).max() > 10.0


def test_plastic_per_joint_freezes_only_that_joint():
    """plastic (n_batch, n_joints): each joint network behaves bit for bit as in a twin where
    every joint has its flag (the networks of one run share nothing)."""
    mixed = JointNetworks(NetworkSpec(preset="dreach"), 2, 2, [3, 4])
    frozen = JointNetworks(NetworkSpec(preset="dreach"), 2, 2, [3, 4])
    learning = JointNetworks(NetworkSpec(preset="dreach"), 2, 2, [3, 4])
    w0 = mixed.weights()
    flags = np.array([[False, True], [True, False]])
    a = _drive(mixed, 20, plastic=flags)
    b = _drive(frozen, 20, plastic=False)
    c = _drive(learning, 20, plastic=True)
    w = mixed.weights()
    for run, joint in zip(*np.nonzero(~flags), strict=True):
        np.testing.assert_array_equal(w[run, joint], w0[run, joint])
        np.testing.assert_array_equal(w[run, joint], frozen.weights()[run, joint])
        assert [r.s_up[run, joint] for r in a] == [r.s_up[run, joint] for r in b]
    for run, joint in zip(*np.nonzero(flags), strict=True):
        np.testing.assert_array_equal(w[run, joint], learning.weights()[run, joint])
        assert [r.s_down[run, joint] for r in a] == [r.s_down[run, joint] for r in c]
        assert np.abs(w[run, joint] - w0[run, joint]).max() > 10.0


def test_extreme_inputs_stay_finite_and_bounded():
    """Huge rates, weights and learning rates for 60 cycles: no NaN, weights within [Wmin, Wmax]."""
    net = _net(state_drive={"rate_hz": 1e6, "weight_pa": 1e5},
               reward_drive={"rate_hz": 1e6, "weight_pa": 1e5},
               exploration={"rate_hz": 1e6, "weight_pa": 1e5},
               synapse={"a_plus": 1e4, "a_minus": 1e4, "tau_n_ms": 0.5, "tau_c_ms": 5000.0},
               wta_weight_pa=-1e5)
    eng = JointNetworks(net, 1, 2, [0])
    res = _drive(eng, 60, reward=1.0)
    w = eng.weights()
    assert np.all(np.isfinite(w)) and w.min() >= 10.0 and w.max() <= 1000.0
    for name in ("v", "i_ex", "i_in", "ct", "kplus", "kminus", "n_vt"):
        assert np.all(np.isfinite(getattr(eng, name))), name
    assert all(np.all(np.isfinite(r.dopamine)) for r in res)
    # b != 0 path (flush at every dopamine spike and trigger) under the same abuse
    eng_b = JointNetworks(_net(synapse={"b": 0.5, "a_plus": 1e3}), 1, 1, [0])
    _drive(eng_b, 20)
    wb = eng_b.weights()
    assert np.all(np.isfinite(wb)) and wb.min() >= 10.0 and wb.max() <= 1000.0


def _trained_pair(preset: str, net_kw: dict | None = None):
    """Two identical engines (3 runs x 2 joints), trained for 40 cycles so that the action
    neurons fire at a high rate (many post spikes per step, the case the trace skip saves)."""
    net = NetworkSpec.model_validate({"preset": preset, **(net_kw or {})})
    engines = [JointNetworks(net, 3, 2, [4, 5, 6]) for _ in range(2)]
    for eng in engines:
        _drive(eng, 40, reward=1.0, plastic=True)
    return engines


@pytest.mark.parametrize("preset,net_kw", [("paper", None), ("dreach", None),
                                           ("paper", {"action_neuron": {"c_m_pf": 50.0, "tau_m_ms": 50.0,
                                                                      "tau_syn_in_ms": 3.0}})])
def test_frozen_without_traces_gives_the_same_spikes_and_weights(preset, net_kw):
    """keep_traces False for runs 0 and 2 (run 1 keeps them, sharing their block): every output
    of 30 frozen cycles, the weights and every non-trace state array equal the twin's that keeps
    its traces, bit for bit; the skipped traces stop moving after the first cycle (which drains
    the post spikes still in flight)."""
    kept, skipped = _trained_pair(preset, net_kw)
    keep = np.array([False, True, False])
    assert kept.last_counts[:, kept.n_pre:kept.n_pre + kept.n_post].sum() > 100 * 6
    res_k = _drive(kept, 30, reward=1.0, plastic=False, seed=3)
    first = []
    res_s = _drive(skipped, 30, reward=1.0, plastic=False, seed=3, keep_traces=keep,
                   after_first=lambda eng: first.append(eng.ct.copy()))
    ct_after_first = first[0]
    for a, b in zip(res_k, res_s, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(kept.weights(), skipped.weights())
    sd_k, sd_s = kept.state_dict(), skipped.state_dict()
    for k in sd_k:
        if k not in ("ct", "kplus", "kminus", "pring", "pcount", "traces_kept"):
            np.testing.assert_array_equal(sd_k[k], sd_s[k], err_msg=k)
    g_skip = np.repeat(~keep, 2)
    for k in ("ct", "kplus", "kminus"):  # the run that keeps its traces has NEST's
        np.testing.assert_array_equal(sd_k[k][~g_skip], sd_s[k][~g_skip], err_msg=k)
    np.testing.assert_array_equal(skipped.ct[g_skip], ct_after_first[g_skip])
    assert not np.array_equal(kept.ct[g_skip], skipped.ct[g_skip])
    np.testing.assert_array_equal(skipped.traces_kept, ~g_skip)


@pytest.mark.parametrize("preset,frozen", [("dreach", False), ("graded_precise", True)])
def test_recording_the_inputs_changes_nothing(preset, frozen):
    """A cycle that records its inputs steps the subtract block at every grid step and draws every
    source count exactly; one that does not runs the block at its pending steps alone and draws
    by the thresholds (and only the driven sensory population). Two twins, one recording every
    other cycle: every output of 12 cycles and every state array equal, bit for bit."""
    a = JointNetworks(NetworkSpec(preset=preset), 2, 3, [4, 5])
    b = JointNetworks(NetworkSpec(preset=preset), 2, 3, [4, 5])
    rs = np.random.default_rng(1)
    angle = rs.uniform(-60, 60, (2, 3))
    target = rs.uniform(-60, 60, (2, 3))
    keep = np.zeros(2, bool) if frozen else None
    for c in range(12):
        r_up = 0.0 if frozen else rs.random((2, 3)) * (rs.random((2, 3)) < 0.5)
        r_dn = 0.0 if frozen else rs.random((2, 3)) * (rs.random((2, 3)) < 0.5)
        r_up, r_dn = np.broadcast_to(r_up, (2, 3)), np.broadcast_to(r_dn, (2, 3))
        pl = np.full(2, not frozen)
        res_a = a.step(angle, target, r_up, r_dn, pl, keep_traces=keep)
        res_b = b.step(angle, target, r_up, r_dn, pl, keep_traces=keep, record_inputs=c % 2 == 0)
        for x, y in zip(res_a, res_b, strict=True):
            np.testing.assert_array_equal(x, y)
        angle = angle + res_a.delta_deg
    assert np.abs(a.last_counts).sum() > 0
    sd_a, sd_b = a.state_dict(), b.state_dict()
    for k in sd_a:
        np.testing.assert_array_equal(sd_a[k], sd_b[k], err_msg=k)


def test_a_network_without_traces_cannot_learn_again(tmp_path):
    """After a cycle with keep_traces False, a plastic step raises (also after a checkpoint
    round trip); its batch-mates that kept their traces still learn."""
    eng = JointNetworks(NetworkSpec(preset="paper"), 2, 1, [0, 1])
    z = np.zeros((2, 1))
    eng.step(z, z + 30.0, z, z, np.zeros(2, bool), keep_traces=np.array([False, True]))
    with pytest.raises(DreachError, match="run 0 joint 0 is plastic"):
        eng.step(z, z + 30.0, z, z, np.array([True, False]))
    eng.step(z, z + 30.0, z, z, np.array([False, True]))  # run 1 kept its traces
    path = tmp_path / "ck.npz"
    save_weights(eng, path)
    back = JointNetworks.load(path, NetworkSpec(preset="paper"))
    np.testing.assert_array_equal(back.traces_kept, [False, True])
    with pytest.raises(DreachError, match="eligibility traces are not kept"):
        back.step(z, z + 30.0, z, z, np.array([True, True]))
    with pytest.raises(DreachError, match="keep_traces must have shape"):
        back.step(z, z, z, z, np.zeros(2, bool), keep_traces=np.ones(3, bool))


def test_checkpoint_restore_then_continue_is_bit_identical(tmp_path):
    """save after 6 cycles, load, run 6 more == 12 uninterrupted cycles, bit for bit."""
    net = NetworkSpec(preset="paper")
    ref = JointNetworks(net, 2, 3, [7, 8])
    res_ref = _drive(ref, 6) + _drive(ref, 6, seed=1)
    part = JointNetworks(net, 2, 3, [7, 8])
    _drive(part, 6)
    path = tmp_path / "ck.npz"
    save_weights(part, path)
    restored = JointNetworks.load(path, net)
    res_b = _drive(restored, 6, seed=1)
    for a, b in zip(res_ref[6:], res_b):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    sd_a, sd_b = ref.state_dict(), restored.state_dict()
    for k in sd_a:
        np.testing.assert_array_equal(sd_a[k], sd_b[k], err_msg=k)


def test_checkpoint_of_other_network_is_rejected(tmp_path):
    """Wrong shape or other spec -> WeightsError (one line)."""
    eng = JointNetworks(NetworkSpec(preset="paper"), 1, 2, [0])
    path = tmp_path / "ck.npz"
    save_weights(eng, path)
    with pytest.raises(WeightsError, match="shape"):
        JointNetworks(NetworkSpec(preset="paper"), 1, 3, [0]).load_state_dict(dict(np.load(path)))
    with pytest.raises(WeightsError, match="spec"):
        JointNetworks.load(path, _net(populations={"sensory": 10}))
    with pytest.raises(WeightsError, match="not found"):
        JointNetworks.load(tmp_path / "missing.npz", NetworkSpec(preset="paper"))


def test_checkpoint_ignores_the_loops_learning_rules(tmp_path):
    """The graded reward and rest_after_hold_steps are rules of the loop (``loop`` in a spec, no
    field of the network): weights trained under one setting load under another, and checkpoints
    written while the network held them still load; the dopamine baseline b belongs to the
    network and does not."""
    path = tmp_path / "ck.npz"
    save_weights(JointNetworks(_net(synapse={"b": 0.05}), 1, 2, [0]), path)
    assert "reward_scale_deg" not in NetworkSpec.model_fields
    other_rules = _net(synapse={"b": 0.05})
    np.testing.assert_array_equal(JointNetworks.load(path, other_rules).weights(),
                                  JointNetworks(_net(synapse={"b": 0.05}), 1, 2, [0]).weights())
    with pytest.raises(WeightsError, match="spec"):
        JointNetworks.load(path, _net(synapse={"b": 0.1}))
    # a checkpoint written while the fingerprint still held reward_scale_deg loads too
    d = dict(np.load(path))
    old_fields = json.loads(str(d["spec"]))
    d["spec"] = np.array(json.dumps({**old_fields, "reward_scale_deg": 3.0}, sort_keys=True))
    JointNetworks(other_rules, 1, 2, [0]).load_state_dict(d)
    d["spec"] = np.array("not json")
    with pytest.raises(WeightsError, match="spec"):
        JointNetworks(other_rules, 1, 2, [0]).load_state_dict(d)


def test_one_and_two_threads_give_identical_runs():
    """Same seeds, 1 vs 2 numba threads (parallel kernel, 18 networks): identical spikes/weights."""
    out = []
    for threads in (1, 2):
        numba.set_num_threads(threads)
        eng = JointNetworks(NetworkSpec(preset="paper"), 2, 9, [1, 2])
        assert eng.n_batch * eng.n_joints >= PARALLEL_MIN_NETWORKS
        res = _drive(eng, 5)
        out.append((np.stack([r.s_up for r in res]), np.stack([r.s_down for r in res]),
                    eng.weights()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for a, b in zip(*out):
        np.testing.assert_array_equal(a, b)
    # the serial kernel (used for small batches) gives the same networks the same spikes
    big = np.stack([r.s_up for r in _drive(JointNetworks(NetworkSpec(preset="paper"), 2, 9, [1, 2]), 5, 0.0)])
    small = np.stack([r.s_up for r in _drive(JointNetworks(NetworkSpec(preset="paper"), 1, 9, [1]), 5, 0.0)])
    np.testing.assert_array_equal(small[:, 0], big[:, 0])


def test_same_seed_same_run_whatever_the_batch_position():
    """Seeds [5, 9] and [9, 5]: the runs are swapped copies of each other; seed 5 twice: equal."""
    a = JointNetworks(NetworkSpec(preset="paper"), 2, 2, [5, 9])
    b = JointNetworks(NetworkSpec(preset="paper"), 2, 2, [9, 5])
    ra, rb = _drive(a, 5, reward=0.0), _drive(b, 5, reward=0.0)
    for x, y in zip(ra, rb):
        np.testing.assert_array_equal(x.s_up[0], y.s_up[1])
        np.testing.assert_array_equal(x.s_down[1], y.s_down[0])
    np.testing.assert_array_equal(a.weights()[0], b.weights()[1])


def test_lane_layout_pads_rows_not_lanes():
    """The fewest blocks, lanes as even as can be, no padding lane; each row of a block's state
    (neurons x lanes) is padded to whole 64-byte lines instead, and the arrays start on a line."""
    assert lane_layout(60, 100) == (4, 15)
    assert lane_layout(13, 100) == (1, 13)
    assert lane_layout(17, 100) == (2, 9)
    assert lane_layout(1, 100) == (1, 1) and lane_layout(2048, 100) == (128, 16)
    assert row_length(100, 13) == 1304 and row_length(100, 16) == 1600 and row_length(101, 1) == 104
    for n in (13, 60):
        eng = JointNetworks(NetworkSpec(preset="paper"), 1, n, [0])
        for x in (eng.state.S, eng.state.ring, eng.state.src_key, eng.state.src_key_big):
            assert x.ctypes.data % 64 == 0 and (x.shape[-1] * x.itemsize) % 64 == 0
            assert x.shape[-1] == row_length(eng.n_iaf, eng.lanes)
    z = aligned_zeros((3, 5), np.uint32)
    assert z.ctypes.data % 64 == 0 and z.shape == (3, 5) and not z.any()


def test_padding_lanes_and_columns_change_no_spike(monkeypatch):
    """13 networks in 13 lanes (padded row) against the same 13 in 16 lanes (three padding
    lanes) and in an unpadded row: every output, weight and state array equal, learning on."""
    tight = JointNetworks(NetworkSpec(preset="dreach"), 1, 13, [4])
    monkeypatch.setattr(network_module, "lane_layout", lambda n, n_iaf: (1, 16))
    padded = JointNetworks(NetworkSpec(preset="dreach"), 1, 13, [4])
    monkeypatch.setattr(network_module, "lane_layout", lambda n, n_iaf: (1, n))
    monkeypatch.setattr(network_module, "row_length", lambda n_iaf, lanes: n_iaf * lanes)
    unpadded = JointNetworks(NetworkSpec(preset="dreach"), 1, 13, [4])
    assert (tight.lanes, padded.lanes, unpadded.lanes) == (13, 16, 13)
    assert (tight.state.S.shape[-1], unpadded.state.S.shape[-1]) == (1304, 1300)
    runs = [_drive(e, 6) for e in (tight, padded, unpadded)]
    for other in runs[1:]:
        for x, y in zip(runs[0], other):
            for a, b in zip(x, y):
                np.testing.assert_array_equal(a, b)
    sd = tight.state_dict()
    for e in (padded, unpadded):
        for key, value in e.state_dict().items():
            np.testing.assert_array_equal(value, sd[key], err_msg=key)


def test_decoder_and_first_cycle_sign():
    """delta = gain (S_up - S_down); the first cycle drives the population of sign(angle-target)."""
    net = NetworkSpec(preset="paper")
    eng = JointNetworks(net, 1, 2, [0])
    angle = np.array([[50.0, -50.0]])
    res = eng.step(angle, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1, bool))
    np.testing.assert_allclose(res.delta_deg, net.gain_deg_per_spike * (res.s_up - res.s_down))
    pc = eng.population_counts()[0]
    assert pc[0, 1] > 0 and pc[0, 0] == 0  # joint 0 is greater: 'greater' driven
    assert pc[1, 0] > 0 and pc[1, 1] == 0  # joint 1 is smaller
    np.testing.assert_array_equal(res.sign, [[1, -1]])


@pytest.mark.parametrize("bad", ["shape", "nan", "reward", "plastic"])
def test_bad_step_input_is_rejected(bad):
    """Wrong shapes, NaN, rewards outside [0, 1] and a wrong plastic shape raise DreachError."""
    eng = JointNetworks(NetworkSpec(preset="paper"), 2, 3, [0, 1])
    z = np.zeros((2, 3))
    args = [z, z, z, z, np.ones(2, bool)]
    if bad == "shape":
        args[0] = np.zeros((3, 2))
    elif bad == "nan":
        args[1] = np.full((2, 3), np.nan)
    elif bad == "reward":
        args[2] = z + 2.0
    else:
        args[4] = np.ones(3, bool)
    with pytest.raises(DreachError):
        eng.step(*args)


def test_constructor_rejects_bad_sizes():
    """Seeds count must equal n_batch; sizes >= 1."""
    with pytest.raises(DreachError, match="seeds"):
        JointNetworks(NetworkSpec(preset="paper"), 2, 1, [0])
    with pytest.raises(DreachError):
        JointNetworks(NetworkSpec(preset="paper"), 1, 0, [0])
