"""train / evaluate / run end to end on tiny specs: outputs, reproducibility, frozen weights, errors."""

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from dreach.exceptions import WeightsError
from dreach.loop import build
from dreach.loop.results import PATHWAY_COLUMNS, STEP_COLUMNS, TARGET_COLUMNS
from dreach.runs import experiment
from dreach.runs.experiment import run_in_memory
from dreach.snn.network import JointNetworks
from dreach.spec import ExperimentSpec

ROOT = Path(__file__).resolve().parents[2]


def _spec(tmp_path: Path, **over) -> ExperimentSpec:
    data = {
        "name": "tiny",
        "robot": {"kind": "ur5", "dof": 1},
        "dataset": {"train": {"n": 100, "seed": 1, "path": str(ROOT / "data/ur5_train.csv")},
                    "test": {"n": 100, "seed": 2, "path": str(ROOT / "data/ur5_test.csv")}},
        "schedule": [{"reward": "towards", "steps": 40}],
        "metrics": {"hold_steps": 10, "miss_reset_steps": 5, "timeout_steps": 40},
        "evaluation": {"targets": 2},
        "runs": {"seeds": [3, 4]},
        "output": {"dir": str(tmp_path / "out"), "plots": False},
    }
    data.update(over)
    return ExperimentSpec.model_validate(data)


def _dreach(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dreach.cli", *args], capture_output=True,
                          text=True, cwd=ROOT)


def test_run_writes_every_output_with_the_documented_columns(tmp_path):
    spec = _spec(tmp_path)
    res = experiment.run(spec, tmp_path / "a", show_progress=False)
    out = tmp_path / "a"
    for name in ("targets.csv", "steps.csv", "weights.npz", "spec.resolved.yaml", "manifest.json"):
        assert (out / name).exists(), name
    targets = pd.read_csv(out / "targets.csv")
    assert list(targets.columns) == TARGET_COLUMNS
    assert set(targets["controller"]) == {"snn", "ik"}
    assert set(targets["seed"]) == {3, 4}
    # 2 seeds: the train phase (cut by steps) + 2 test targets for the SNN + 2 for the IK baseline
    assert (targets["phase"] == "test").sum() == 2 * 2 * 2
    steps = pd.read_csv(out / "steps.csv")
    assert list(steps.columns) == STEP_COLUMNS + PATHWAY_COLUMNS
    train = steps[steps["phase"] == "train1"]
    assert len(train) == 2 * 40  # 2 seeds x 40 steps x 1 joint
    for _seed, rows in train.groupby("seed"):
        step = rows["step"].to_numpy()
        # counted from 0 when each target is set: +1 per step, back to 0 at a new target
        assert step[0] == 0 and np.all((np.diff(step) == 1) | (step[1:] == 0))
    assert res.summary["targets"].sum() == len(targets)


def _stage_seconds_ok(c: dict, cpu_s: float, wall_s: float) -> None:
    """A stage's recorded seconds as they are recorded: rounded to the millisecond (so a stage
    under 0.5 ms records 0.0), never negative, never more than the process's CPU / the wall time
    measured around the whole run (+ half a millisecond, the rounding)."""
    for key, most in (("cpu_s", cpu_s), ("wall_s", wall_s)):
        v = c[key]
        assert isinstance(v, float) and np.isfinite(v) and v == round(v, 3), c
        assert 0 <= v <= most + 5e-4, c


def test_the_manifest_records_each_stages_wall_and_cpu_seconds(tmp_path):
    """stage_costs: every stage of the run in order, its wall and CPU seconds (this process's,
    measured around the stage, rounded to the millisecond), together no more than the run's
    wall_s and this process's CPU; in memory the same stages' costs on the sink. The train stage
    (2 seeds x 40 cycles of the networks) takes milliseconds of CPU, so its recorded CPU is > 0;
    the test and IK stages may round to 0."""
    spec = _spec(tmp_path)
    t0, w0 = time.process_time(), time.perf_counter()
    experiment.run(spec, tmp_path / "a", show_progress=False)
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    costs = manifest["stage_costs"]
    assert [c["stage"] for c in costs] == ["train", "test", "ik"]
    for c in costs:
        assert set(c) == {"stage", "wall_s", "cpu_s"}, c
        _stage_seconds_ok(c, cpu, wall)
    assert costs[0]["cpu_s"] > 0 and costs[0]["wall_s"] > 0, costs[0]
    assert sum(c["wall_s"] for c in costs) <= manifest["wall_s"] + 2e-3
    assert sum(c["cpu_s"] for c in costs) <= cpu + 1.5e-3
    t0, w0 = time.process_time(), time.perf_counter()
    sink = run_in_memory(spec, {s: build.load_targets(spec, s) for s in ("train", "test")},
                         list(spec.runs.seeds))
    cpu, wall = time.process_time() - t0, time.perf_counter() - w0
    assert list(sink.costs) == ["train", "test", "ik"]
    for c in sink.costs.values():
        assert set(c) == {"wall_s", "cpu_s"}, c
        _stage_seconds_ok(c, cpu, wall)
    assert sink.costs["train"]["cpu_s"] > 0, sink.costs


def test_same_spec_and_seed_same_csv_bytes(tmp_path):
    spec = _spec(tmp_path)
    experiment.run(spec, tmp_path / "a", show_progress=False)
    experiment.run(spec, tmp_path / "b", show_progress=False)
    for name in ("targets.csv", "steps.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    with np.load(tmp_path / "a/weights.npz") as wa, np.load(tmp_path / "b/weights.npz") as wb:
        assert all(np.array_equal(wa[k], wb[k]) for k in wa.files if k != "spec")


def test_reward_none_keeps_weights_bit_identical(tmp_path):
    spec = _spec(tmp_path, schedule=[{"reward": "towards", "steps": 25},
                                     {"reward": "none", "steps": 60}])
    experiment.train(spec, tmp_path / "t", show_progress=False)
    steps = pd.read_csv(tmp_path / "t/steps.csv", dtype=str)
    frozen = steps[steps["reward"] == "none"]
    learned = steps[steps["reward"] == "towards"]
    assert len(frozen) == 2 * 60
    for _seed, rows in frozen.groupby("seed"):
        assert rows["w_mean_up"].nunique() == 1 and rows["w_mean_down"].nunique() == 1
    assert learned["w_mean_up"].nunique() > 1  # learning did change them before


def test_only_none_leaves_the_initial_weights(tmp_path):
    spec = _spec(tmp_path, schedule=[{"reward": "none", "steps": 30}])
    experiment.train(spec, tmp_path / "t", show_progress=False)
    fresh = JointNetworks(spec.network, 2, 1, [3, 4])
    trained = JointNetworks(spec.network, 2, 1, [3, 4])
    build.load_weights(trained, tmp_path / "t/weights.npz")
    assert trained.cycle == 30 and fresh.cycle == 0
    assert np.array_equal(trained.weights(), fresh.weights())


def test_reward_switches_on_the_fly_without_reset(tmp_path):
    spec = _spec(tmp_path, schedule=[{"reward": "towards", "steps": 20},
                                     {"reward": "away", "steps": 20}], runs={"seeds": [0]})
    experiment.train(spec, tmp_path / "t", show_progress=False)
    steps = pd.read_csv(tmp_path / "t/steps.csv")
    assert steps["reward"].tolist() == ["towards"] * 20 + ["away"] * 20
    # the arm carries on from where it was: no jump back to the start pose at the switch
    angles = steps["angle_deg"].to_numpy()
    assert abs(angles[20] - angles[19]) <= 27.0 + 1e-9


def test_evaluate_with_mismatched_weights_is_one_line_exit_2(tmp_path):
    spec_path = tmp_path / "s1.yaml"
    spec_path.write_text(yaml.safe_dump(_spec(tmp_path).model_dump(mode="json")))
    out = _dreach("train", str(spec_path), "--out", str(tmp_path / "t"), "--no-progress")
    assert out.returncode == 0, out.stderr
    other = _spec(tmp_path, robot={"kind": "ur5", "dof": 2}).model_dump(mode="json")
    other_path = tmp_path / "s2.yaml"
    other_path.write_text(yaml.safe_dump(other))
    out = _dreach("evaluate", str(other_path), "--weights", str(tmp_path / "t/weights.npz"),
                  "--out", str(tmp_path / "e"), "--no-progress")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "weights.npz" in out.stderr
    assert not (tmp_path / "e" / "targets.csv").exists()


def test_dataset_with_wrong_joint_count_fails_before_simulating(tmp_path):
    frame = pd.read_csv(ROOT / "data/ur5_test.csv").drop(columns=["q6_deg"])
    bad = tmp_path / "bad.csv"
    frame.to_csv(bad, index=False)
    spec = _spec(tmp_path).model_dump(mode="json")
    spec["dataset"]["test"]["path"] = str(bad)
    spec_path = tmp_path / "s.yaml"
    spec_path.write_text(yaml.safe_dump(spec))
    out = _dreach("run", str(spec_path), "--out", str(tmp_path / "r"), "--no-progress")
    assert out.returncode == 2 and "bad.csv" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "r" / "targets.csv").exists()


@pytest.mark.parametrize("learning", ["frozen", "online"])
def test_evaluate_learning_modes(tmp_path, learning):
    spec = _spec(tmp_path)
    experiment.train(spec, tmp_path / "t", show_progress=False)
    res = experiment.evaluate(spec, tmp_path / "t/weights.npz", tmp_path / learning,
                              learning=learning, show_progress=False)
    snn = res.targets[res.targets["controller"] == "snn"]
    assert set(snn["reward"]) == {"none" if learning == "frozen" else "towards"}


def test_evaluate_with_other_seeds_is_refused(tmp_path):
    spec = _spec(tmp_path)
    experiment.train(spec, tmp_path / "t", show_progress=False)
    other = _spec(tmp_path, runs={"seeds": [7, 8]})
    with pytest.raises(WeightsError, match="trained with seeds"):
        experiment.evaluate(other, tmp_path / "t/weights.npz", tmp_path / "e", show_progress=False)


def test_none_after_learning_keeps_every_weight_bit_for_bit(tmp_path):
    from dreach.loop import Phase, ReachLoop, SNNController, closed_loop
    from dreach.loop.results import StepLog

    def closed_loop_of(*parts):
        loop = ReachLoop(*parts)
        loop.reset()
        return closed_loop(loop)

    spec = _spec(tmp_path, network={"preset": "dreach"})  # b > 0: weights move even without reward
    targets = build.load_targets(spec, "train")
    net = build.make_networks(spec, [3, 4])
    arms = build.make_arms(spec, 2)
    ctrl = SNNController(net)
    closed_loop_of(ctrl, arms, 1, targets, [Phase("a", "towards", "towards", steps=30)],
                   spec.metrics, [3, 4], StepLog(False))
    learned = net.weights().copy()
    assert not np.array_equal(learned, JointNetworks(spec.network, 2, 1, [3, 4]).weights())
    closed_loop_of(ctrl, arms, 1, targets, [Phase("b", "none", "towards", steps=40)],
                   spec.metrics, [3, 4], StepLog(False))
    assert np.array_equal(net.weights(), learned)
