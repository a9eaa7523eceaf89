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

The files' format and reading them back are :mod:`.datafile`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ...exceptions import DatasetError, DreachError, OutputError
from ...files.io import (
    atomic_open,
    ensure_writable_dir,
    package_versions,
    sha256_file,
    write_json_atomic,
)
from ...geometry import matrix_to_quat_xyzw, pose_errors, pose_to_matrix, rpy_to_matrix
from ...spec import DatasetSpec, ExperimentSpec, RobotSpec
from ...urdf.describe import describe
from ...urdf.robot import Robot
from ..sim.arm import Arm
from ..sim.chain import chain_fk_matrix
from .datafile import (
    ERR_FMT,
    FK_CHECK_POS_M,
    FK_CHECK_ROT_RAD,
    FORMAT_VERSION,
    JOINT_FMT,
    MAX_TRIES_PER_TARGET,
    POSE_COLUMNS,
    POSE_FMT,
    check_args,
    check_dataset_outputs,
    dataset_columns,
    fk_checker,
    load_dataset,
    sidecar_path,
)
from .solver import load_robot_model, solve_ik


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


def _pose_key(t: np.ndarray) -> tuple[str, ...]:
    """The pose as written in the CSV (used to keep train and test disjoint)."""
    return tuple(POSE_FMT.format(v) for v in (*t[:3, 3], *matrix_to_quat_xyzw(t[:3, :3])))


def _section_of(dataset: DatasetSpec, out: Path) -> dict:
    """The dataset section as a sidecar records it: its splits only if ``out`` is one of them."""
    data = dataset.model_dump(mode="json")
    paths = {os.path.realpath(getattr(dataset, s).path) for s in ("train", "test")}
    if os.path.realpath(out) not in paths:
        data.pop("train", None)
        data.pop("test", None)
    return data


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
    robot_spec = check_args(robot, dof, n)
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
        fk_by, fk = fk_checker(arm)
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
        # the section that made it; a file made alone (gen-dataset --out) is neither of its splits
        "dataset_spec": {**_section_of(dataset, out),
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


