"""A tiny Fig. 8 sweep on local processes: every cell runs, the table aggregates them; the Dask
executor without the dask extra says so in one line."""

import sys
from pathlib import Path

import pandas as pd
import pytest

from dreach.exceptions import DreachError
from dreach.spec import ExperimentSpec
from dreach.sweep import cell_spec, run_sweep
from dreach.sweep.executors import DaskExecutor

ROOT = Path(__file__).resolve().parents[2]


def _spec(tmp_path):
    return ExperimentSpec.model_validate({
        "robot": {"kind": "ur5", "dof": 6},
        "dataset": {"train": {"path": str(ROOT / "data/ur5_train.csv")},
                    "test": {"path": str(ROOT / "data/ur5_test.csv")}},
        "network": {"preset": "dreach"},
        "sweep": {"dof": [1, 2], "train_targets": [1, 2], "workers": 2},
        "metrics": {"hold_steps": 10, "miss_reset_steps": 5, "timeout_steps": 40},
        "evaluation": {"targets": 2},
        "runs": {"seeds": [0, 1]},
        "output": {"dir": str(tmp_path), "steps_csv": False},
    })


def test_cell_spec_sets_dof_schedule_and_output(tmp_path):
    cell = cell_spec(_spec(tmp_path), 2, 5, tmp_path / "c")
    assert cell.robot.dof == 2 and cell.sweep is None
    assert [(p.reward, p.targets) for p in cell.schedule] == [("towards", 5)]
    assert not cell.output.steps_csv and cell.output.dir == str(tmp_path / "c")


def test_sweep_runs_every_cell_and_aggregates(tmp_path):
    res = run_sweep(_spec(tmp_path), tmp_path, show_progress=False)
    table = pd.read_csv(tmp_path / "fig8.csv")
    cells = pd.read_csv(tmp_path / "targets.csv")
    # 2 DoF x 2 learned-target counts x 2 controllers
    assert len(table) == 8 and set(table["controller"]) == {"snn", "ik"}
    assert (table["targets"] == 2 * 2).all()  # 2 seeds x 2 test targets per cell
    test = cells[cells["phase"] == "test"]
    assert sorted(test.groupby(["dof", "train_targets"]).size().unique()) == [8]
    ik = table[table["controller"] == "ik"]
    assert (ik["reached_pct"] == 100.0).all()
    for name in ("fig8a_distance.png", "fig8b_time.png"):
        assert (tmp_path / name).stat().st_size > 1000
    assert len(res.summary) == 8


def test_fig8_is_606_tasks_most_expensive_first_and_the_longest_is_under_1_300_of_the_work():
    from dreach.spec import load_spec
    from dreach.sweep.tasks import make_tasks

    shipped = load_spec(ROOT / "experiments/fig8.yaml")
    # the shipped grain (10 seeds per task, for 2 cores) and the cluster grain (1 seed per task)
    assert len(make_tasks(shipped, 100)) == 6 * 10 + 6
    spec = shipped.model_copy(update={"sweep": shipped.sweep.model_copy(update={"seeds_per_task": 1})})
    tasks = make_tasks(spec, 100)
    assert len(tasks) == 6 * 10 * 10 + 6  # (cell, seed) tasks and the baseline once per DoF
    assert [t.cost for t in tasks] == sorted((t.cost for t in tasks), reverse=True)
    assert (tasks[0].cell, tasks[0].cost) == ("dof6_k10", 6 * (10 + 100))
    assert {t.cell for t in tasks if t.kind == "ik"} == {f"ik_dof{d}" for d in range(1, 7)}
    assert sum(t.cost for t in tasks) / tasks[0].cost >= 300
    grouped = make_tasks(spec.model_copy(update={"sweep": spec.sweep.model_copy(
        update={"seeds_per_task": 4})}), 100)
    assert len(grouped) == 60 * 3 + 6 and {len(t.seeds) for t in grouped if t.kind == "snn"} == {4, 2}


def test_projection_schedules_longest_first_on_the_first_free_worker():
    from dreach.sweep.projection import fit, makespan

    assert makespan([2, 3, 2, 3, 2], 2) == 7  # 3 | 3, then 2 -> 5 | 5, then 2 -> 7
    assert makespan([5, 1, 1], 600) == 5 and makespan([1, 2, 3], 1) == 6
    rate = fit({"dof1_k1 seed 0": {"cost": 10.0, "cpu_s": 20.0},
                "dof2_k1 seed 0": {"cost": 20.0, "cpu_s": 40.0},
                "ik_dof1 seed 0": {"cost": 1.0, "cpu_s": 0.5}})
    assert rate == {"snn": 2.0, "ik": 0.5}


def test_kept_weights_and_rows_are_those_of_the_cell_run_alone(tmp_path):
    """sweep.keep_weights: each cell's weights.npz (every seed) has the bytes `dreach run` of that
    cell writes, and so do its rows, though each seed ran in its own task."""
    from tiny import tiny_spec

    from dreach.runs import experiment

    data = tiny_spec([5, 6], sweep={"dof": [2], "train_targets": [2], "workers": 1, "keep_weights": True},
                     evaluation={"targets": 2})
    spec = ExperimentSpec.model_validate(data)
    run_sweep(spec, tmp_path / "s", show_progress=False)
    alone = experiment.run(cell_spec(spec, 2, 2, tmp_path / "c"), tmp_path / "c", show_progress=False)
    assert (tmp_path / "s/weights/dof2_k2.npz").read_bytes() == (tmp_path / "c/weights.npz").read_bytes()
    rows = pd.read_csv(tmp_path / "s/targets.csv").drop(columns="train_targets")
    pd.testing.assert_frame_equal(rows, alone.targets)


def test_dask_executor_without_the_dask_extra_is_one_line(monkeypatch):
    """Neither dask nor distributed importable: the one-line "install the dask extra" error, not a
    raw ModuleNotFoundError (distributed was imported first, to silence its loggers)."""
    monkeypatch.setitem(sys.modules, "distributed", None)
    monkeypatch.setitem(sys.modules, "dask", None)
    with pytest.raises(DreachError) as exc, DaskExecutor(None, 1, 0, 1.0):
        pass
    assert str(exc.value) == ("sweep.executor: dask needs the dask extra; install it with "
                              "pip install 'dreach[dask]'")
