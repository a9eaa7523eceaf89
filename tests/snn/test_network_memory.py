"""The memory a spec's networks imply is checked before anything is built: over the bound, one
line with the figure; the estimate bounds the engine's measured peak (within 15 % for many
networks)."""

from __future__ import annotations

import tracemalloc

import pytest
from tiny import run_cli, tiny_spec, write_spec

import dreach as dr
from dreach.exceptions import SpecError
from dreach.snn.memory import MAX_NETWORK_BYTES, network_bytes
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec


@pytest.mark.parametrize(("ns", "na", "runs", "joints"), [(500, 500, 1, 1), (300, 200, 5, 6)])
def test_the_estimate_is_the_measured_peak(ns, na, runs, joints):
    net = NetworkSpec.model_validate({"preset": "dreach", "populations": {"sensory": ns, "action": na}})
    tracemalloc.start()
    try:
        JointNetworks(net, runs, joints, list(range(runs)))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # one network's peak is 3 to 5 of its synapse arrays (5 in a fresh process): an upper bound
    assert 0.95 * peak <= network_bytes(net, runs, joints) <= (1.7 if runs * joints == 1 else 1.15) * peak


def test_populations_of_10000_each_are_refused_with_the_figure_before_allocating(tmp_path, capsys):
    data = tiny_spec(seeds=[5], network={"preset": "dreach", "populations": {
        "sensory": 10_000, "action": 10_000, "reward": 10_000}})
    spec = dr.load_spec(data)
    need = network_bytes(spec.network, 1, 1)
    assert need > MAX_NETWORK_BYTES
    tracemalloc.start()
    try:
        with pytest.raises(SpecError, match=rf"^network.populations: sensory 10000, action 10000 for 1 run x 1 "
                           rf"joint need {need / 2**30:.2f} GiB .*allowed: at most 4 GiB"):
            dr.run(spec)
        with pytest.raises(SpecError, match=r"^network.populations: "):
            dr.SNNPolicy(spec.network, 1)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 20  # refused before the networks' arrays exist
    code, _, err = run_cli(capsys, "run", str(write_spec(tmp_path / "s.yaml", data)), "--no-progress")
    assert code == 2 and err.count("\n") == 1 and "need 14.9" in err, err
