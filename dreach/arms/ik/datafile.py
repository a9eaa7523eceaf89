"""A dataset's files: the CSV's columns and number formats, its JSON sidecar, reading one back with
every check (:func:`load_dataset`: columns, values, ids, joint limits, the sidecar's sha256) and
re-checking its rows' FK (:func:`check_dataset`); the robot a command-line name means."""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ...exceptions import DatasetError, DreachError, OutputError, RobotError
from ...files.io import (
    check_inputs,
    excerpt,
    read_input,
    read_json,
)
from ...geometry import pose_errors, pose_to_matrix
from ...spec import CHAIN_MAX_DOF, UR5_DOF, RobotSpec
from ...urdf.describe import BUILTIN, describe
from ..sim.arm import PYBULLET_MAX_LINK_INDEX, Arm

FORMAT_VERSION = 1
POSE_COLUMNS = ["x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]
FK_CHECK_POS_M = 1e-4
FK_CHECK_ROT_RAD = 1e-4
MAX_TRIES_PER_TARGET = 1000
POSE_FMT = "{:.9f}"
JOINT_FMT = "{:.9f}"
ERR_FMT = "{:.3e}"


MAX_DATASET_BYTES = 2 << 30  # 1e6 targets of a 64-joint chain fit
MAX_SIDECAR_BYTES = 1_000_000
MAX_ID = 2**53
MAX_POSITION_M = 1000.0
MIN_QUAT_NORM, MAX_QUAT_NORM = 1e-6, 1e6


def dataset_columns(n_joints: int) -> list[str]:
    """The CSV's columns, in order."""
    q = [f"q{i + 1}_deg" for i in range(n_joints)]
    return ["id", *POSE_COLUMNS, *q, "ik_pos_err_m", "ik_rot_err_rad"]


def check_dataset_outputs(outs: dict[str, Path]) -> None:
    """Before a dataset is written: each CSV and its sidecar are two files, no two outputs are one,
    and none is an input of the command (the spec itself, say); OutputError naming the option."""
    seen: dict[str, str] = {}
    for option, csv in outs.items():
        side = sidecar_path(csv)
        if os.path.realpath(side) == os.path.realpath(csv):
            raise OutputError(f"{option}: {csv}: the CSV and its JSON sidecar would be one file; "
                              "give a path ending in .csv")
        for p in (csv, side):
            key = os.path.realpath(p)
            if key in seen:
                raise OutputError(f"{option}: {p}: also written as {seen[key]}; give another path")
            seen[key] = f"{option} {p}"
        check_inputs((), [csv, side])


def sidecar_path(csv_path: str | Path) -> Path:
    """The JSON sidecar beside a dataset CSV."""
    return Path(csv_path).with_suffix(".json")


def fk_checker(arm) -> tuple[str, object]:
    """The FK used to re-check rows: pybullet for arms and chains of <= 126 joints (its
    getLinkState limit), else the chain's numpy FK (itself tested against pybullet)."""
    if not arm.description.is_chain:
        return "pybullet", arm.fk_deg
    if arm.n_joints <= PYBULLET_MAX_LINK_INDEX:

        def fk(q_deg):
            arm.set_joint_angles_deg(q_deg)
            return arm.pybullet_tool_pose()

        return "pybullet", fk
    return "numpy chain FK", arm.fk_deg


def robot_spec_for(robot: str | RobotSpec, dof: int | None = None) -> RobotSpec:
    """The RobotSpec of a command-line robot name (ur5, chain with dof, or a built-in name)."""
    if isinstance(robot, RobotSpec):
        return robot
    if robot == "ur5":
        if dof is not None and not 1 <= dof <= UR5_DOF:
            raise RobotError(f"ur5: dof {dof} is out of range; allowed: 1-{UR5_DOF}")
        return RobotSpec(kind="ur5", dof=UR5_DOF)
    if robot == "chain":
        if dof is None or not 1 <= dof <= CHAIN_MAX_DOF:
            raise RobotError(f"chain: dof {dof} is out of range; allowed: 1-{CHAIN_MAX_DOF}")
        return RobotSpec(kind="chain", dof=dof)
    if robot in BUILTIN:
        spec = RobotSpec(kind="urdf", name=robot)
        if dof is not None and not 1 <= dof <= spec.n_joints:
            raise RobotError(f"{robot}: dof {dof} is out of range; allowed: 1-{spec.n_joints}")
        return spec
    raise RobotError(f"unknown robot {robot!r}; allowed: {', '.join(BUILTIN)}, chain")


def check_args(robot: str | RobotSpec, dof: int | None, n: int) -> RobotSpec:
    """Validate robot, dof and n; return the robot's spec."""
    spec = robot_spec_for(robot, dof)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n <= 0:
        raise DreachError(f"n: must be a positive integer, got {n!r}")
    return spec


def load_dataset(path: str | Path, n_joints: int, robot: RobotSpec | str | None = None) -> pd.DataFrame:
    """Read a dataset CSV, checking columns, joint count, values, unique ids, the joint limits of
    ``robot`` (a RobotSpec or kind; default: a UR5 for 6 joints, else a chain) and the sidecar's
    sha256. Raises DatasetError (one line naming the file and the problem).
    """
    path = Path(path)
    raw = read_input(path, "dataset CSV", MAX_DATASET_BYTES, DatasetError)  # regular, bounded
    file_bytes = raw
    raw = raw.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark (spreadsheet exports)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a UTF-8 text CSV") from None
    if not raw:
        raise DatasetError(f"{path}: the file is empty")
    if not raw.endswith(b"\n"):
        raise DatasetError(f"{path}: truncated file (the last line is incomplete)")
    lines = raw.decode("utf-8", errors="replace").splitlines()
    header = lines[0].split(",")
    q_cols = [c for c in header if c.startswith("q") and c.endswith("_deg")]
    expected = dataset_columns(n_joints)
    if len(q_cols) != n_joints:
        raise DatasetError(f"{path}: {len(q_cols)} joint columns, expected {n_joints} (q1_deg..)")
    missing = [c for c in expected if c not in header]
    if missing:
        raise DatasetError(f"{path}: missing column(s) {', '.join(missing)}")
    for number, line in enumerate(lines[1:], start=2):
        if line.count(",") != len(header) - 1:
            raise DatasetError(
                f"{path}: line {number} has {line.count(',') + 1} fields, expected {len(header)}"
            )
    try:
        frame = pd.read_csv(io.BytesIO(raw), dtype=np.float64)
    except (ValueError, pd.errors.ParserError) as exc:
        raise DatasetError(f"{path}: unparsable rows ({str(exc).splitlines()[0]})") from None
    bad = frame.columns[frame.isna().any()].tolist()
    if bad:
        row = int(np.flatnonzero(frame[bad[0]].isna().to_numpy())[0]) + 2
        raise DatasetError(f"{path}: NaN or empty value in column {bad[0]} (line {row})")
    if not np.all(np.isfinite(frame.to_numpy())):
        raise DatasetError(f"{path}: infinite value in the data")
    ids = frame["id"].to_numpy()
    if not np.array_equal(ids, np.round(ids)):
        raise DatasetError(f"{path}: column id holds non-integer values")
    big = np.abs(ids) > MAX_ID
    if big.any():
        row = int(np.flatnonzero(big)[0])
        raise DatasetError(f"{path}: id on line {row + 2} is beyond {MAX_ID} (2**53, the largest "
                           "integer a CSV number keeps exactly)")
    xyz = frame[POSE_COLUMNS[:3]].to_numpy()
    far = np.abs(xyz) > MAX_POSITION_M
    if far.any():
        row, col = (int(x[0]) for x in np.nonzero(far))
        raise DatasetError(f"{path}: {POSE_COLUMNS[col]} on line {row + 2} is beyond "
                           f"{MAX_POSITION_M:g} m; allowed: -{MAX_POSITION_M:g} to {MAX_POSITION_M:g}")
    norms = np.linalg.norm(frame[POSE_COLUMNS[3:]].to_numpy(), axis=1)
    flat = ~(norms > MIN_QUAT_NORM) | (norms > MAX_QUAT_NORM)
    if flat.any():
        row = int(np.flatnonzero(flat)[0])
        raise DatasetError(f"{path}: the quaternion (quat_x..quat_w) on line {row + 2} has norm "
                           f"{norms[row]:.3g}; a rotation needs a norm from {MIN_QUAT_NORM} to "
                           f"{MAX_QUAT_NORM:g} (normalised when read)")
    frame["id"] = ids.astype(np.int64)
    dup = frame["id"].duplicated().to_numpy()
    if dup.any():
        row = int(np.flatnonzero(dup)[0])
        raise DatasetError(f"{path}: id {int(frame['id'].iloc[row])} appears twice (line {row + 2}); "
                           "ids must be unique")
    side = sidecar_path(path)
    if not side.exists():
        raise DatasetError(f"{path}: JSON sidecar {side.name} not found")
    meta = read_json(side, "JSON sidecar", MAX_SIDECAR_BYTES, DatasetError)
    want = meta.get("sha256") if isinstance(meta, dict) else None
    if not isinstance(want, str):
        raise DatasetError(f"{side}: damaged JSON sidecar (no sha256)")
    if hashlib.sha256(file_bytes).hexdigest() != want:
        raise DatasetError(f"{path}: sha256 does not match its JSON sidecar {side.name}")
    named = meta.get("robot") if isinstance(meta, dict) else None
    given = robot is not None
    if robot is None:  # the robot the sidecar names, else the UR5 (6 joints) or a chain
        robot = named if named in BUILTIN else ("ur5" if n_joints == UR5_DOF else "chain")
    desc = describe(robot_spec_for(robot, n_joints if robot == "chain" else None))
    if given and named is not None and named != desc.name:
        # its targets were solved for another arm: its IK angles would not reach them on this one
        raise DatasetError(f"{side}: robot {excerpt(named)}; this spec's robot is {desc.name!r}: a "
                           f"dataset's targets are solved for one arm; give a dataset of "
                           f"{desc.name} (dreach gen-dataset --spec SPEC writes one)")
    lower, upper = desc.lower_deg[:n_joints], desc.upper_deg[:n_joints]
    q = frame[[f"q{i + 1}_deg" for i in range(n_joints)]].to_numpy()
    out = (q < lower - 1e-9) | (q > upper + 1e-9)
    if out.any():
        row, j = (int(x[0]) for x in np.nonzero(out))
        raise DatasetError(f"{path}: q{j + 1}_deg = {q[row, j]} on line {row + 2} is outside the "
                           f"{desc.name} joint limits [{lower[j]}, {upper[j]}] deg")
    goal = meta.get("goal", "pose") if isinstance(meta, dict) else "pose"
    if goal not in ("pose", "position"):
        raise DatasetError(f"{side}: goal {goal!r}; allowed: pose, position")
    frame.attrs["goal"] = goal  # read by TargetSet.from_frame (position_only)
    return frame


def sidecar_robot(csv_path: str | Path) -> tuple[str, int | None] | None:
    """(robot name, chain joints or None) that a dataset's sidecar names; None without a
    readable one (the loader then reports what is wrong)."""
    try:
        meta = read_json(sidecar_path(csv_path), "dataset sidecar", MAX_SIDECAR_BYTES, DatasetError)
    except DreachError:
        return None
    name = meta.get("robot") if isinstance(meta, dict) else None
    if not isinstance(name, str):
        return None
    if name == "chain":
        n = meta.get("n_joints")
        return (name, n) if isinstance(n, int) and not isinstance(n, bool) else None
    return name, None


def check_dataset(path: str | Path, robot: str | RobotSpec | None = None, dof: int | None = None) -> dict:
    """Load a dataset and re-check every row with the Arm's FK (pybullet for the UR5);
    ``robot`` (and a chain's ``dof``) default to the ones its sidecar names, else the UR5.

    Raises DatasetError for a damaged file or a row whose FK misses its pose by more than
    1e-4 m / 1e-4 rad; returns rows and the largest FK discrepancies.
    """
    if robot is None:
        robot, side_dof = sidecar_robot(path) or ("ur5", None)
        dof = side_dof if dof is None else dof
    robot_spec = check_args(robot, dof, 1)
    n_joints = robot_spec.n_joints
    frame = load_dataset(path, n_joints, robot_spec)
    q = frame[[f"q{i + 1}_deg" for i in range(n_joints)]].to_numpy()
    poses = frame[POSE_COLUMNS].to_numpy()
    worst_pos = worst_rot = 0.0
    with Arm(robot_spec) as arm:
        fk_by, fk = fk_checker(arm)
        for row_id, q_row, pose in zip(frame["id"], q, poses, strict=True):
            fk_pos, fk_quat = fk(q_row)
            fp, fr = pose_errors(
                pose_to_matrix(pose[:3], pose[3:]), pose_to_matrix(fk_pos, fk_quat)
            )
            if fp > FK_CHECK_POS_M or fr > FK_CHECK_ROT_RAD:
                raise DatasetError(
                    f"{path}: row id {row_id}: FK of its joint angles misses its pose by "
                    f"{fp:.2e} m / {fr:.2e} rad "
                    f"(allowed {FK_CHECK_POS_M} m / {FK_CHECK_ROT_RAD} rad)"
                )
            worst_pos, worst_rot = max(worst_pos, fp), max(worst_rot, fr)
    return {"csv": str(path), "rows": len(frame), "max_fk_pos_err_m": worst_pos,
            "max_fk_rot_err_rad": worst_rot, "fk_by": fk_by}  # fmt: skip
