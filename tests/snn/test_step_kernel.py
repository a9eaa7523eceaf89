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
    the compiled step records equal input_steps / source_lambdas computed just before it; a
    first cycle's latched sign and magnitude (and |delta| with a fine block) equal the numpy
    latch of its inputs, and its means source_lambdas of that latched state."""
    rng = np.random.default_rng(3)
    b, j = 3, 4
    eng = JointNetworks(NetworkSpec(preset=preset), b, j, [5, 6, 7])
    for cycle in range(6):
        ang, tgt = _inputs(rng, b, j)
        r_up, r_dn = rng.uniform(0, 1, (b, j)), rng.uniform(0, 1, (b, j))
        active = np.array([True, cycle % 2 == 0, cycle >= 2])
        plastic = rng.uniform(size=(b, j)) < 0.5
        started = eng.run_started.copy()
        before = {"run_cycles": eng.run_cycles.copy(), "sign_latched": eng.sign_latched.copy(),
                  "mag_latched": eng.mag_latched.copy()}
        if eng.fine:
            before["delta_deg"] = eng.delta_deg.copy()
        want_steps = eng.input_steps(ang, tgt)
        want_lam = eng.source_lambdas(r_up, r_dn, plastic.reshape(-1))
        eng.step(ang, tgt, r_up, r_dn, plastic, active, record_inputs=True)
        li = eng.last_inputs
        np.testing.assert_array_equal(li["in_steps"], want_steps)
        first = np.repeat(active & ~started, j)
        later = np.repeat(started, j)
        # runs already started: the means follow the state latched by earlier cycles
        np.testing.assert_array_equal(li["lam"][later], want_lam[later])
        # every run's means, a first cycle's too: the state before the step, a first cycle's
        # networks latched in numpy from this cycle's inputs (and with a fine block combined)
        ref = JointNetworks(NetworkSpec(preset=preset), b, j, [5, 6, 7])
        for name, value in before.items():
            getattr(ref, name)[:] = value
        sign = np.where(want_steps[:, 0, 1] >= want_steps[:, 1, 1], 1, -1)
        mag = output_magnitude(want_steps)
        ref.sign_latched[first] = sign[first]
        ref.mag_latched[first] = mag[first]
        if eng.fine:
            fin = eng.input_steps(ang, tgt, fine=True)
            ref.coarse_sign[:] = sign
            ref.fine_sign[:] = np.where(fin[:, 0, 1] >= fin[:, 1, 1], 1, -1)
            ref.fine_mag[:] = output_magnitude(fin)
            ref._combine_fine(first)
            np.testing.assert_array_equal(eng.delta_deg[first], ref.delta_deg[first])
        np.testing.assert_array_equal(li["sign_latched"][first], ref.sign_latched[first])
        np.testing.assert_array_equal(li["mag_latched"][first], mag[first])
        np.testing.assert_array_equal(li["lam"], ref.source_lambdas(r_up, r_dn,
                                                                    plastic.reshape(-1)))
        if first.any() and eng.net.graded_state is not None:  # the means follow |delta| here
            assert np.unique(li["lam"][first & (ref.latched_delta_deg() > 0), :2]).size > 2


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


def _outcome(call):
    """'ok', or the type and message of what ``call`` raised."""
    try:
        call()
    except (DreachError, ValueError, TypeError) as e:
        return f"{type(e).__name__}: {e}"
    return "ok"


def _check_cases(rng, b, j):
    """Named inputs (angle, target, reward_up, reward_down, plastic) both checks must judge."""
    ang, tgt = _inputs(rng, b, j)
    z, pl = np.zeros((b, j)), np.ones(b, dtype=bool)

    def with_(**kw):
        args = {"angle_deg": ang, "target_deg": tgt, "reward_up": z, "reward_down": z,
                "plastic": pl}
        return {**args, **kw}

    def poke(a, cell, v):
        a = np.array(a, dtype=float)
        a[cell] = v
        return a

    names = ("angle_deg", "target_deg", "reward_up", "reward_down")
    cases = {"valid": with_(),
             "angles far outside the coded range": with_(angle_deg=np.full((b, j), 1e300),
                                                         target_deg=np.full((b, j), -720.0)),
             "rewards 0 and 1 exactly": with_(reward_up=np.ones((b, j)), reward_down=z),
             "nested lists, ints": with_(angle_deg=np.rint(ang).astype(int).tolist()),
             "plastic per joint": with_(plastic=rng.uniform(size=(b, j)) < 0.5),
             "plastic as 0/1 ints": with_(plastic=np.arange(b) % 2),
             "a string": with_(target_deg=np.full((b, j), "x")),
             "plastic (j,)": with_(plastic=np.ones(j, dtype=bool)),
             "plastic (b, j, 1)": with_(plastic=np.ones((b, j, 1), dtype=bool)),
             "plastic scalar": with_(plastic=True),
             "some runs active": with_(active=np.arange(b) % 2 == 0),
             "traces kept": with_(keep_traces=np.ones(b, dtype=bool)),
             "active (b, j)": with_(active=np.ones((b, j), dtype=bool)),
             "active scalar": with_(active=True),
             "keep_traces (j,)": with_(keep_traces=np.ones(j, dtype=bool)),
             "NaN angle, active of a wrong shape": with_(angle_deg=poke(ang, (0, 0), np.nan),
                                                         active=np.ones(j, dtype=bool)),
             "plastic and active of wrong shapes": with_(plastic=np.ones(j, dtype=bool),
                                                         active=np.ones(j, dtype=bool))}
    for name in names:
        for v in (np.nan, np.inf, -np.inf):
            cases[f"{name} {v} at (1, 2)"] = with_(**{name: poke(with_()[name], (1, 2), v)})
        for shape in ((b,), (j, b), (), (b, j, 1)):
            cases[f"{name} shape {shape}"] = with_(**{name: np.zeros(shape)})
    for name in names[2:]:
        for v in (-1e-12, 1.0 + 1e-12, -5.0):
            cases[f"{name} {v}"] = with_(**{name: poke(z, (0, 1), v)})
    # several bad inputs at once: both must name the same one
    cases["NaN in angle (1, 2) and target (0, 0)"] = with_(
        angle_deg=poke(ang, (1, 2), np.nan), target_deg=poke(tgt, (0, 0), np.nan))
    cases["reward_up 2 at (0, 0), reward_down NaN at (1, 1)"] = with_(
        reward_up=poke(z, (0, 0), 2.0), reward_down=poke(z, (1, 1), np.nan))
    cases["NaN angle, target of a wrong shape"] = with_(angle_deg=poke(ang, (0, 0), np.nan),
                                                        target_deg=np.zeros(j))
    cases["NaN angle, plastic of a wrong shape"] = with_(angle_deg=poke(ang, (0, 0), np.nan),
                                                         plastic=np.ones(j, dtype=bool))
    cases["two wrong shapes"] = with_(reward_down=np.zeros(b), reward_up=np.zeros(j))
    # random cells poisoned with bad and edge values
    pool = (np.nan, np.inf, -np.inf, -0.5, 1.5, 0.0, 1.0, -0.0)
    for k in range(60):
        args = with_()
        for name in names:
            a = np.array(args[name], dtype=float)
            hit = rng.uniform(size=(b, j)) < 0.15
            a[hit] = rng.choice(pool, size=int(hit.sum()))
            args[name] = a
        cases[f"random {k}"] = args
    return cases


@pytest.mark.parametrize("preset", ("paper", "graded_precise"))
def test_numpy_and_compiled_checks_agree(preset):
    """The NEST backend's numpy checks (``_check_inputs``) and the compiled step's (its shape
    checks, then ``kernels.step.check_inputs``) accept and refuse the same inputs (the values,
    the shapes, ``active`` and ``keep_traces``) with the same message, several bad inputs at once
    included (both name the same one)."""
    rng = np.random.default_rng(11)
    b, j = 2, 3
    spec = NetworkSpec(preset=preset)
    numpy_side = JointNetworks(spec, b, j, [1, 2])
    compiled = JointNetworks(spec, b, j, [1, 2])
    cases = _check_cases(rng, b, j)
    judged = {}
    for name, args in cases.items():
        want = _outcome(lambda a=args: numpy_side._check_inputs(**a))
        got = _outcome(lambda a=args: compiled.step(**a))
        assert got == want, name
        judged[name] = want
    # the cases cover both verdicts of every check (a check that never fires would agree too)
    verdicts = " | ".join(judged.values())
    for part in ("contains NaN or inf", "must lie in [0, 1]", "must have shape",
                 "plastic must have shape", "active must have shape", "keep_traces must have shape",
                 "could not convert"):
        assert part in verdicts, part
    assert sum(v == "ok" for v in judged.values()) >= 10
    assert judged["NaN in angle (1, 2) and target (0, 0)"].endswith(
        "target_deg contains NaN or inf")
    assert judged["angle_deg shape ()"].endswith("got ()")
    assert "active must have shape" in judged["NaN angle, active of a wrong shape"]
    # what the numpy side hands the NEST backend: plastic per network, off where a run waits
    args = cases["some runs active"]
    pl = numpy_side._check_inputs(**{**args, "plastic": np.ones((b, j), dtype=bool)})[4]
    np.testing.assert_array_equal(pl, np.repeat(args["active"], j))
