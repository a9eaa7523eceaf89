"""The graded state drive (``network.graded_state``, preset ``graded``): the magnitude of the
subtract block's output sets the state drive's rate; both backends agree."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dreach.exceptions import WeightsError
from dreach.loop.build import save_weights
from dreach.snn import kernels as K
from dreach.snn.checkpoint import spec_fingerprint
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

GRADED = NetworkSpec(preset="graded")
FINE = NetworkSpec(preset="graded_fine")
PRECISE = NetworkSpec(preset="graded_precise")


def test_presets_paper_and_dreach_keep_the_fixed_drive():
    for preset in ("paper", "dreach"):
        net = NetworkSpec(preset=preset)
        assert net.graded_state is None
        # (the fingerprint of checkpoints written before the field existed)
        assert "graded_state" not in json.loads(spec_fingerprint(net))
    gs = GRADED.graded_state
    assert (gs.full_deg, gs.min_rate_hz, gs.exploration) == (30.0, 950.0, True)
    assert GRADED.gain_deg_per_spike == 0.0075
    assert GRADED.synapse.b == NetworkSpec(preset="dreach").synapse.b
    assert "graded_state" in json.loads(spec_fingerprint(GRADED))
    # graded_fine: the same on a 0.05 ms grid (0.36 deg per step of the code), a lower floor
    assert FINE.resolution_ms == 0.05 and FINE.graded_state.min_rate_hz == 850.0
    assert FINE.subtract.t_neu_ms == 0.05  # one grid step
    assert FINE.model_copy(update={"resolution_ms": 0.1, "graded_state": gs, "preset": "graded",
                                   "subtract": GRADED.subtract}) == GRADED


@pytest.mark.parametrize("net", [GRADED, FINE], ids=["graded", "graded_fine"])
def test_latched_magnitude_is_the_blocks_output_interval(net):
    """Every cycle: the interval between the answering output neuron's two spikes, minus T_min,
    is the magnitude latched for the next cycle, and the next cycle's drive follows it."""
    floor = net.graded_state.min_rate_hz
    eng = JointNetworks(net, 1, 3, [5])
    rs = np.random.default_rng(3)
    h = net.resolution_ms
    t_min = int(round(net.subtract.t_min_ms / h))
    angle = np.zeros((1, 3))
    target = np.array([[-40.0, 0.3, 12.0]])
    for c in range(12):
        if c == 6:
            target = rs.uniform(-20, 20, (1, 3))
        learning = c % 2 == 0  # (the babbling's factor is at least learning_floor while learning)
        res = eng.step(angle, target, np.zeros((1, 3)), np.zeros((1, 3)), np.array([learning]),
                       record_inputs=True)
        spikes = eng.last_inputs["spikes"]
        for g in range(3):
            k = K.OUT_PLUS if res.sign[0, g] > 0 else K.OUT_MINUS
            t = np.flatnonzero(spikes[g, eng.n_iaf + k])
            assert t.size == 2
            assert eng.mag_latched[g] == t[1] - t[0] - t_min
            # the block's magnitude is |angle - target| to the encoder's grid
            assert eng.mag_latched[g] * eng.deg_per_step == pytest.approx(
                abs(angle[0, g] - target[0, g]), abs=eng.deg_per_step)
        # the drive of this cycle followed the magnitude latched by the one before
        lam = eng.last_inputs["lam"]
        frac = np.minimum(1.0, eng.last_inputs["mag_latched"] * eng.deg_per_step / 30.0)
        rate = np.where(eng.last_inputs["mag_latched"] > 0, floor + (2000.0 - floor) * frac, 0.0)
        driven = np.where(eng.last_inputs["sign_latched"] < 0, 0, 1)
        np.testing.assert_allclose(lam[np.arange(3), driven], rate * h / 1000.0)
        np.testing.assert_array_equal(lam[np.arange(3), 1 - driven], 0.0)
        babble = np.maximum(frac, net.graded_state.learning_floor) if learning else frac
        assert np.all(lam[:, 2:4] <= babble[:, None] * 2000.0 * h / 1000.0 + 1e-15)
        angle = angle + res.delta_deg


@pytest.mark.parametrize("net", [GRADED, FINE], ids=["graded", "graded_fine"])
def test_the_block_answers_every_difference_of_its_grid(net):
    """Angle and target 0, 1, 2, ... steps of the interval code apart: the block always answers
    (a sign) and its magnitude is that many steps (with T_neu above the grid step, differences
    below T_neu would get no answer and leave a stale magnitude latched)."""
    eng = JointNetworks(net, 1, 9, [0])
    step = eng.deg_per_step
    target = np.arange(-4, 5)[None, :] * step + 0.01 * step
    zeros = np.zeros((1, 9))
    for _ in range(2):
        res = eng.step(zeros, target, zeros, zeros, np.ones(1, dtype=bool))
    assert np.all(res.sign != 0)
    np.testing.assert_array_equal(eng.mag_latched, np.abs(np.arange(-4, 5)))


def test_state_rates_zero_at_the_target_full_far_away():
    eng = JointNetworks(GRADED, 1, 4, [0])
    eng.mag_latched[:] = [0, 1, 20, 1000]  # steps of 0.72 deg
    np.testing.assert_allclose(eng.state_rates_hz(),
                               [0.0, 950.0 + 1050.0 * 0.72 / 30.0, 950.0 + 1050.0 * 14.4 / 30.0,
                                2000.0])
    lam = eng.source_lambdas(np.zeros((1, 4)), np.zeros((1, 4)))
    np.testing.assert_array_equal(lam[0, 2:4], 0.0)  # no babbling at the target either
    fixed = JointNetworks(NetworkSpec(preset="dreach"), 1, 4, [0])
    fixed.mag_latched[:] = [0, 1, 20, 1000]
    np.testing.assert_array_equal(fixed.state_rates_hz(), 2000.0)


def test_learning_floor_babbles_at_the_target_only_while_learning():
    """graded_state.learning_floor: a plastic network's exploration factor is at least the floor
    (at |delta| = 0 too); a frozen one's follows |delta| alone (none at the target)."""
    net = NetworkSpec.model_validate({"preset": "graded", "graded_state": {"learning_floor": 0.2}})
    assert NetworkSpec(preset="graded").graded_state.learning_floor == 1.0
    assert NetworkSpec(preset="graded_fine").graded_state.learning_floor == 1.0
    eng = JointNetworks(net, 1, 3, [0])
    eng.mag_latched[:] = [0, 0, 1000]
    zeros = np.zeros((1, 3))
    lam = eng.source_lambdas(zeros, zeros, np.array([True, False, True]))
    cap = 2000.0 * net.resolution_ms / 1000.0  # the exploration's top rate, per step
    assert np.all(lam[0, 2:4] <= 0.2 * cap + 1e-15) and lam[0, 2:4].max() > 0.0
    np.testing.assert_array_equal(lam[1, 2:4], 0.0)
    np.testing.assert_array_equal(lam[:, :2][:2], 0.0)  # no state drive at the target either way
    np.testing.assert_array_equal(eng.source_lambdas(zeros, zeros)[0, 2:4], 0.0)
    # the presets' floor 1: a learning network babbles as dreach's does, at its target too
    pre, fixed = JointNetworks(GRADED, 1, 3, [0]), JointNetworks(NetworkSpec(preset="dreach"), 1, 3, [0])
    pre.mag_latched[:] = [0, 3, 1000]
    learning = np.ones(3, dtype=bool)
    np.testing.assert_array_equal(pre.source_lambdas(zeros, zeros, learning)[:, 2:4],
                                  fixed.source_lambdas(zeros, zeros, learning)[:, 2:4])
    assert pre.source_lambdas(zeros, zeros, ~learning)[0, 2:4].max() == 0.0


def test_checkpoint_keeps_the_latched_magnitude(tmp_path):
    eng = JointNetworks(GRADED, 2, 2, [1, 2])
    ang, tgt = np.zeros((2, 2)), np.array([[10.0, -3.0], [0.0, 50.0]])
    for _ in range(3):
        res = eng.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
        ang = ang + res.delta_deg
    save_weights(eng, tmp_path / "c.npz")
    back = JointNetworks.load(tmp_path / "c.npz", GRADED)
    np.testing.assert_array_equal(back.mag_latched, eng.mag_latched)
    a = eng.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
    b = back.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
    np.testing.assert_array_equal(a.s_up, b.s_up)
    np.testing.assert_array_equal(a.s_down, b.s_down)


FLOOR = NetworkSpec.model_validate({"preset": "graded", "graded_state": {"learning_floor": 0.2}})


@pytest.mark.nest
@pytest.mark.parametrize("net", [GRADED, FINE, FLOOR, PRECISE],
                         ids=["graded", "graded_fine", "learning_floor", "graded_precise"])
def test_graded_drive_matches_nest(net):
    """The graded presets on NEST (magnitude decoded from NEST's output spikes) and on the engine:
    the same latched magnitudes, spike counts and weights, cycle by cycle."""
    pytest.importorskip("nest", reason="NEST is not installed")
    from dreach.snn.nest_backend import NestJointNetworks

    eng = JointNetworks(net, 2, 2, [4, 9])
    nst = NestJointNetworks(net, 2, 2, [4, 9])
    rs = np.random.default_rng(1)
    ang_e, ang_n = np.zeros((2, 2)), np.zeros((2, 2))
    target = rs.uniform(-30, 30, (2, 2))
    agree = total = near = 0
    for c in range(40):
        if c % 20 == 0:
            target = rs.uniform(-30, 30, (2, 2))
        r_up = (rs.random((2, 2)) < 0.4).astype(float)
        r_dn = (rs.random((2, 2)) < 0.3).astype(float) * 0.5
        a = eng.step(ang_e, target, r_up, r_dn, np.ones(2, dtype=bool))
        b = nst.step(ang_n, target, r_up, r_dn, np.ones(2, dtype=bool))
        np.testing.assert_array_equal(eng.mag_latched, nst.mag_latched)
        np.testing.assert_array_equal(a.sign, b.sign)
        if eng.fine:  # the fine block decoded from NEST's spikes (the drive is set from these)
            np.testing.assert_array_equal(eng.fine_mag, nst.fine_mag)
            np.testing.assert_array_equal(eng.fine_sign, nst.fine_sign)
            np.testing.assert_array_equal(eng.coarse_sign, nst.sign_latched)
            near += int(np.sum(eng.latched_delta_deg() <= 45.0))
        pa, pb = eng.population_counts(), nst.population_counts()
        agree += int(np.sum(pa == pb))
        total += pa.size
        ang_e, ang_n = ang_e + a.delta_deg, ang_n + b.delta_deg
    assert agree / total >= 0.99
    assert np.abs(eng.weights() - nst.weights()).max() <= 1e-7
    assert nst.mag_latched.max() > 0 and np.abs(ang_e).max() > 1.0  # it did move
    assert near > 0 or not eng.fine  # (the fine block set the drive)


@pytest.mark.nest
@pytest.mark.parametrize("preset", ["graded", "graded_fine", "graded_precise"])
def test_graded_four_phases_give_the_same_rows_on_nest(tmp_path, preset):
    """experiments/four_phase_short.yaml with the graded presets on both backends: the same rows."""
    pytest.importorskip("nest", reason="NEST is not installed")
    from dreach.runs import experiment
    from dreach.spec import ExperimentSpec, load_spec

    from .test_nest_experiment import ROOT, _on, assert_same_rows

    base = load_spec(ROOT / "experiments/four_phase_short.yaml").model_dump()
    base["network"] = {"preset": preset}
    spec = ExperimentSpec.model_validate(base)
    rows = {}
    for backend in ("numba", "nest"):
        d = tmp_path / backend
        rows[backend] = experiment.run(_on(spec, backend, d), d, show_progress=False).targets
    assert_same_rows(rows["numba"], rows["nest"])
    assert rows["numba"]["reached"].sum() >= 4



def test_graded_precise_is_graded_with_a_fine_block():
    assert PRECISE.subtract.fine_range_deg == 180.0 and PRECISE.graded_state.min_rate_hz == 850.0
    assert PRECISE.resolution_ms == GRADED.resolution_ms  # graded's grid
    assert PRECISE.model_copy(update={
        "preset": "graded", "subtract": GRADED.subtract,
        "graded_state": GRADED.graded_state}) == GRADED
    with pytest.raises(ValueError, match="fine_range_deg"):
        NetworkSpec.model_validate({"preset": "graded", "subtract": {"fine_range_deg": 720.0}})


def test_combine_fine_unwraps_and_follows_the_fine_block_near_the_target():
    from dreach.snn.coding import combine_fine

    coarse = np.array([0.0, 0.72, 44.6, 45.4, 0.0, 100.0])
    csign = np.array([1, -1, 1, 1, 1, -1])
    raw = np.array([0.18, 0.54, 44.64, 45.36, 179.82, 3.0])  # fine readings, range 180
    fsign = np.array([-1, -1, 1, 1, 1, 1])
    d, s = combine_fine(coarse, csign, raw, fsign, 180.0)
    np.testing.assert_allclose(d, [0.18, 0.54, 44.64, 45.4, 0.18, 100.0])
    np.testing.assert_array_equal(s, [-1, -1, 1, 1, -1, -1])  # (wrapped: the sign flips)


def test_fine_block_is_the_kernels_block():
    """The fine block (stepped after the main kernel) is the same block as the kernel's phase 4:
    given the kernel's inputs it gives the kernel's output spikes and sign, cycle by cycle."""
    eng = JointNetworks(PRECISE, 1, 4, [2])
    G = 4
    sv, sring = np.zeros((G, 4, K.N_STICK)), np.zeros((G, eng.r_stick, 4, K.N_STICK))
    scount = np.zeros((G, eng.r_stick), dtype=np.int64)
    rs = np.random.default_rng(0)
    angle = np.zeros((1, 4))
    for c in range(8):
        target = rs.uniform(-300, 300, (1, 4))
        res = eng.step(angle, target, np.zeros((1, 4)), np.zeros((1, 4)), np.ones(1, dtype=bool),
                       record_inputs=True)
        sign, nspk = np.zeros(G, dtype=np.int64), np.zeros((G, K.N_STICK), dtype=np.int64)
        K.stick_block_cycle(sv, sring, scount, eng.last_inputs["in_steps"], eng.stick_prm,
                            eng.stick_conn, eng.stick_w, np.ones(G, dtype=bool),
                            np.full(G, c * eng.n_steps), eng.n_steps, sign, nspk)
        np.testing.assert_array_equal(sign, res.sign[0])
        np.testing.assert_array_equal(nspk, eng.last_counts[:, eng.n_iaf:])
        angle = angle + res.delta_deg


def test_the_drive_follows_the_fine_block_near_the_target():
    """Targets 0.05-40 deg either side of the angle, across the fine block's wraps (its code
    restarts at every multiple of 180 deg from angle_min): the latched |delta| is the true
    difference to the fine grid (0.18 deg), the sign that of angle - target beyond one step; far
    away it is the coarse block's."""
    eng = JointNetworks(PRECISE, 1, 10, [0])
    angle = np.array([[0.0, 0.0, 179.9, -180.1, 10.0, 90.0, -0.05, 0.1, 0.0, 0.0]])
    target = np.array([[0.3, -0.3, 180.2, -179.8, 50.0, 89.9, 0.05, -0.1, 100.0, -300.0]])
    zeros = np.zeros((1, 10))
    for _ in range(2):  # latched from the first cycle's angles, then by the blocks' outputs
        eng.step(angle, target, zeros, zeros, np.zeros(1, dtype=bool))
        true = np.abs(angle - target)[0]
        d = eng.latched_delta_deg()
        near = true < 45.0
        np.testing.assert_allclose(d[near], true[near], atol=eng.deg_per_step_fine)
        np.testing.assert_allclose(d[~near], true[~near], atol=eng.deg_per_step)
        big = true > eng.deg_per_step_fine
        np.testing.assert_array_equal(eng.sign_latched[big], np.sign(angle - target)[0][big])
    assert eng.deg_per_step_fine == pytest.approx(0.18)


def test_checkpoint_keeps_the_fine_block(tmp_path):
    eng = JointNetworks(PRECISE, 2, 2, [1, 2])
    ang, tgt = np.zeros((2, 2)), np.array([[10.0, -3.0], [0.4, 50.0]])
    for _ in range(3):
        res = eng.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
        ang = ang + res.delta_deg
    save_weights(eng, tmp_path / "c.npz")
    back = JointNetworks.load(tmp_path / "c.npz", PRECISE)
    np.testing.assert_array_equal(back.delta_deg, eng.delta_deg)
    np.testing.assert_array_equal(back.fine_sv, eng.fine_sv)
    for _ in range(3):
        a = eng.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
        b = back.step(ang, tgt, np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2, dtype=bool))
        np.testing.assert_array_equal(a.s_up, b.s_up)
        np.testing.assert_array_equal(a.s_down, b.s_down)
        ang = ang + a.delta_deg
    d = dict(np.load(tmp_path / "c.npz"))
    del d["fine/fine_sv"]
    with pytest.raises(WeightsError, match="fine/fine_sv"):
        JointNetworks(PRECISE, 2, 2, [1, 2]).load_state_dict(d)


def test_fine_encoding_in_one_call_is_the_formula():
    """The engine's compiled fine encoding gives encode_fine_steps' steps, bit for bit, on angles
    across the whole range and at the wraps."""
    from dreach.snn.coding import encode_fine_steps

    rs = np.random.default_rng(7)
    ang = np.concatenate([rs.uniform(-360, 360, 500), np.array([-360.0, -180.0, 0.0, 180.0, 360.0]),
                          np.array([-180.0, 0.0, 180.0]) + 1e-12, np.array([-0.0, 179.9999999])])
    tgt = rs.uniform(-360, 360, ang.size)
    eng = JointNetworks(PRECISE, 1, ang.size, [0])
    st = eng.input_steps(ang[None, :], tgt[None, :], fine=True)
    np.testing.assert_array_equal(st[:, 0, 1] - eng.d_steps, encode_fine_steps(PRECISE, ang))
    np.testing.assert_array_equal(st[:, 1, 1] - eng.d_steps, encode_fine_steps(PRECISE, tgt))
    np.testing.assert_array_equal(st[:, :, 0], eng.d_steps)
