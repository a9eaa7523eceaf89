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
    assert w.network == spec.network.model_copy(update={"backend": "numba"})  # preset as it ran
    with pytest.raises(dreach.DreachError, match="run: 3 is not a run"):
        w.run(3)
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(2))
    with pytest.raises(dreach.WeightsError, match="not a dreach weights file"):
        dreach.load_weights(bad)
    other = dreach.load_spec(tiny_spec(network={"populations": {"sensory": 10}}))
    with pytest.raises(dreach.WeightsError, match="network spec differs"):
        dreach.evaluate(other, out / "weights.npz")


def test_robots_stays_callable_after_its_module_loads():
    """Importing a submodule sets it on its package: ``dreach.robots`` (the function) was then
    the module ``dreach.robots`` (now ``dreach.urdf.describe``; no submodule takes the name of a
    public function)."""
    import subprocess
    import sys

    code = ("import dreach; dreach.robot('ur5'); dreach.train; import dreach.envs, "
            "dreach.urdf.describe, dreach.runs.experiment; "
            "assert dreach.robots() == dreach.api.robots(), dreach.robots(); print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
    assert "ur5" in dreach.robots() and "panda" in dreach.robots()


def test_goal_error_is_public():
    from dreach.exceptions import GoalError

    assert dreach.GoalError is GoalError and "GoalError" in dreach.__all__
    with pytest.raises(dreach.GoalError, match="q_deg: shape"):
        dreach.fk_world("ur5", np.zeros(5))


def test_solve_ik_takes_a_name_or_a_robot_as_solve_position_and_fk_world_do():
    q = np.array([10.0, -40.0, 60.0, -20.0, 30.0, 5.0])
    goal = dreach.fk_world("ur5", q)
    for robot in ("ur5", dreach.robot("ur5")):
        res = dreach.solve_ik(robot, goal)
        assert res.converged
        # independent check: the pose of the answer, by the robot description's numpy FK
        np.testing.assert_allclose(dreach.robot("ur5").fk_matrix(res.q_deg), goal, atol=2e-5)
    chain = dreach.solve_position("chain3", dreach.fk_world("chain3", [10.0, 20.0, 30.0])[:3, 3])
    assert chain.converged
    with pytest.raises(dreach.RobotError, match="unknown robot 'nope'"):
        dreach.solve_ik("nope", goal)


def test_a_spec_without_dataset_takes_its_robots_data_from_any_working_dir(tmp_path, monkeypatch):
    """Not the working dir's data/ (a spec elsewhere failed with data/ur5_train.csv: not found),
    and a Panda's are the Panda's (it had the UR5's 6 joint columns)."""
    from dreach.loop.build import load_targets

    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "other").mkdir()
    path = tmp_path / "elsewhere" / "e.yaml"
    for robot, n_joints in (({"kind": "ur5", "dof": 2}, 6), ({"kind": "urdf", "name": "panda"}, 7)):
        path.write_text(yaml.safe_dump({"robot": robot}))
        monkeypatch.chdir(tmp_path / "other")
        spec = dreach.load_spec("../elsewhere/e.yaml")
        name = robot.get("name", "ur5")
        assert spec.dataset.train.path == str(ROOT / "data" / f"{name}_train.csv")
        assert spec.dataset.test.path == str(ROOT / "data" / f"{name}_test.csv")
        assert load_targets(spec, "train").q_deg.shape[1] == n_joints
    # sampling fields of its own: a cached file of its own, never the committed one
    own = dreach.load_spec({"dataset": {"goal": "position"}})
    assert "/dreach/datasets/ur5-" in own.dataset.train.path


def test_weights_say_which_preset_ran():
    for preset in ("dreach", "graded"):
        res = dreach.train(tiny_spec(seeds=[5], network={"preset": preset}))
        w = dreach.Weights(res.weights)
        assert w.network.preset == preset
        assert w.network == dreach.load_spec(tiny_spec(network={"preset": preset})).network
    # a file written before the preset was stored: the preset whose values it holds
    import json

    old = dict(res.weights)
    fields = json.loads(str(old["spec"]))
    del fields["preset"]
    old["spec"] = np.array(json.dumps(fields, sort_keys=True))
    assert dreach.Weights(old).network.preset == "graded"


def test_python_errors_name_arguments_not_flags(tmp_path):
    spec = tiny_spec(seeds=[5])
    dreach.train(spec, tmp_path / "r")
    with pytest.raises(dreach.OutputError) as info:
        dreach.train(spec, tmp_path / "r")
    text = str(info.value)
    assert "resume=True" in text and "overwrite=True" in text and "out_dir" in text
    assert "--" not in text
    assert dreach.api.python_terms("pass --resume or --overwrite, or another --out; --output-x") == \
        "pass resume=True or overwrite=True, or another out_dir; --output-x"


def test_counts_in_tables_print_as_integers():
    from dreach.runs.experiment import summary_table

    table = pd.DataFrame({"controller": ["snn", "sac"], "train_targets": [1.0, np.nan],
                          "budget_steps": [np.nan, 300.0], "reached_pct": [100.0, 50.0]})
    lines = summary_table(table, wide=True).splitlines()
    assert lines[1].split() == ["snn", "1", "100.00"] and lines[2].split() == ["sac", "300", "50.00"]
