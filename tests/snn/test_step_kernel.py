"""The compiled cycle (kernels/step.py) against the engine's numpy formulation of its inputs.

``JointNetworks.input_steps``, ``source_lambdas`` and ``_combine_fine`` are the numpy versions
the NEST backend drives NEST with; the compiled step must feed the block kernel exactly these
(bit-equal arrays), whatever runs wait, learn per joint or start late.
"""

from __future__ import annotations

import numpy as np
import pytest

from dreach.exceptions import DreachError
from dreach.snn.checkpoint import NETWORK_ARRAYS
from dreach.snn.coding import output_magnitude
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

PRESETS = ("paper", "graded", "graded_precise")


def _inputs(rng, b, j):
    tgt = rng.uniform(-120.0, 120.0, (b, j))
    return tgt + rng.uniform(-40.0, 40.0, (b, j)), tgt


@pytest.mark.parametrize("preset", PRESETS)
def test_compiled_inputs_equal_the_numpy_formulation(preset):
    """Over cycles with runs waiting, learning per joint and rewards, the kicks and Poisson means
    the compiled step records equal input_steps / source_lambdas computed just before it, and the
    first cycle's latched sign and magnitude equal the numpy latch of its inputs."""
    rng = np.random.default_rng(3)
    b, j = 3, 4
    eng = JointNetworks(NetworkSpec(preset=preset), b, j, [5, 6, 7])
    for cycle in range(6):
        ang, tgt = _inputs(rng, b, j)
        r_up, r_dn = rng.uniform(0, 1, (b, j)), rng.uniform(0, 1, (b, j))
        active = np.array([True, cycle % 2 == 0, cycle >= 2])
        plastic = rng.uniform(size=(b, j)) < 0.5
        started = eng.run_started.copy()
        want_steps = eng.input_steps(ang, tgt)
        want_lam = eng.source_lambdas(r_up, r_dn, plastic.reshape(-1))
        eng.step(ang, tgt, r_up, r_dn, plastic, active, record_inputs=True)
        li = eng.last_inputs
        np.testing.assert_array_equal(li["in_steps"], want_steps)
        first = np.repeat(active & ~started, j)
        later = np.repeat(started, j)
        # runs already started: the means follow the state latched by earlier cycles
        np.testing.assert_array_equal(li["lam"][later], want_lam[later])
        if first.any():
            sign = np.where(want_steps[:, 0, 1] >= want_steps[:, 1, 1], 1, -1)
            mag = output_magnitude(want_steps)
            if eng.fine:
                fin = eng.input_steps(ang, tgt, fine=True)
                ref = JointNetworks(NetworkSpec(preset=preset), b, j, [5, 6, 7])
                ref.mag_latched[:] = mag
                ref.coarse_sign[:] = sign
                ref.fine_sign[:] = np.where(fin[:, 0, 1] >= fin[:, 1, 1], 1, -1)
                ref.fine_mag[:] = output_magnitude(fin)
                ref._combine_fine(np.ones(b * j, dtype=bool))
                sign = ref.sign_latched.copy()
                np.testing.assert_array_equal(eng.delta_deg[first], ref.delta_deg[first])
            np.testing.assert_array_equal(li["sign_latched"][first], sign[first])
            np.testing.assert_array_equal(li["mag_latched"][first], mag[first])
        if not eng.fine:  # every run's means, a first cycle's too, from the state it latched
            ref = JointNetworks(NetworkSpec(preset=preset), b, j, [5, 6, 7])
            ref.run_cycles[:] = eng.run_cycles - active
            ref.sign_latched[:] = li["sign_latched"]
            ref.mag_latched[:] = li["mag_latched"]
            np.testing.assert_array_equal(li["lam"], ref.source_lambdas(r_up, r_dn,
                                                                        plastic.reshape(-1)))


def test_a_bad_value_raises_and_changes_nothing():
    """NaN, a reward outside [0, 1] or learning without kept traces: DreachError, every state
    array and counter as before the call."""
    rng = np.random.default_rng(0)
    eng = JointNetworks(NetworkSpec(preset="graded_precise"), 2, 3, [1, 2])
    ang, tgt = _inputs(rng, 2, 3)
    z = np.zeros((2, 3))
    eng.step(ang, tgt, z, z, np.array([True, False]), keep_traces=np.array([True, False]))
    before = {k: getattr(eng, k).copy() for k in NETWORK_ARRAYS}
    before.update(cycles=eng.run_cycles.copy(), mag=eng.mag_latched.copy(),
                  delta=eng.delta_deg.copy(), kept=eng.traces_kept.copy())
    nan = ang.copy()
    nan[1, 2] = np.nan
    high = z.copy()
    high[0, 1] = 1.5
    for args, match in [((nan, tgt, z, z, True), "angle_deg contains NaN"),
                        ((ang, tgt, z, high, True), "reward_down must lie in"),
                        ((ang, tgt, z, z, np.array([False, True])), "run 1 joint 0 is plastic")]:
        with pytest.raises(DreachError, match=match):
            eng.step(*args[:4], np.broadcast_to(args[4], (2,)))
        after = {k: getattr(eng, k) for k in NETWORK_ARRAYS}
        after.update(cycles=eng.run_cycles, mag=eng.mag_latched, delta=eng.delta_deg,
                     kept=eng.traces_kept)
        for k, v in before.items():
            np.testing.assert_array_equal(after[k], v, err_msg=k)


def test_results_are_fresh_arrays():
    """Each cycle returns new arrays: a result kept by the caller is not overwritten later."""
    rng = np.random.default_rng(1)
    eng = JointNetworks(NetworkSpec(preset="graded"), 1, 2, [0])
    ang, tgt = _inputs(rng, 1, 2)
    z = np.zeros((1, 2))
    first = eng.step(ang, tgt, z, z, np.ones(1, dtype=bool))
    kept = [np.array(x, copy=True) for x in first]
    for _ in range(3):
        eng.step(ang + 30.0, tgt, z, z, np.ones(1, dtype=bool))
    for a, b in zip(first, kept, strict=True):
        np.testing.assert_array_equal(a, b)
