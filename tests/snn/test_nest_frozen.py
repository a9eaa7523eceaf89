"""Frozen cycles (plastic = False) on the NEST backend: weights exactly still, as on the engine."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.snn import nest_backend as nb
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

pytestmark = pytest.mark.nest

W_ATOL_PA = 1e-7  # engine and NEST weights (pA, 10-1000) agree to this while the spikes agree


def _plastic(c: int, n_batch: int) -> np.ndarray:
    """Runs learn and freeze in alternating blocks, run 1 out of phase with run 0."""
    return np.array([(c + 7 * b) % 24 < 12 for b in range(n_batch)])


def _side_by_side(net, n_batch, n_joints, seeds, target, plastic_of, n_cycles, rng_seed):
    """Step the engine and NEST together with the same rewards and plastic flags; every cycle
    assert equal population counts and weights within W_ATOL_PA, then yield (cycle, flags, engine
    result, NEST result, NEST weights after, NEST weights before)."""
    eng = JointNetworks(net, n_batch, n_joints, seeds)
    nst = nb.NestJointNetworks(net, n_batch, n_joints, seeds)
    rs = np.random.default_rng(rng_seed)
    shape = (n_batch, n_joints)
    ang_e, ang_n = np.zeros(shape), np.zeros(shape)
    w_prev = nst.weights()
    for c in range(n_cycles):
        pl = plastic_of(c)
        r_up = (rs.random(shape) < 0.5).astype(float)
        r_dn = (rs.random(shape) < 0.3).astype(float)
        a = eng.step(ang_e, target, r_up, r_dn, pl)
        b = nst.step(ang_n, target, r_up, r_dn, pl)
        np.testing.assert_array_equal(eng.population_counts(), nst.population_counts(),
                                      err_msg=f"cycle {c}")
        w = nst.weights()
        np.testing.assert_allclose(w, eng.weights(), rtol=0, atol=W_ATOL_PA, err_msg=f"cycle {c}")
        yield c, pl, a, b, w, w_prev
        w_prev = w
        ang_e, ang_n = ang_e + a.delta_deg, ang_n + b.delta_deg


@pytest.mark.parametrize("preset", ["dreach", "paper"])  # b = 0.1 and b = 0
def test_frozen_cycles_hold_nest_weights_bit_for_bit_and_match_the_engine(preset):
    """2 runs x 1 joint, 72 cycles: learn 12 / freeze 12, reward given in frozen cycles too."""
    net = NetworkSpec(preset=preset)
    frozen_cycles = moved_frozen = 0
    w = None
    for _c, pl, a, b, w, w_prev in _side_by_side(net, 2, 1, [3, 8], np.array([[25.0], [-30.0]]),
                                                 lambda c: _plastic(c, 2), 72, 5):
        np.testing.assert_array_equal(a.sign, b.sign)
        for run in np.flatnonzero(~pl):
            frozen_cycles += 1
            moved_frozen += int(not np.array_equal(w[run], w_prev[run]))
    assert frozen_cycles == 72 and moved_frozen == 0
    # learning did move the weights in the plastic blocks
    assert np.abs(w - nb.NestJointNetworks(net, 2, 1, [3, 8]).weights()).max() > 1.0


def test_frozen_per_joint_matches_the_engine():
    """1 run x 2 joints, 48 cycles, each joint learning and freezing on its own (the flags of
    ``loop.rest_after_hold_steps``): the frozen joint's NEST weights stay exactly still, and
    every weight agrees with the engine's."""
    net = NetworkSpec(preset="dreach")
    frozen_joint_cycles = 0
    w = None
    for c, pl, _a, _b, w, w_prev in _side_by_side(
            net, 1, 2, [6], np.array([[35.0, -20.0]]),
            lambda c: np.array([[c % 16 < 8, (c + 5) % 16 < 8]]), 48, 9):
        for joint in np.flatnonzero(~pl[0]):
            frozen_joint_cycles += 1
            np.testing.assert_array_equal(w[0, joint], w_prev[0, joint], err_msg=f"cycle {c}")
    assert frozen_joint_cycles == 48
    assert np.abs(w - nb.NestJointNetworks(net, 1, 2, [6]).weights()).max() > 1.0


def test_carried_dopamine_trace_is_nest_own_n():
    """nest_dopamine_trace, fed the reward arrivals, gives the synapses' n bit for bit, also after
    a frozen block (where the backend writes it back into the synapses)."""

    class Shadowed(nb.NestJointNetworks):
        def _dopamine(self, gg, ii, times):
            a = self.aux
            S, d = a.n_steps, a.d_steps
            arr = np.zeros((self.G, 2, S + d + 1))
            arr[:, :, : d + 1] += self.pending_dopa
            rw0 = a.n_pre + a.n_post
            m = (ii >= rw0) & (ii < rw0 + 2 * a.n_r)
            stamp = np.rint((times[m] - self.cycle * self.net.step_ms) / a.h).astype(np.int64)
            np.add.at(arr, (gg[m], (ii[m] - rw0) // a.n_r, stamp + d - 1), 1.0)
            self.shadow = nb.nest_dopamine_trace(
                self.shadow, arr[:, :, :S], self.cycle * S, self.trig_steps,
                self.net.synapse.tau_n_ms, self.tics_per_step, self.ms_per_tic)
            return super()._dopamine(gg, ii, times)

    nst = Shadowed(NetworkSpec(preset="dreach"), 1, 2, [3])
    nst.shadow = np.zeros((2, 2))
    rs = np.random.default_rng(0)
    z = np.zeros((1, 2))
    angle = z.copy()
    checked = 0
    for c in range(40):
        r = (rs.random((1, 2)) < 0.5).astype(float)
        res = nst.step(angle, z + 20.0, r, 1.0 - r, np.array([not 12 <= c < 24]))
        angle = angle + res.delta_deg
        if not nst.frozen.any():
            n_nest = np.array([[float(nst.syn_vt[g][v][0].get("n")) for v in range(2)]
                               for g in range(2)])
            np.testing.assert_array_equal(n_nest, nst.shadow, err_msg=f"cycle {c}")
            checked += 1
    assert checked == 28 and nst.shadow.max() > 0.1
