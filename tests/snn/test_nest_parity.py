"""The numba engine against the NEST backend: same networks and trains, same spikes and weights."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it; CI runs these tests)")

from dreach.loop.build import save_weights
from dreach.snn.nest_backend import NestJointNetworks  # noqa: E402
from dreach.snn.network import JointNetworks  # noqa: E402
from dreach.spec import NetworkSpec  # noqa: E402

pytestmark = pytest.mark.nest

# Share of population-cycles whose spike counts must agree exactly. Weights and potentials agree
# to ~1e-13 relative, so a count can differ only if some V lands within that of V_th (a
# floating-point tie); none was seen in practice, but such a tie would make the runs diverge.
MIN_AGREE = 0.99
# Weights (pA, in [10, 1000]) agree to this absolute tolerance while the spikes agree.
W_ATOL_PA = 1e-7


def _run_pair(n_batch, n_joints, seeds, n_cycles, rng_seed, net=None):
    net = net or NetworkSpec(preset="paper")
    eng = JointNetworks(net, n_batch, n_joints, seeds)
    nst = NestJointNetworks(net, n_batch, n_joints, seeds)
    rs = np.random.default_rng(rng_seed)
    shape = (n_batch, n_joints)
    angle_e = np.zeros(shape)
    angle_n = np.zeros(shape)
    target = rs.uniform(-60, 60, shape)
    plastic = np.ones(n_batch, dtype=bool)
    agree = total = 0
    w_err = []
    for c in range(n_cycles):
        if c % 25 == 0:
            target = rs.uniform(-60, 60, shape)
        r_up = (rs.random(shape) < 0.4).astype(float)
        r_dn = (rs.random(shape) < 0.3).astype(float) * 0.5
        a = eng.step(angle_e, target, r_up, r_dn, plastic)
        b = nst.step(angle_n, target, r_up, r_dn, plastic)
        pa, pb = eng.population_counts(), nst.population_counts()
        agree += int(np.sum(pa == pb))
        total += pa.size
        np.testing.assert_array_equal(a.sign, b.sign)
        if c % 25 == 24:
            w_err.append(float(np.abs(eng.weights() - nst.weights()).max()))
        angle_e = angle_e + a.delta_deg
        angle_n = angle_n + b.delta_deg
    return agree / total, w_err, eng.weights()


def test_one_joint_100_cycles_spikes_and_weights_match_nest():
    """100 cycles, plasticity on, reward on random cycles: counts and weights equal NEST's."""
    share, w_err, w = _run_pair(1, 1, [11], 100, 0)
    assert share >= MIN_AGREE
    assert max(w_err) <= W_ATOL_PA, w_err
    # the run did learn something (weights left their initial 10-40 pA range)
    assert w.max() > 100.0


def test_two_joints_two_runs_match_nest():
    """A batch of 2 runs x 2 joints (4 networks, 8 volume transmitters) for 30 cycles."""
    share, w_err, _ = _run_pair(2, 2, [4, 9], 30, 1)
    assert share >= MIN_AGREE
    assert max(w_err) <= W_ATOL_PA, w_err


def test_baseline_b_nonzero_matches_nest():
    """b > 0 (weights also move where n < b; flushed at every dopamine spike and 1 ms trigger)."""
    net = NetworkSpec.model_validate({"synapse": {"b": 0.05}})
    share, w_err, _ = _run_pair(1, 1, [2], 30, 2, net)
    assert share >= MIN_AGREE
    assert max(w_err) <= W_ATOL_PA, w_err


def test_nest_takes_the_engine_checkpoint_weights(tmp_path):
    """An engine checkpoint's weights load into the NEST backend (and come back out equal)."""
    net = NetworkSpec(preset="paper")
    eng = JointNetworks(net, 1, 2, [5])
    z = np.zeros((1, 2))
    for _ in range(5):
        eng.step(z, z + 30.0, z + 1.0, z, np.ones(1, bool))
    nst = NestJointNetworks(net, 1, 2, [5])
    nst.load_state_dict(eng.state_dict())
    np.testing.assert_array_equal(nst.weights(), eng.weights())
    path = tmp_path / "nest.npz"
    save_weights(nst, path)
    assert dict(np.load(path))["w"].shape == eng.w.shape


def test_nest_two_threads_gives_the_same_counts_as_numba():
    """NEST with 2 threads delivers its spike-recorder events per thread, not in time order; a
    frozen block in the middle (cycles 4-8) keeps its weights exactly on 2 threads too."""
    nest_net = NestJointNetworks(NetworkSpec(preset="paper"), 1, 2, [5], threads=2)
    numba_net = JointNetworks(NetworkSpec(preset="paper"), 1, 2, [5])
    angle, target = np.zeros((1, 2)), np.array([[40.0, -30.0]])
    zero = np.zeros((1, 2))
    for cycle in range(12):
        plastic = np.array([not 4 <= cycle < 9])
        w_before = nest_net.weights()
        reward = zero + (cycle % 2)
        a = nest_net.step(angle, target, reward, zero, plastic)
        b = numba_net.step(angle, target, reward, zero, plastic)
        assert np.array_equal(a.s_up, b.s_up) and np.array_equal(a.s_down, b.s_down), cycle
        assert np.array_equal(a.sign, b.sign)
        if not plastic[0]:
            assert np.array_equal(nest_net.weights(), w_before), cycle
    np.testing.assert_allclose(nest_net.weights(), numba_net.weights(), rtol=0, atol=1e-7)


def test_nest_refuses_the_inputs_the_engine_refuses_with_its_message():
    """Bad shapes of ``plastic``, ``active`` and ``keep_traces`` and bad values: the NEST backend's
    step raises the engine's one-line DreachError (no numpy broadcast error), and learns nothing
    of a run that waits (as the engine, stepped with the same ``active``)."""
    from dreach.exceptions import DreachError

    net = NetworkSpec(preset="paper")
    eng = JointNetworks(net, 2, 2, [3, 4])
    nst = NestJointNetworks(net, 2, 2, [3, 4])
    z, tgt = np.zeros((2, 2)), np.full((2, 2), 30.0)
    nan = tgt.copy()
    nan[1, 0] = np.nan
    bad = [dict(plastic=np.ones(3, dtype=bool)), dict(active=np.ones(3, dtype=bool)),
           dict(active=np.ones((2, 2), dtype=bool)), dict(keep_traces=np.ones(1, dtype=bool)),
           dict(target_deg=nan), dict(target_deg=nan, active=np.ones(5, dtype=bool))]
    for over in bad:
        args = {"angle_deg": z, "target_deg": tgt, "reward_up": z, "reward_down": z,
                "plastic": np.ones(2, dtype=bool), **over}
        with pytest.raises(DreachError) as want:
            eng.step(**args)
        with pytest.raises(DreachError) as got:
            nst.step(**args)
        assert str(got.value) == str(want.value), over
    w0 = nst.weights()
    for _ in range(3):
        nst.step(z, tgt, z + 1.0, z, np.ones(2, dtype=bool), active=np.array([True, False]))
    w = nst.weights()
    assert not np.array_equal(w[0], w0[0]) and np.array_equal(w[1], w0[1])
