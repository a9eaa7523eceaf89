"""Runs that share one engine but step apart (a run waits while others go on) evolve exactly as
each run alone in its own engine: same counts every cycle, same state arrays bit for bit."""

import numpy as np
import pytest

from dreach.exceptions import DreachError
from dreach.snn.batch import RunNetworks, split_state
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

SEEDS = [3, 11, 4]
N_JOINTS = 3
# which runs advance in each cycle: they drift apart (cycles 5, 3, 7 at the end) and come back
MASKS = [(1, 1, 1), (1, 0, 1), (0, 0, 1), (1, 1, 1), (1, 0, 1), (0, 1, 1), (1, 0, 0), (0, 0, 1)]


def _net(preset: str, **override) -> NetworkSpec:
    d = NetworkSpec(preset=preset).model_dump()
    for key, value in override.items():
        d[key].update(value)
    return NetworkSpec.model_validate(d)


def _inputs(rs, cycle_ix):
    shape = (len(SEEDS), N_JOINTS)
    return (rs.uniform(-60, 60, shape), rs.uniform(-60, 60, shape),
            (rs.random(shape) < 0.5).astype(float), (rs.random(shape) < 0.5).astype(float),
            np.array([True, cycle_ix % 3 != 2, True]))


@pytest.mark.parametrize("preset,override", [
    ("paper", {}),
    ("dreach", {}),  # b != 0: every synapse flushed at each 1 ms trigger
    ("dreach", {"state_drive": {"rate_hz": 400_000.0}}),  # lambda = 40 per step: the exact branch
])
def test_runs_stepped_apart_in_one_engine_equal_runs_alone(preset, override):
    net = _net(preset, **override)
    shared = RunNetworks(net, len(SEEDS), N_JOINTS, SEEDS)
    assert shared.shared is not None  # every preset allows runs at different cycles
    alone = [JointNetworks(net, 1, N_JOINTS, [s]) for s in SEEDS]
    rs = np.random.default_rng(7)
    for c, mask in enumerate(MASKS):
        ang, tgt, r_up, r_dn, pl = _inputs(rs, c)
        active = np.array(mask, dtype=bool)
        res = shared.step(ang, tgt, r_up, r_dn, pl, active)
        for b, eng in enumerate(alone):
            if not active[b]:
                assert not res.s_up[b].any() and not res.s_down[b].any()
                continue
            one = eng.step(ang[b:b + 1], tgt[b:b + 1], r_up[b:b + 1], r_dn[b:b + 1], pl[b:b + 1])
            assert np.array_equal(res.s_up[b], one.s_up[0]), (c, b)
            assert np.array_equal(res.s_down[b], one.s_down[0]), (c, b)
            assert np.array_equal(res.sign[b], one.sign[0]), (c, b)
            assert np.array_equal(res.dopamine[b], one.dopamine[0]), (c, b)
    state = shared.state_dict()
    assert state["run_cycles"].tolist() == [5, 3, 7]
    for b, part in enumerate(split_state(state, len(SEEDS), N_JOINTS)):
        mine = alone[b].state_dict()
        for key in ("st", "ring", "w", "ct", "kplus", "kminus", "sv", "sring", "n_vt",
                    "pring", "pcount", "dring", "sign_latched"):
            assert np.array_equal(part[key], mine[key]), (b, key)
        assert int(part["cycle"]) == int(mine["cycle"])


def test_a_checkpoint_of_runs_apart_resumes_bit_exactly():
    net = _net("dreach")
    a = RunNetworks(net, len(SEEDS), N_JOINTS, SEEDS)
    rs = np.random.default_rng(1)
    for c, mask in enumerate(MASKS[:4]):
        a.step(*_inputs(rs, c), np.array(mask, dtype=bool))
    b = RunNetworks(net, len(SEEDS), N_JOINTS, SEEDS)
    b.load_state_dict(a.state_dict())
    for c, mask in enumerate(MASKS[4:]):
        args = _inputs(rs, c)
        ra = a.step(*args, np.array(mask, dtype=bool))
        rb = b.step(*args, np.array(mask, dtype=bool))
        assert np.array_equal(ra.s_up, rb.s_up) and np.array_equal(ra.dopamine, rb.dopamine)
    sa, sb = a.state_dict(), b.state_dict()
    assert set(sa) == set(sb)
    for key in sa:
        assert np.array_equal(np.asarray(sa[key]), np.asarray(sb[key])), key


def test_odd_steps_per_cycle_fall_back_to_one_engine_per_run():
    d = _net("paper").model_dump()
    d["step_ms"] = 150.1  # 1501 grid steps: runs apart would not share the source-hash parity
    try:
        odd = NetworkSpec.model_validate(d)
    except ValueError:
        pytest.skip("the spec does not allow an odd number of steps per cycle")
    nets = RunNetworks(odd, 2, 1, [0, 1])
    assert nets.shared is None and len(nets.engines) == 2
    eng = JointNetworks(odd, 2, 1, [0, 1])
    z = np.zeros((2, 1))
    eng.step(z, z + 5, z, z, np.ones(2, bool), np.array([True, False]))
    with pytest.raises(DreachError, match="different cycles"):
        eng.step(z, z + 5, z, z, np.ones(2, bool))


@pytest.mark.parametrize("bad", [np.array([1, 2]), np.array([1, -1, 2]), np.array(["a", "b", "c"])])
def test_a_checkpoint_with_bad_run_cycles_is_refused_and_changes_nothing(bad):
    from dreach.exceptions import WeightsError

    net = _net("paper")
    src = JointNetworks(net, len(SEEDS), N_JOINTS, SEEDS)
    rs = np.random.default_rng(3)
    src.step(*_inputs(rs, 0))
    dst = JointNetworks(net, len(SEEDS), N_JOINTS, [1, 2, 3])
    before = dst.state_dict()
    with pytest.raises(WeightsError, match="run_cycles"):
        dst.load_state_dict({**src.state_dict(), "seeds": dst.seeds, "run_cycles": bad})
    after = dst.state_dict()
    for key in before:
        assert np.array_equal(np.asarray(before[key]), np.asarray(after[key])), key
