"""The public Python API: specs from anything, commands with and without an output dir."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml
from tiny import ROOT, tiny_spec

import dreach


def test_flat_names_load_and_unknown_names_fail():
    for name in dreach.__all__:
        assert getattr(dreach, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        dreach.nope  # noqa: B018


def test_load_spec_from_a_file_text_and_dict_is_the_same_spec(tmp_path):
    data = tiny_spec()
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    a = dreach.load_spec(path)
    b = dreach.load_spec(str(path))
    c = dreach.load_spec(yaml.safe_dump(data))
    d = dreach.load_spec(data)
    assert a == b == c == d
    assert dreach.load_spec(a) is a
    # relative dataset paths: from the file's folder, or from base_dir for text and dicts
    rel = {**data, "dataset": {"train": {"path": "data/ur5_train.csv"}, "test": {"path": "data/ur5_test.csv"}}}
    spec = dreach.load_spec(rel, base_dir=ROOT)
    assert spec.dataset.train.path == str(ROOT / "data/ur5_train.csv")


def test_load_spec_errors_are_one_line_dreach_errors(tmp_path):
    with pytest.raises(dreach.SpecError, match=r"^<dict>: robot.dof: .*1 .*\(got 0\)"):
        dreach.load_spec({"robot": {"dof": 0}})
    with pytest.raises(dreach.SpecError, match="<yaml text>: line 3: expected"):
        dreach.load_spec("robot:\n  dof: [1\n")
    with pytest.raises(dreach.SpecError, match="spec file not found"):
        dreach.load_spec(tmp_path / "missing.yaml")
    with pytest.raises(dreach.SpecError, match="allowed: a path, YAML text, a dict"):
        dreach.load_spec(42)
    for exc in (dreach.SpecError, dreach.WeightsError, dreach.DatasetError):
        assert issubclass(exc, dreach.DreachError)


def test_loop_rules_moved_out_of_network_still_read_from_there():
    old = dreach.load_spec({"network": {"preset": "paper", "reward_scale_deg": 2.0}})
    assert old.loop.reward_scale_deg == 2.0 and "reward_scale_deg" not in old.network.model_dump()
    preset = dreach.load_spec({"network": {"preset": "dreach"}})
    assert (preset.loop.reward_scale_deg, preset.loop.rest_after_hold_steps) == (3.0, 50)
    assert dreach.load_spec({"network": {"preset": "dreach"}, "loop": {"rest_after_hold_steps": 7}}
                            ).loop.rest_after_hold_steps == 7
    with pytest.raises(dreach.SpecError, match="give it once, as loop.reward_scale_deg"):
        dreach.load_spec({"network": {"reward_scale_deg": 2.0}, "loop": {"reward_scale_deg": 1.0}})


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    spec = dreach.load_spec(tiny_spec())
    out = tmp_path_factory.mktemp("api") / "run"
    return spec, dreach.run(spec), dreach.run(spec, out), out


def test_run_in_memory_gives_the_rows_and_weights_of_a_run_into_a_dir(tiny_runs):
    spec, mem, disk, out = tiny_runs
    assert mem.out_dir is None and disk.out_dir == out
    pd.testing.assert_frame_equal(mem.targets, pd.read_csv(out / "targets.csv"))
    pd.testing.assert_frame_equal(mem.steps, pd.read_csv(out / "steps.csv"))
    pd.testing.assert_frame_equal(mem.summary, disk.summary)
    with np.load(out / "weights.npz") as npz:
        assert sorted(npz.files) == sorted(mem.weights)
        for k in npz.files:
            np.testing.assert_array_equal(npz[k], mem.weights[k], err_msg=k)
    assert set(mem.targets["controller"]) == {"snn", "ik"} and len(mem.targets) == 3 * (3 + 3 + 3)


def test_train_then_evaluate_in_memory_equals_run(tiny_runs):
    spec, mem, _, out = tiny_runs
    trained = dreach.train(spec)
    assert trained.steps is not None and set(trained.targets["phase"]) == {"train1"}
    ev = dreach.evaluate(spec, trained.weights)
    pd.testing.assert_frame_equal(
        ev.targets.reset_index(drop=True),
        mem.targets[mem.targets["phase"] == "test"].reset_index(drop=True))
    from_file = dreach.evaluate(spec, out / "weights.npz")
    pd.testing.assert_frame_equal(from_file.targets, ev.targets)


def test_nothing_is_written_without_an_output_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    dreach.train(dreach.load_spec(tiny_spec(seeds=[1]), base_dir=ROOT))
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(dreach.SpecError, match="out_dir: empty"):
        dreach.train(tiny_spec(seeds=[1]), "")


def test_weights_load_without_a_spec_and_refuse_the_wrong_network(tiny_runs, tmp_path):
    spec, _, _, out = tiny_runs
    w = dreach.load_weights(out / "weights.npz")
    assert (w.n_runs, w.n_joints, w.seeds) == (3, 1, [5, 6, 7])
    assert w.network == spec.network.model_copy(update={"preset": "paper", "backend": "numba"})
    with pytest.raises(dreach.DreachError, match="run: 3 is not a run"):
        w.run(3)
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(2))
    with pytest.raises(dreach.WeightsError, match="not a dreach weights file"):
        dreach.load_weights(bad)
    other = dreach.load_spec(tiny_spec(network={"populations": {"sensory": 10}}))
    with pytest.raises(dreach.WeightsError, match="network spec differs"):
        dreach.evaluate(other, out / "weights.npz")
