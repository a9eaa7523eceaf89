"""Datasets: same bytes per seed, rows re-checked by pybullet FK, disjoint splits, damage caught."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from committed import assert_dataset_matches_committed

from dreach.arms.ik.datafile import dataset_columns, load_dataset, sidecar_path
from dreach.arms.ik.dataset import generate_dataset, generate_spec_datasets
from dreach.arms.sim import Arm
from dreach.exceptions import DatasetError
from dreach.files.io import sha256_file
from dreach.geometry import pose_errors, pose_to_matrix
from dreach.spec import DatasetSpec, RobotSpec, load_spec

REPO = Path(__file__).resolve().parents[3]
FK_TOL = 1e-4  # pybullet vs pinocchio, independent implementations


def _fk_check(frame, robot: RobotSpec) -> float:
    """Largest pybullet-FK miss (m or rad) over the rows."""
    n = robot.n_joints
    worst = 0.0
    with Arm(robot) as arm:
        for _, row in frame.iterrows():
            q = row[[f"q{i + 1}_deg" for i in range(n)]].to_numpy(dtype=float)
            pose = row[["x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(
                float
            )
            if robot.kind == "chain":
                pos, quat = arm.fk_deg(q)  # numpy FK here; pybullet below
                arm.set_joint_angles_deg(q)
                pos, quat = arm.pybullet_tool_pose()
            else:
                pos, quat = arm.fk_deg(q)
            fp, fr = pose_errors(pose_to_matrix(pose[:3], pose[3:]), pose_to_matrix(pos, quat))
            worst = max(worst, fp, fr)
    return worst


@pytest.fixture(scope="module")
def small_set(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("ds") / "set.csv"
    meta = generate_dataset("ur5", None, 25, 11, out, DatasetSpec())
    return out, meta


def test_same_seed_same_bytes(small_set, tmp_path) -> None:
    """Generating again with the same seed gives byte-identical CSV and JSON."""
    out, meta = small_set
    again = tmp_path / "set.csv"
    generate_dataset("ur5", None, 25, 11, again, DatasetSpec())
    assert sha256_file(again) == sha256_file(out) == meta["sha256"]
    a, b = json.loads(sidecar_path(out).read_text()), json.loads(sidecar_path(again).read_text())
    a.pop("csv"), b.pop("csv")
    assert a == b


def test_rows_reproduced_by_pybullet_fk(small_set) -> None:
    """Every row: pybullet FK of its joint angles gives its pose within 1e-4 m / 1e-4 rad."""
    out, meta = small_set
    frame = load_dataset(out, 6)
    assert list(frame.columns) == dataset_columns(6)
    assert len(frame) == meta["kept"] == 25
    assert meta["tried"] == meta["kept"] + meta["rejected"]
    assert _fk_check(frame, RobotSpec()) < FK_TOL
    assert (frame["ik_pos_err_m"] < 1e-5).all() and (frame["ik_rot_err_rad"] < 1e-5).all()
    quat = frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-8)
    xyz = frame[["x_m", "y_m", "z_m"]].to_numpy()
    assert np.all(np.abs(xyz) <= 0.6)


def test_so3_orientation_and_chain(tmp_path) -> None:
    """so3 sampling yields IK-checked rows; a 7-joint chain set matches pybullet FK."""
    spec = DatasetSpec(orientation="so3")
    frame = load_dataset(Path(generate_dataset("ur5", 6, 8, 3, tmp_path / "s.csv", spec)["csv"]), 6)
    assert _fk_check(frame, RobotSpec()) < FK_TOL
    meta = generate_dataset("chain", 7, 10, 4, tmp_path / "c.csv", DatasetSpec())
    frame = load_dataset(tmp_path / "c.csv", 7)
    assert meta["kept"] == meta["tried"] == 10
    assert _fk_check(frame, RobotSpec(kind="chain", dof=7)) < FK_TOL


def test_committed_sets_reproduce_on_any_cpu(tmp_path, monkeypatch) -> None:
    """`gen-dataset --spec experiments/quickstart.yaml` rewrites data/ as committed."""
    spec = load_spec(REPO / "experiments" / "quickstart.yaml")
    # the spec's paths resolve to the repository's data/; write the sets under tmp_path instead
    dataset = spec.dataset.model_copy(update={
        split: getattr(spec.dataset, split).model_copy(update={"path": f"data/ur5_{split}.csv"})
        for split in ("train", "test")})
    spec = spec.model_copy(update={"dataset": dataset})
    monkeypatch.chdir(tmp_path)
    metas = generate_spec_datasets(spec)
    for meta, name in zip(metas, ("ur5_train", "ur5_test"), strict=True):
        # on any x86-64 CPU: poses to the printed digit, angles within the IK tolerance
        # (tests/committed.py); the same machine's bytes are pinned by test_same_seed_same_bytes
        assert_dataset_matches_committed(tmp_path / "data" / f"{name}.csv",
                                         REPO / "data" / f"{name}.csv", 6)
        assert meta["kept"] == 100
    train = load_dataset(tmp_path / "data/ur5_train.csv", 6)
    test = load_dataset(tmp_path / "data/ur5_test.csv", 6)
    cols = ["x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]
    a = {tuple(r) for r in train[cols].to_numpy()}
    b = {tuple(r) for r in test[cols].to_numpy()}
    assert not a & b


def test_test_split_drops_train_poses(tmp_path) -> None:
    """A pose in the excluded set is never written (forced by reusing the train seed)."""
    spec = DatasetSpec()
    generate_dataset("ur5", None, 5, 9, tmp_path / "a.csv", spec)
    train = load_dataset(tmp_path / "a.csv", 6)
    cols = ["x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]
    exclude = {tuple(f"{v:.9f}" for v in r) for r in train[cols].to_numpy()}
    meta = generate_dataset("ur5", None, 5, 9, tmp_path / "b.csv", spec, exclude=exclude)
    other = load_dataset(tmp_path / "b.csv", 6)
    assert meta["rejected_duplicates"] == 5
    assert not {tuple(r) for r in other[cols].to_numpy()} & {
        tuple(r) for r in train[cols].to_numpy()
    }


# ----------------------------------------------------------------------------- damaged files
def _damaged(src: Path, dst: Path, edit, fix_sha: bool = True) -> Path:
    """Copy src (CSV + JSON) to dst, apply ``edit`` to the CSV text, re-sign it if fix_sha."""
    dst.write_text(edit(src.read_text()))
    meta = json.loads(sidecar_path(src).read_text())
    if fix_sha:
        meta["sha256"] = sha256_file(dst)
    sidecar_path(dst).write_text(json.dumps(meta))
    return dst


def _set_field(line: int, col: int, value: str):
    """An edit that sets field ``col`` of text line ``line`` (0 = header) to ``value``."""

    def edit(text: str) -> str:
        lines = text.split("\n")
        fields = lines[line].split(",")
        fields[col] = value
        lines[line] = ",".join(fields)
        return "\n".join(lines)

    return edit


CASES = {
    "missing column": (lambda t: t.replace(",ik_rot_err_rad", ",other", 1), "missing column"),
    "nan": (_set_field(1, 2, "nan"), "NaN"),
    "empty value": (_set_field(3, 9, ""), "NaN"),
    "nan id": (_set_field(2, 0, "nan"), "NaN"),
    "wrong joints": (lambda t: t.replace(",q6_deg", "", 1), "5 joint columns, expected 6"),
    "truncated": (lambda t: t[: len(t) // 2], "truncated"),
    "short row": (lambda t: t.replace("\n3,", "\n3,1,", 1)[:-30] + "\n", "fields"),
    "text value": (_set_field(2, 4, "abc"), "unparsable"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_damaged_csv_raises_one_line(small_set, tmp_path, case: str) -> None:
    """Each kind of damage raises DatasetError, one line, naming the file."""
    edit, words = CASES[case]
    path = _damaged(small_set[0], tmp_path / "bad.csv", edit)
    with pytest.raises(DatasetError) as err:
        load_dataset(path, 6)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and words in msg, msg


def _last_digit_changed(text: str) -> str:
    """Flip the last character before the final newline (a digit of ik_rot_err_rad)."""
    return text[:-2] + ("2" if text[-2] != "2" else "3") + "\n"


def test_checksum_and_missing_files(small_set, tmp_path) -> None:
    """A changed digit (sha256 mismatch), a missing CSV and a missing sidecar are reported."""
    path = _damaged(small_set[0], tmp_path / "bad.csv", _last_digit_changed, False)
    with pytest.raises(DatasetError, match="sha256 does not match"):
        load_dataset(path, 6)
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "none.csv", 6)
    sidecar_path(path).unlink()
    with pytest.raises(DatasetError, match="sidecar"):
        load_dataset(path, 6)


def test_a_dataset_solved_for_another_robot_is_refused():
    """A ur5 dataset (its sidecar says robot: ur5) used for a ur10 spec once ran to exit 0, the IK
    reaching 100 % with a 257 mm end-effector median: the sidecar's robot must be the spec's."""
    from tiny import ROOT, tiny_spec

    import dreach as dr
    from dreach.exceptions import DatasetError
    from dreach.loop.build import load_targets

    spec = dr.load_spec(tiny_spec(seeds=[5], robot={"kind": "urdf", "name": "ur10", "dof": 1}))
    side = ROOT / "data/ur5_train.json"
    with pytest.raises(DatasetError, match=rf"^{side}: robot 'ur5'; this spec's robot is 'ur10': a dataset's "
                       r"targets are solved for one arm; give a dataset of ur10"):
        load_targets(spec, "train")
    with pytest.raises(DatasetError, match=r"robot 'ur5'; this spec's robot is 'ur10'"):
        dr.run(spec)
    assert len(load_targets(dr.load_spec(tiny_spec(seeds=[5])), "train")) == 100  # ur5 for ur5
