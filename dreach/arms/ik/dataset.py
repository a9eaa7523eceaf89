"""Target datasets: sampled tool poses kept only with a valid IK solution, written as CSV + JSON.

UR5 (paper section IV-A): x, y, z uniform in ``position_box_m``; orientation ``paper`` =
roll, pitch, yaw uniform in +-``orientation_range_rad`` (R = Rz(yaw) Ry(pitch) Rx(roll)) or
``so3`` = uniform rotations; each pose is kept when :func:`~dreach.arms.ik.solver.solve_ik` meets
the spec's tolerances. The IK restarts of sampled pose i draw from
``default_rng([seed, i])``, so the same seed gives the same rows, whatever the machine load.

Other arms with 6 or more joints: the same, with the box from the robot's sampled FK workspace
(:meth:`dreach.urdf.robot.Robot.reach`, unless the spec sets ``position_box_m``), the ``paper``
orientation drawn around the tool's orientation at the home pose (R = R_rpy R_home), IK seeded
from the home pose and moved toward it (:func:`~dreach.arms.ik.solver.toward_home`: whole turns taken
out, and for redundant arms the self-motion followed toward home within the limits). Arms with
fewer than 6 joints reach almost no sampled 6-D pose, so for them a joint configuration is drawn
uniformly within the limits and its FK pose is solved by the same IK from home.

Chain: 6-D box poses make little sense for a redundant chain, so joint configurations are
drawn uniformly within the limits and their FK is recorded (IK errors are then 0).

``goal: position`` (``gen-dataset --goal position``): the same draws, each solved for its
position only (orientation free); the row keeps the goal position and the orientation the IK
found (``ik_rot_err_rad`` 0), the sidecar says ``goal: position`` and train and test are disjoint
in position. Pose datasets, their CSV and sidecar, are unchanged.

Every kept row is cross-checked with pybullet's FK (:class:`~dreach.arms.sim.arm.Arm`, an
implementation independent of pinocchio; chains above 126 joints: the numpy chain FK, as
pybullet cannot read those links); rows off by more than 1e-4 m / 1e-4 rad are rejected and
counted. The JSON sidecar holds everything except run-time figures (the returned
dict adds ``wall_s`` and solve times), so CSV and JSON both reproduce byte for byte.

One module because it holds one file format: the columns, number formats and sidecar fields that
:func:`generate_dataset` writes are the ones :func:`load_dataset` and :func:`check_dataset` check.
"""

from __future__ import annotations

import hashlib
import io
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ...exceptions import DatasetError, DreachError, OutputError, RobotError
from ...files.io import (
    atomic_open,
    check_inputs,
    ensure_writable_dir,
    excerpt,
    package_versions,
    read_input,
    read_json,
    sha256_file,
    write_json_atomic,
)
from ...geometry import matrix_to_quat_xyzw, pose_errors, pose_to_matrix, rpy_to_matrix
from ...spec import CHAIN_MAX_DOF, UR5_DOF, DatasetSpec, ExperimentSpec, RobotSpec
from ...urdf.describe import BUILTIN, describe
from ...urdf.robot import Robot
from ..sim.arm import PYBULLET_MAX_LINK_INDEX, Arm
from ..sim.chain import chain_fk_matrix
from .solver import load_robot_model, solve_ik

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


def dataset_box_m(robot: Robot, dataset: DatasetSpec) -> np.ndarray:
    """The position box (3, 2) in m: the spec's ``position_box_m`` if set, else the robot's
    default (:meth:`dreach.urdf.robot.Robot.reach`; the UR5's is the paper's [-0.6, 0.6] m)."""
    if dataset.position_box_m is not None:
        return np.array([dataset.position_box_m] * 3, dtype=float)
    return robot.reach()["box_m"]


def _sample_pose(rng: np.random.Generator, dataset: DatasetSpec, box: np.ndarray | None = None,
                 centre: np.ndarray | None = None) -> np.ndarray:
    """One 4x4 target pose drawn as the paper does (or with a uniform rotation for so3).

    ``box`` (3, 2) per-axis bounds (default: ``position_box_m`` for x, y, z); ``centre`` the
    rotation the paper's roll, pitch, yaw perturb (default: the identity, the paper's)."""
    if box is None:  # the UR5's draw (x, y, z in one range), kept for its committed datasets
        lo, hi = (-0.6, 0.6) if dataset.position_box_m is None else dataset.position_box_m
        pos = rng.uniform(lo, hi, 3)
    else:
        pos = rng.uniform(box[:, 0], box[:, 1])
    if dataset.orientation == "paper":
        a = dataset.orientation_range_rad
        rot = rpy_to_matrix(*rng.uniform(-a, a, 3))
        if centre is not None:
            rot = rot @ centre
    else:
        quat = rng.standard_normal(4)
        rot = pose_to_matrix(np.zeros(3), quat)[:3, :3]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, pos
    return out


def _sampling_text(robot: Robot, dataset: DatasetSpec) -> str:
    """How the targets were drawn, for the sidecar."""
    if robot.is_chain:
        return "joint-space uniform within limits, FK recorded"
    if robot.n_joints < 6:
        return "joint-space uniform within limits, FK pose solved by IK from home"
    box = dataset_box_m(robot, dataset).tolist()
    if robot.paper_box or dataset.position_box_m is not None:
        text = f"position uniform in {box[0]} m, orientation {dataset.orientation}"
    else:
        text = f"position uniform in x {list(box[0])}, y {list(box[1])}, z {list(box[2])} m, " \
               f"orientation {dataset.orientation}"
    if dataset.orientation == "paper":
        text += f" (roll, pitch, yaw in +-{dataset.orientation_range_rad} rad"
        text += ")" if robot.paper_box else " about the home tool orientation)"
    return text


def _fk_checker(arm) -> tuple[str, object]:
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


def _check_args(robot: str | RobotSpec, dof: int | None, n: int) -> RobotSpec:
    """Validate robot, dof and n; return the robot's spec."""
    spec = robot_spec_for(robot, dof)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n <= 0:
        raise DreachError(f"n: must be a positive integer, got {n!r}")
    return spec


def _pose_key(t: np.ndarray) -> tuple[str, ...]:
    """The pose as written in the CSV (used to keep train and test disjoint)."""
    return tuple(POSE_FMT.format(v) for v in (*t[:3, 3], *matrix_to_quat_xyzw(t[:3, :3])))


def generate_dataset(
    robot: str | RobotSpec,
    dof: int | None,
    n: int,
    seed: int,
    out: Path,
    dataset: DatasetSpec,
    exclude: set[tuple[str, ...]] | None = None,
    force: bool = False,
) -> dict:
    """Sample ``n`` targets, write ``out`` (CSV) and its JSON sidecar; return the sidecar dict.

    ``exclude`` holds pose keys (see :func:`_pose_key`) that must not appear (the other split).
    Unreachable poses are rejected and counted, never raised. Bad arguments (RobotError,
    DreachError) and an unwritable path (OutputError) are reported before any work; the CSV
    and JSON are written atomically, so a failure leaves no partial file.
    """
    t0 = time.perf_counter()
    robot_spec = _check_args(robot, dof, n)
    desc = describe(robot_spec)
    n_joints = desc.n_joints
    out = Path(out)
    if out.is_dir():
        raise OutputError(f"{out}: is a directory, expected a CSV path")
    check_dataset_outputs({"--out": out})
    if not force:
        for p in (out, sidecar_path(out)):
            if p.exists():
                raise OutputError(f"{p}: exists; datasets are never replaced silently (pass --force "
                                  "to regenerate it, or give another path)")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise DreachError(f"seed: must be an integer >= 0, got {seed!r}")
    ensure_writable_dir(out.parent if str(out.parent) else Path("."))
    exclude = exclude or set()
    rng = np.random.default_rng(seed)
    ik = dataset.ik
    model = None if desc.is_chain else load_robot_model(desc)
    box = None if desc.paper_box or dataset.position_box_m is not None else dataset_box_m(desc, dataset)
    centre = None if desc.paper_box else desc.home_tool_matrix()[:3, :3]
    # the UR5 keeps the solver call its committed datasets were made with
    seed_kw = {} if desc.paper_box else {"q_seed_deg": desc.home_deg, "nearest_home": True}
    position_goal = dataset.goal == "position"  # solve the sampled position, orientation free
    if position_goal:  # splits are then disjoint in position
        exclude = {k[:3] for k in exclude}
    rows: list[str] = []
    tried = rejected = fk_rejected = duplicates = 0
    iters, restarts, solve_ms = [], [], []
    max_fk_pos = max_fk_rot = max_ik_pos = max_ik_rot = 0.0
    keys: set[tuple[str, ...]] = set()
    lower = upper = None
    with Arm(robot_spec) as arm:
        lower, upper = arm.lower_deg, arm.upper_deg
        fk_by, fk = _fk_checker(arm)
        while len(rows) < n:
            if tried >= MAX_TRIES_PER_TARGET * n:
                raise DatasetError(
                    f"{out}: kept only {len(rows)} of {n} targets after {tried} tries "
                    "(box unreachable? widen the tolerances or change position_box_m)"
                )
            i_try = tried
            tried += 1
            if desc.is_chain:
                q_deg = rng.uniform(lower, upper)
                target = chain_fk_matrix(q_deg)
                pos_err = rot_err = 0.0
            else:
                if n_joints < 6:
                    target = model.fk(rng.uniform(lower, upper))
                else:
                    target = _sample_pose(rng, dataset, box, centre)
                res = solve_ik(
                    model, target[:3, 3] if position_goal else target, pos_tol_m=ik.pos_tol_m,
                    rot_tol_rad=ik.rot_tol_rad, restarts=ik.restarts, max_iters=ik.max_iters,
                    rng=np.random.default_rng([seed, i_try]), **seed_kw,
                )  # fmt: skip
                solve_ms.append(res.time_ms)
                if not res.converged:
                    rejected += 1
                    continue
                iters.append(res.iterations)
                restarts.append(res.restarts_used)
                q_deg, pos_err, rot_err = res.q_deg, res.pos_err_m, res.rot_err_rad
                if position_goal:  # the row: the goal position, the orientation the IK found
                    target = target.copy()
                    target[:3, :3] = model.fk(q_deg)[:3, :3]
                    rot_err = pose_errors(target, model.fk(q_deg))[1]
            key = _pose_key(target)
            seen_key = key[:3] if position_goal else key
            if seen_key in exclude or seen_key in keys:
                duplicates += 1
                rejected += 1
                continue
            fk_pos, fk_quat = fk(q_deg)
            fp, fr = pose_errors(target, pose_to_matrix(fk_pos, fk_quat))
            if fp > FK_CHECK_POS_M or fr > FK_CHECK_ROT_RAD:
                fk_rejected += 1
                rejected += 1
                continue
            max_fk_pos, max_fk_rot = max(max_fk_pos, fp), max(max_fk_rot, fr)
            max_ik_pos, max_ik_rot = max(max_ik_pos, pos_err), max(max_ik_rot, rot_err)
            keys.add(seen_key)
            fields = [str(len(rows)), *key, *(JOINT_FMT.format(v) for v in q_deg)]
            fields += [ERR_FMT.format(pos_err), ERR_FMT.format(rot_err)]
            rows.append(",".join(fields))
    with atomic_open(out, "w") as handle:
        handle.write(",".join(dataset_columns(n_joints)) + "\n")
        handle.write("\n".join(rows) + "\n")
    meta = {
        "format_version": FORMAT_VERSION,
        "csv": str(out),
        "sha256": sha256_file(out),
        "robot": desc.name,
        "dof": dof,
        "n_joints": n_joints,
        "seed": seed,
        "n": n,
        "tried": tried,
        "kept": len(rows),
        "rejected": rejected,
        "rejected_duplicates": duplicates,
        "rejected_fk_check": fk_rejected,
        "sampling": _sampling_text(desc, dataset),
        "dataset_spec": {**dataset.model_dump(mode="json"),
                         "position_box_m": dataset_box_m(desc, dataset).tolist()
                         if box is not None else list(dataset_box_m(desc, dataset)[0])},
        "joint_lower_deg": [float(v) for v in lower],
        "joint_upper_deg": [float(v) for v in upper],
        "solver": {
            "method": "none (FK)" if desc.is_chain else "dls (numba) on placo/pinocchio model"
            + ("" if desc.paper_box else ", seeded from home, moved toward home"),
            "mean_iterations": float(np.mean(iters)) if iters else 0.0,
            "mean_restarts": float(np.mean(restarts)) if restarts else 0.0,
            "max_restarts": int(max(restarts)) if restarts else 0,
            "max_ik_pos_err_m": max_ik_pos,
            "max_ik_rot_err_rad": max_ik_rot,
        },
        "fk_check": {
            "by": fk_by,
            "max_pos_err_m": max_fk_pos,
            "max_rot_err_rad": max_fk_rot,
            "tol_pos_m": FK_CHECK_POS_M,
            "tol_rot_rad": FK_CHECK_ROT_RAD,
        },
        "versions": package_versions("dreach", "placo", "pin", "pybullet", "numpy", "numba"),
    }
    if not desc.paper_box:  # (the UR5's committed sidecars predate these keys)
        meta["robot_frames"] = {"source": desc.source, "base_link": desc.base_link,
                                "tool_link": desc.tool_link, "joints": list(desc.joint_names)}
    if position_goal:  # (pose datasets keep the sidecar they always had)
        meta["goal"] = "position"
        meta["goal_note"] = ("targets solved for the position only: the quaternion columns hold the "
                             "orientation the IK found, so an orientation error against them is not "
                             "meaningful (TargetSet.position_only)")
        if not desc.is_chain:
            meta["solver"]["method"] += ", position goal (orientation free)"
    write_json_atomic(sidecar_path(out), meta)
    return {
        **meta,
        "wall_s": time.perf_counter() - t0,
        "mean_solve_ms": float(np.mean(solve_ms)) if solve_ms else 0.0,
    }


def generate_spec_datasets(spec: ExperimentSpec, force: bool = False,
                           only_missing: bool = False) -> list[dict]:
    """Write a spec's train and test sets (train first; test drops any pose in train).

    Refuses (OutputError) to replace an existing split unless ``force``; ``only_missing`` writes
    just the splits whose CSV does not exist (the new one still avoids the other's poses).
    """
    ds, robot = spec.dataset, spec.robot
    dof = robot.dof
    paths = {"train": Path(ds.train.path), "test": Path(ds.test.path)}
    todo = [s for s in paths if not (only_missing and paths[s].exists())]
    check_dataset_outputs({f"dataset.{split}.path": paths[split] for split in todo})
    if not force:
        for split in todo:
            for p in (paths[split], sidecar_path(paths[split])):
                if p.exists():
                    raise OutputError(f"{p}: dataset.{split}.path exists; datasets are never "
                                      "replaced silently (pass --force to regenerate both splits)")
    metas = []

    def poses_of(split: str) -> set[tuple[str, ...]]:
        frame = load_dataset(paths[split], robot.n_joints, robot)
        return {tuple(POSE_FMT.format(v) for v in row) for row in frame[POSE_COLUMNS].to_numpy()}

    for split in todo:
        if split == "test":
            exclude = poses_of("train") if paths["train"].exists() else None
        else:  # a train set made beside an existing test set avoids its poses too
            exclude = poses_of("test") if "test" not in todo and paths["test"].exists() else None
        sp = getattr(ds, split)
        metas.append(generate_dataset(robot, dof, sp.n, sp.seed, paths[split], ds,
                                      exclude=exclude, force=True))
    return metas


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


def check_dataset(path: str | Path, robot: str | RobotSpec = "ur5", dof: int | None = None) -> dict:
    """Load a dataset and re-check every row with the Arm's FK (pybullet for the UR5).

    Raises DatasetError for a damaged file or a row whose FK misses its pose by more than
    1e-4 m / 1e-4 rad; returns rows and the largest FK discrepancies.
    """
    robot_spec = _check_args(robot, dof, 1)
    n_joints = robot_spec.n_joints
    frame = load_dataset(path, n_joints, robot_spec)
    q = frame[[f"q{i + 1}_deg" for i in range(n_joints)]].to_numpy()
    poses = frame[POSE_COLUMNS].to_numpy()
    worst_pos = worst_rot = 0.0
    with Arm(robot_spec) as arm:
        fk_by, fk = _fk_checker(arm)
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
