"""Datasets of position targets (dataset.goal: position, gen-dataset --goal position): the same
columns, rows re-checked by pybullet's FK, the same bytes per seed, TargetSet.position_only; pose
datasets unchanged."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from committed import assert_dataset_matches_committed

from dreach.arms.ik.datafile import POSE_COLUMNS, dataset_columns, load_dataset, sidecar_path
from dreach.arms.ik.dataset import generate_dataset, generate_spec_datasets
from dreach.arms.ik.targets import TargetSet
from dreach.arms.sim import Arm
from dreach.cli import main
from dreach.exceptions import SpecError
from dreach.files.io import sha256_file
from dreach.geometry import pose_errors, pose_to_matrix
from dreach.spec import DatasetSpec, RobotSpec, load_spec, resolved_yaml

REPO = Path(__file__).resolve().parents[3]
FK_TOL = 1e-4  # pybullet vs pinocchio
POSITION = DatasetSpec(goal="position")


def _worst_fk_miss(frame, robot: RobotSpec) -> tuple[float, float]:
    """Largest pybullet-FK miss of the rows' full poses (m, rad)."""
    n = robot.n_joints
    worst_m = worst_rad = 0.0
    with Arm(robot) as arm:
        for q, pose in zip(frame[[f"q{i + 1}_deg" for i in range(n)]].to_numpy(),
                           frame[POSE_COLUMNS].to_numpy(), strict=True):
            fp, fr = pose_errors(pose_to_matrix(pose[:3], pose[3:]), pose_to_matrix(*arm.fk_deg(q)))
            worst_m, worst_rad = max(worst_m, fp), max(worst_rad, fr)
    return worst_m, worst_rad


@pytest.fixture(scope="module")
def ur5_position_set(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("pos") / "p.csv"
    return out, generate_dataset("ur5", None, 25, 11, out, POSITION)


def test_position_set_rows_and_sidecar(ur5_position_set) -> None:
    """Same columns; every position within the IK tolerance (1e-5 m); pybullet FK of each row's
    angles gives its position and its (found) orientation within 1e-4 m / rad; sidecar says
    goal: position."""
    out, meta = ur5_position_set
    frame = load_dataset(out, 6)
    assert list(frame.columns) == dataset_columns(6) and len(frame) == 25
    assert (frame["ik_pos_err_m"] < 1e-5).all() and (frame["ik_rot_err_rad"] == 0.0).all()
    quat = frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-8)
    fp, fr = _worst_fk_miss(frame, RobotSpec())
    assert fp < FK_TOL and fr < FK_TOL
    side = json.loads(sidecar_path(out).read_text())
    assert side["goal"] == "position" and side["dataset_spec"]["goal"] == "position"
    assert "not meaningful" in side["goal_note"]
    assert meta["fk_check"]["max_pos_err_m"] < FK_TOL


def test_position_set_same_bytes(ur5_position_set, tmp_path) -> None:
    """Same seed, same CSV bytes and the same sidecar."""
    out, meta = ur5_position_set
    again = tmp_path / "p.csv"
    generate_dataset("ur5", None, 25, 11, again, POSITION)
    assert sha256_file(again) == sha256_file(out) == meta["sha256"]
    a, b = (json.loads(sidecar_path(p).read_text()) for p in (out, again))
    a.pop("csv"), b.pop("csv")
    assert a == b


def test_positions_are_sampled_as_for_poses(ur5_position_set, tmp_path) -> None:
    """The pose set of the same seed draws the same positions: each of its positions is in the
    position set (which keeps every sampled position it reached: at least as many per try)."""
    out, meta = ur5_position_set
    pose_meta = generate_dataset("ur5", None, 10, 11, tmp_path / "pose.csv", DatasetSpec())
    assert pose_meta["tried"] <= meta["tried"]
    xyz = ["x_m", "y_m", "z_m"]
    pos_rows = {tuple(r) for r in load_dataset(out, 6)[xyz].to_numpy()}
    pose_rows = {tuple(r) for r in load_dataset(tmp_path / "pose.csv", 6)[xyz].to_numpy()}
    assert pose_rows <= pos_rows
    assert meta["kept"] / meta["tried"] >= pose_meta["kept"] / pose_meta["tried"]


def test_target_set_position_only(ur5_position_set, tmp_path) -> None:
    """TargetSet.position_only is True for a position set (also when cut to 3 targets), False
    for a pose set and by default."""
    out, _ = ur5_position_set
    assert TargetSet.from_frame(load_dataset(out, 6), 6).position_only
    assert TargetSet.from_frame(load_dataset(out, 6), 6, limit=3).position_only
    generate_dataset("ur5", None, 3, 5, tmp_path / "pose.csv", DatasetSpec())
    assert not TargetSet.from_frame(load_dataset(tmp_path / "pose.csv", 6), 6).position_only
    z = np.zeros((1, 3))
    assert not TargetSet(np.zeros(1, dtype=np.int64), np.zeros((1, 6)), z, np.ones((1, 4))).position_only


def test_panda_position_set(tmp_path) -> None:
    """The Panda (seeded from home, moved toward home): rows within 1e-5 m, pybullet-checked."""
    meta = generate_dataset("panda", None, 8, 3, tmp_path / "p.csv", POSITION)
    frame = load_dataset(tmp_path / "p.csv", 7, "panda")
    assert len(frame) == 8 and (frame["ik_pos_err_m"] < 1e-5).all()
    fp, fr = _worst_fk_miss(frame, RobotSpec(kind="urdf", name="panda"))
    assert fp < FK_TOL and fr < FK_TOL
    assert meta["goal"] == "position"


def test_test_split_drops_train_positions(tmp_path) -> None:
    """With goal: position the splits are disjoint in position (forced by reusing the seed)."""
    generate_dataset("ur5", None, 5, 9, tmp_path / "a.csv", POSITION)
    train = load_dataset(tmp_path / "a.csv", 6)
    exclude = {tuple(f"{v:.9f}" for v in r) for r in train[POSE_COLUMNS].to_numpy()}
    meta = generate_dataset("ur5", None, 5, 9, tmp_path / "b.csv", POSITION, exclude=exclude)
    other = load_dataset(tmp_path / "b.csv", 6)
    assert meta["rejected_duplicates"] >= 5
    xyz = ["x_m", "y_m", "z_m"]
    assert not {tuple(r) for r in other[xyz].to_numpy()} & {tuple(r) for r in train[xyz].to_numpy()}


def test_pose_default_unchanged(tmp_path, monkeypatch) -> None:
    """goal: pose is the default and is left out of dumps (specs hash and sidecars read as
    before); `gen-dataset --spec experiments/panda.yaml` still rewrites data/panda_* as committed."""
    assert "goal" not in DatasetSpec().model_dump(mode="json")
    spec = load_spec(REPO / "experiments" / "panda.yaml")
    assert "goal: pose" not in resolved_yaml(spec) and spec.dataset.goal == "pose"
    dataset = spec.dataset.model_copy(update={
        split: getattr(spec.dataset, split).model_copy(update={"path": f"data/panda_{split}.csv"})
        for split in ("train", "test")})
    monkeypatch.chdir(tmp_path)
    generate_spec_datasets(spec.model_copy(update={"dataset": dataset}))
    for split in ("train", "test"):
        assert_dataset_matches_committed(tmp_path / "data" / f"panda_{split}.csv",
                                         REPO / "data" / f"panda_{split}.csv", 7)


def test_spec_goal_field(tmp_path) -> None:
    """dataset.goal: position is read from YAML; a bad value is a one-line SpecError naming it."""
    base = yaml.safe_load((REPO / "experiments" / "quickstart.yaml").read_text())
    base.setdefault("dataset", {})["goal"] = "position"
    (tmp_path / "ok.yaml").write_text(yaml.safe_dump(base))
    assert load_spec(tmp_path / "ok.yaml").dataset.goal == "position"
    base["dataset"]["goal"] = "orientation"
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(base))
    with pytest.raises(SpecError) as err:
        load_spec(tmp_path / "bad.yaml")
    msg = str(err.value)
    assert "\n" not in msg and "dataset.goal" in msg, msg


def _run(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``dreach ARGS`` in-process (success may or may not exit)."""
    monkeypatch.setattr(sys, "argv", ["dreach", *args])
    code = 0
    try:
        main()
    except SystemExit as stop:
        code = 0 if stop.code is None else int(stop.code)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_goal(monkeypatch, capsys, tmp_path) -> None:
    """--goal position writes a position set; a bad --goal, or --goal with --spec: exit 2, one
    line naming --goal, no file."""
    code, out, err = _run(monkeypatch, capsys, "gen-dataset", "--n", "3", "--seed", "1",
                          "--out", str(tmp_path / "g.csv"), "--goal", "position")
    assert code == 0, err
    assert json.loads((tmp_path / "g.json").read_text())["goal"] == "position"
    for args in (["--out", str(tmp_path / "h.csv"), "--goal", "orientation"],
                 ["--spec", str(REPO / "experiments" / "quickstart.yaml"), "--goal", "position"]):
        code, _, err = _run(monkeypatch, capsys, "gen-dataset", *args)
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, err
        assert "--goal" in err, err
    assert not (tmp_path / "h.csv").exists()
