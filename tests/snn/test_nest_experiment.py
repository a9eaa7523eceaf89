"""Whole experiments on the numba engine and on NEST: the same rows, target by target.

The four phases of paper Fig. 9 with a frozen test (experiments/four_phase_short.yaml), a Fig. 8
cell (2 DoF, 2 seeds, frozen test) and checkpoints evaluated on the other backend. The two backends
are compared with each other, never with stored numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreach.runs import experiment
from dreach.spec import ExperimentSpec, load_spec
from dreach.sweep import cell_spec

pytestmark = pytest.mark.nest

ROOT = Path(__file__).resolve().parents[2]
DIST_ATOL_DEG = 1e-6  # distances (and end-effector errors) of a target, between the backends
W_ATOL_PA = 1e-7  # trained weights (pA, 10-1000) between the backends
KEYS = ["controller", "seed", "phase", "reward", "goal", "target_id", "dof", "reached"]
FLOATS = ["mean_dist_deg", "sigma_deg", "ee_pos_err_mm", "ee_rot_err_deg"]


def _on(spec: ExperimentSpec, backend: str, out: Path) -> ExperimentSpec:
    data = spec.model_dump()
    data["network"]["backend"] = backend
    for split in ("train", "test"):
        data["dataset"][split]["path"] = str(ROOT / "data" / f"ur5_{split}.csv")
    data["output"] = {**data["output"], "dir": str(out), "plots": False}
    return ExperimentSpec.model_validate(data)


def assert_same_rows(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Same targets in the same order, same reach outcome and steps, distances within tolerance."""
    assert len(a) == len(b) > 0
    pd.testing.assert_frame_equal(a[KEYS].reset_index(drop=True), b[KEYS].reset_index(drop=True))
    np.testing.assert_array_equal(a["steps_to_reach"].to_numpy(), b["steps_to_reach"].to_numpy())
    for col in FLOATS:
        np.testing.assert_allclose(a[col].to_numpy(), b[col].to_numpy(), rtol=0,
                                   atol=DIST_ATOL_DEG, err_msg=col)


@pytest.fixture(scope="module")
def four_phase(tmp_path_factory):
    """experiments/four_phase_short.yaml run (train + frozen test) on each backend."""
    base = load_spec(ROOT / "experiments/four_phase_short.yaml")
    out = {}
    for backend in ("numba", "nest"):
        d = tmp_path_factory.mktemp(f"four_phase_{backend}")
        spec = _on(base, backend, d)
        out[backend] = (spec, experiment.run(spec, d, show_progress=False), d)
    return out


def test_four_phases_and_frozen_test_give_the_same_rows(four_phase):
    (_, a, da), (_, b, db) = four_phase["numba"], four_phase["nest"]
    assert_same_rows(a.targets, b.targets)
    # the run did go through every phase, the frozen ones included, and reached targets
    phases = a.targets["phase"].tolist()
    assert phases.count("2-execute") == 2 and phases.count("test") == 2
    assert set(a.targets["reward"]) == {"towards", "none", "away"}
    assert a.targets["reached"].sum() >= 4
    with np.load(da / "weights.npz") as wa, np.load(db / "weights.npz") as wb:
        np.testing.assert_allclose(wa["w"], wb["w"], rtol=0, atol=W_ATOL_PA)
    # steps.csv: the same moves; NEST's weight means every 10th cycle (blank between), equal to
    # the engine's there (to the CSV's 6 decimals)
    sa, sb = pd.read_csv(da / "steps.csv"), pd.read_csv(db / "steps.csv")
    np.testing.assert_array_equal(sa["angle_deg"].to_numpy(), sb["angle_deg"].to_numpy())
    logged = np.flatnonzero(sb["w_mean_up"].notna().to_numpy())
    # every 10th cycle of the networks' own counter, which starts again at 0 for the evaluation
    # (it starts from fresh networks holding the trained weights)
    n_train = int((sb["phase"] != "test").sum())
    want = np.concatenate([np.arange(0, n_train, 10), np.arange(n_train, len(sb), 10)])
    np.testing.assert_array_equal(logged, want)
    for col in ("w_mean_up", "w_mean_down"):
        np.testing.assert_allclose(sb[col].to_numpy()[logged], sa[col].to_numpy()[logged],
                                   rtol=0, atol=2e-6)


@pytest.mark.parametrize("trained_on", ["numba", "nest"])
def test_a_checkpoint_evaluates_alike_on_both_backends(four_phase, trained_on, tmp_path):
    """Train on one backend, evaluate its weights.npz on both: the same rows."""
    weights = four_phase[trained_on][2] / "weights.npz"
    rows = {}
    for backend in ("numba", "nest"):
        spec = _on(four_phase[backend][0], backend, tmp_path / backend)
        rows[backend] = experiment.evaluate(spec, weights, tmp_path / backend,
                                            show_progress=False).targets
    assert_same_rows(rows["numba"], rows["nest"])
    assert set(rows["nest"]["phase"]) == {"test"} and len(rows["nest"]) == 2


def test_fig8_cell_two_dof_two_seeds_gives_the_same_rows(tmp_path):
    """A Fig. 8 cell: 2 DoF, learn 1 target, then 3 test targets frozen, seeds 0 and 1."""
    base = load_spec(ROOT / "experiments/fig8_small.yaml").model_dump()
    base["runs"] = {"seeds": [0, 1]}
    base["evaluation"] = {"learning": "frozen", "targets": 3, "baseline": False}
    base["metrics"] = {"hold_steps": 8, "miss_reset_steps": 4, "timeout_steps": 40}
    rows = {}
    for backend in ("numba", "nest"):
        spec = cell_spec(ExperimentSpec.model_validate(base), 2, 1, tmp_path / backend)
        spec = _on(spec, backend, tmp_path / backend)
        rows[backend] = experiment.run(spec, tmp_path / backend, show_progress=False).targets
    assert_same_rows(rows["numba"], rows["nest"])
    test = rows["nest"][rows["nest"]["phase"] == "test"]
    assert len(test) == 2 * 3 and set(test["dof"]) == {2}
