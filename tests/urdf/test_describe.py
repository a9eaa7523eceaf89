"""Robot descriptions: every built-in arm loads, three FKs agree, limits are the URDF's, a 50-pose
dataset is valid, a user's URDF (package:// meshes) works, and each bad URDF is one line, exit 2."""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from dreach.arms.ik.datafile import check_dataset, load_dataset
from dreach.arms.ik.dataset import generate_dataset
from dreach.arms.ik.solver import load_robot_model
from dreach.arms.sim import Arm
from dreach.cli import main
from dreach.exceptions import RobotError
from dreach.geometry import pose_errors, pose_to_matrix
from dreach.spec import DatasetSpec, RobotSpec
from dreach.urdf.describe import BUILTIN, builtin_robot, robots_table
from dreach.urdf.files import robot_data_share
from dreach.urdf.read import load_urdf_robot

NAMES = list(BUILTIN)
PB_PLACO_TOL_M = 1e-6  # pybullet keeps poses in float32-ish precision (measured worst ~6e-8 m)
PB_PLACO_TOL_RAD = 1e-5
XML_TOL = 1e-9  # the numpy FK read from the XML against pinocchio: both float64


def _urdf_path(name: str) -> Path:
    return robot_data_share() / "example-robot-data" / "robots" / BUILTIN[name].urdf


def _urdf_limits_deg(name: str) -> dict[str, tuple[float, float, float]]:
    """(lower, upper, velocity) of every joint with a <limit>, read here from the original file."""
    out = {}
    for j in ET.parse(_urdf_path(name)).getroot().findall("joint"):
        lim = j.find("limit")
        if lim is not None and j.get("type") in ("revolute", "continuous"):
            out[j.get("name")] = (math.degrees(float(lim.get("lower"))), math.degrees(float(lim.get("upper"))),
                                  math.degrees(float(lim.get("velocity"))))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_builtin_robot_loads_and_fks_agree(name: str) -> None:
    """pybullet, placo (pinocchio) and the XML's numpy FK give the same tool pose at 30 random
    configurations within the limits (pybullet <= 1e-6 m / 1e-5 rad, numpy <= 1e-9)."""
    spec = RobotSpec(kind="urdf", name=name)
    robot = builtin_robot(name)
    model = load_robot_model(robot)
    assert spec.n_joints == spec.dof == robot.n_joints == model.n_joints == len(robot.joint_names)
    assert list(model.joint_names) == list(robot.joint_names)
    rng = np.random.default_rng(7)
    with Arm(spec) as arm:
        assert arm.n_joints == robot.n_joints
        np.testing.assert_array_equal(arm.reset(), robot.home_deg)
        for _ in range(30):
            q = rng.uniform(robot.lower_deg, robot.upper_deg)
            t_placo = model.fk(q)
            pos, quat = arm.fk_deg(q)
            fp, fr = pose_errors(t_placo, pose_to_matrix(pos, quat))
            assert fp <= PB_PLACO_TOL_M and fr <= PB_PLACO_TOL_RAD, (name, fp, fr)
            np.testing.assert_allclose(robot.fk_matrix(q), t_placo, atol=XML_TOL)


@pytest.mark.parametrize("name", [n for n in NAMES if n != "ur5"])
def test_limits_are_the_urdf_ones(name: str) -> None:
    """Position and speed limits equal the URDF's (continuous joints: +-360 deg); home within them."""
    robot = builtin_robot(name)
    urdf = _urdf_limits_deg(name)
    for j, lo, hi, v in zip(robot.joint_names, robot.lower_deg, robot.upper_deg, robot.speed_limit_deg_s,
                            strict=True):
        assert (lo, hi, v) == pytest.approx(urdf[j], abs=1e-9), j
    assert np.all(robot.home_deg >= robot.lower_deg) and np.all(robot.home_deg <= robot.upper_deg)


def test_ur5_keeps_documented_limits_and_paper_box() -> None:
    robot = builtin_robot("ur5")
    np.testing.assert_array_equal(robot.upper_deg, [360, 360, 180, 360, 360, 360])
    np.testing.assert_array_equal(robot.speed_limit_deg_s, 180.0)
    np.testing.assert_array_equal(robot.reach()["box_m"], [[-0.6, 0.6]] * 3)


def test_panda_tool_frame_and_ready_pose() -> None:
    """The Panda's tool is panda_hand_tcp: 0.1034 m past the hand, which sits 0.107 m past link7;
    at the 'ready' pose the TCP points straight down."""
    robot = builtin_robot("panda")
    assert robot.tool_link == "panda_hand_tcp" and robot.base_link == "panda_link0"
    t = robot.home_tool_matrix()
    np.testing.assert_allclose(t[:3, 2], [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(robot.tool_origin[:3, 3]), 0.107 + 0.1034, atol=1e-9)


@pytest.mark.parametrize("name", [n for n in NAMES if n != "ur5"])
def test_fifty_pose_dataset_is_valid(name: str, tmp_path: Path) -> None:
    """50 poses: every row's angles within the limits, its pose reproduced by pybullet FK within
    1e-4 (check_dataset), by placo within the IK tolerance, positions inside the robot's box."""
    out = tmp_path / f"{name}.csv"
    meta = generate_dataset(name, None, 50, 3, out, DatasetSpec())
    assert meta["kept"] == 50 and meta["fk_check"]["by"] == "pybullet"
    res = check_dataset(out, robot=name)
    assert res["rows"] == 50 and res["max_fk_pos_err_m"] < 1e-4
    robot = builtin_robot(name)
    frame = load_dataset(out, robot.n_joints)
    q = frame[[f"q{i + 1}_deg" for i in range(robot.n_joints)]].to_numpy()
    assert np.all(q >= robot.lower_deg - 1e-9) and np.all(q <= robot.upper_deg + 1e-9)
    model = load_robot_model(robot)
    for row, qi in zip(frame[["x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(), q,
                       strict=True):
        fp, fr = pose_errors(pose_to_matrix(row[:3], row[3:]), model.fk(qi))
        assert fp < 1e-5 + 1e-8 and fr < 1e-5 + 1e-8  # the IK tolerance (+ the CSV's 9 decimals)
    if robot.n_joints >= 6:
        box = robot.reach()["box_m"]
        pos = frame[["x_m", "y_m", "z_m"]].to_numpy()
        assert np.all(pos >= box[:, 0]) and np.all(pos <= box[:, 1])


def test_redundant_solutions_are_stationary_toward_home(tmp_path: Path) -> None:
    """Panda dataset rows are stationary points of |q - home| on the pose's self-motion: the
    null-space part of (q - home) vanishes (<= 1e-6 rad) for rows away from the joint limits."""
    from dreach.arms.ik.kernel import _fk_jac

    out = tmp_path / "panda.csv"
    generate_dataset("panda", None, 30, 5, out, DatasetSpec())
    m = load_robot_model("panda")
    frame = load_dataset(out, 7)
    checked = 0
    for q in frame[[f"q{i + 1}_deg" for i in range(7)]].to_numpy():
        if np.min(np.minimum(q - m.lower_deg, m.upper_deg - q)) < 1.0:
            continue
        rot, pos, jac, sc = np.empty((3, 3)), np.empty(3), np.empty((6, 7)), np.empty((7, 6))
        _fk_jac(np.deg2rad(q), m.place_r, m.place_p, m.axes, m.tool_r, m.tool_p, rot, pos, jac, sc)
        null = np.eye(7) - np.linalg.pinv(jac) @ jac
        assert np.linalg.norm(null @ np.deg2rad(q - m.home_deg)) < 1e-6
        checked += 1
    assert checked >= 15, checked


def test_robots_table_lists_every_builtin() -> None:
    rows = {r["name"]: r for r in robots_table()}
    assert list(rows) == NAMES
    assert (rows["panda"]["dof"], rows["so100"]["dof"], rows["kinova"]["dof"]) == (7, 5, 6)
    assert rows["z1"]["tool_link"] == "gripperStator"
    assert 0.8 < rows["ur5"]["reach_m"] < 1.0 and 1.2 < rows["ur10"]["reach_m"] < 1.45


# ------------------------------------------------------------------------------- a user's URDF
_LINK = '<link name="{n}"><visual><geometry><mesh filename="{mesh}"/></geometry></visual>' \
        '<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>' \
        '</inertial></link>'


def _joint(name: str, parent: str, child: str, kind: str = "revolute", axis: str = "0 0 1",
           z: float = 0.2) -> str:
    lim = '<limit lower="-2" upper="2" effort="10" velocity="2"/>' if kind in ("revolute", "prismatic") else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {z}" rpy="0 0 0"/><axis xyz="{axis}"/>{lim}</joint>')


def _user_urdf(tmp_path: Path, extra: str = "", j2_kind: str = "revolute") -> Path:
    """A 3-joint arm with a finger branch, in tmp/my_arm/urdf, meshes at package://my_arm/meshes."""
    pkg = tmp_path / "my_arm"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    (pkg / "meshes" / "box.obj").write_text(
        "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    mesh = "package://my_arm/meshes/box.obj"
    links = "".join(_LINK.format(n=n, mesh=mesh) for n in ("base", "l1", "l2", "l3", "tip", "finger"))
    joints = (_joint("j1", "base", "l1", z=0.1) + _joint("j2", "l1", "l2", j2_kind, axis="0 1 0")
              + _joint("j3", "l2", "l3", axis="0 -1 0") + _joint("tip_fixed", "l3", "tip", "fixed")
              + _joint("finger", "l2", "finger", axis="1 0 0"))
    path = pkg / "urdf" / "arm.urdf"
    path.write_text(f'<?xml version="1.0"?><robot name="my_arm">{links}{joints}{extra}</robot>')
    return path


def test_user_urdf_with_package_meshes(tmp_path: Path) -> None:
    """package:// meshes resolve to the files; the arm loads in pybullet and placo, FKs agree,
    and the branch joint (finger) is not driven."""
    path = _user_urdf(tmp_path)
    spec = RobotSpec(kind="urdf", path=str(path), tool_link="tip")
    robot = load_urdf_robot(path, "tip")
    assert robot.joint_names == ("j1", "j2", "j3") and spec.dof == 3
    text = robot.urdf_path.read_text()
    assert "package://" not in text and str((tmp_path / "my_arm" / "meshes" / "box.obj").resolve()) in text
    model = load_robot_model(robot)
    rng = np.random.default_rng(0)
    with Arm(spec) as arm:
        for _ in range(10):
            q = rng.uniform(robot.lower_deg, robot.upper_deg)
            fp, fr = pose_errors(model.fk(q), pose_to_matrix(*arm.fk_deg(q)))
            assert fp <= PB_PLACO_TOL_M and fr <= PB_PLACO_TOL_RAD


def _run(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["dreach", *args])
    with pytest.raises(SystemExit) as stop:
        main()
    code = stop.value.code
    return (0 if code is None else int(code)), capsys.readouterr().err


@pytest.mark.parametrize(
    ("case", "words"),
    [
        ("not_xml", ["arm.urdf", "not a loadable URDF"]),
        ("missing_file", ["URDF file not found"]),
        ("unknown_link", ["unknown link 'hand'", "tool_link"]),
        ("prismatic", ["joint j2", "prismatic", "allowed: revolute, continuous"]),
        ("branch", ["joint finger is on a branch", "between base and tip"]),
        ("missing_joint", ["j3", "missing from joints"]),
        ("missing_mesh", ["package://my_arm/meshes/gone.obj not found"]),
        ("no_tool_link", ["needs tool_link"]),
        ("huge_limits", ["joint j1 limit lower: -1e+308; allowed: within ±1000 (rad"]),
    ],
)
def test_bad_urdf_is_one_line_exit_2(monkeypatch, capsys, tmp_path: Path, case: str, words: list[str]) -> None:
    """Each bad URDF (or robot section) gives one line on stderr naming the spec, robot and problem."""
    path = _user_urdf(tmp_path, j2_kind="prismatic" if case == "prismatic" else "revolute",
                      extra='<link name="gone"><visual><geometry><mesh filename="package://my_arm/meshes/'
                            'gone.obj"/></geometry></visual></link>' + _joint("g", "tip", "gone", "fixed")
                      if case == "missing_mesh" else "")
    robot = {"kind": "urdf", "path": str(path), "tool_link": "tip"}
    if case == "not_xml":
        path.write_text("<robot><link name='a'></robot")
    elif case == "missing_file":
        robot["path"] = str(tmp_path / "nowhere.urdf")
    elif case == "unknown_link":
        robot["tool_link"] = "hand"
    elif case == "branch":
        robot["joints"] = ["j1", "j2", "j3", "finger"]
    elif case == "missing_joint":
        robot["joints"] = ["j1", "j2"]
    elif case == "no_tool_link":
        del robot["tool_link"]
    elif case == "huge_limits":  # an OverflowError once, in degrees
        path.write_text(path.read_text().replace('lower="-2" upper="2"', 'lower="-1e308" upper="1e308"'))
    import yaml

    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"robot": robot}))
    code, err = _run(monkeypatch, capsys, "validate", str(spec))
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert f"{spec}: robot" in err
    for w in words:
        assert w in err, err


def test_builtin_name_errors(monkeypatch, capsys, tmp_path: Path) -> None:
    """An unknown built-in name and a dof beyond the arm's joints are one-line spec errors."""
    import yaml

    for robot, words in [({"kind": "urdf", "name": "kuka"}, ["unknown robot 'kuka'", "panda"]),
                         ({"kind": "urdf", "name": "so100", "dof": 6}, ["dof 6", "1-5"]),
                         ({"kind": "ur5", "name": "panda"}, ["name is only for kind: urdf"])]:
        spec = tmp_path / "spec.yaml"
        spec.write_text(yaml.safe_dump({"robot": robot}))
        code, err = _run(monkeypatch, capsys, "validate", str(spec))
        assert code == 2 and err.count("\n") == 1, err
        for w in words:
            assert w in err, err


def test_loop_in_urdf_is_robot_error(tmp_path: Path) -> None:
    path = _user_urdf(tmp_path, extra=_joint("again", "l1", "l3", "fixed"))
    with pytest.raises(RobotError, match="link l3 has two parent joints"):
        load_urdf_robot(path, "tip")


def test_robots_command_lists_builtins(monkeypatch, capsys) -> None:
    monkeypatch.setattr(sys, "argv", ["dreach", "robots"])
    with pytest.raises(SystemExit) as stop:
        main()
    assert stop.value.code in (None, 0)
    out = capsys.readouterr().out
    for name in NAMES:
        assert f"\n{name}: " in "\n" + out
    assert "panda: 7 DoF, base panda_link0, tool panda_hand_tcp" in out


@pytest.mark.parametrize("experiment", ["panda", "so100"])
def test_committed_robot_sets_reproduce_on_any_cpu(experiment: str, tmp_path: Path, monkeypatch) -> None:
    """`gen-dataset --spec experiments/NAME.yaml` rewrites data/NAME_{train,test} as committed
    (on any x86-64 CPU: tests/committed.py says within what), and the splits share no pose."""
    from committed import assert_dataset_matches_committed

    from dreach.arms.ik.dataset import generate_spec_datasets
    from dreach.spec import load_spec

    repo = Path(__file__).resolve().parents[2]
    spec = load_spec(repo / "experiments" / f"{experiment}.yaml")
    # the spec's paths resolve to the repository's data/; write the sets under tmp_path instead
    dataset = spec.dataset.model_copy(update={
        split: getattr(spec.dataset, split).model_copy(update={"path": f"data/{experiment}_{split}.csv"})
        for split in ("train", "test")})
    spec = spec.model_copy(update={"dataset": dataset})
    monkeypatch.chdir(tmp_path)
    generate_spec_datasets(spec)
    for split in ("train", "test"):
        name = f"{experiment}_{split}"
        assert_dataset_matches_committed(tmp_path / "data" / f"{name}.csv",
                                         repo / "data" / f"{name}.csv", spec.robot.n_joints)
    cols = ["x_m", "y_m", "z_m"]
    n = spec.robot.n_joints
    a = {tuple(r) for r in load_dataset(tmp_path / "data" / f"{experiment}_train.csv", n)[cols].to_numpy()}
    b = {tuple(r) for r in load_dataset(tmp_path / "data" / f"{experiment}_test.csv", n)[cols].to_numpy()}
    assert not a & b


def test_unloadable_mesh_is_one_line_at_gen_dataset(monkeypatch, capsys, tmp_path: Path) -> None:
    """A URDF whose XML is fine but whose mesh placo cannot read: gen-dataset stops with one line
    naming the file and the mesh, exit 2, and writes no dataset."""
    import yaml

    path = _user_urdf(tmp_path)
    (tmp_path / "my_arm" / "meshes" / "box.obj").write_bytes(b"\x00\x01garbage")
    out = tmp_path / "out"
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({
        "robot": {"kind": "urdf", "path": str(path), "tool_link": "tip"},
        "dataset": {"train": {"n": 3, "path": str(out / "tr.csv")}, "test": {"n": 3, "path": str(out / "te.csv")}},
    }))
    code, err = _run(monkeypatch, capsys, "gen-dataset", "--spec", str(spec))
    assert code == 2 and err.count("\n") == 1, err
    assert "placo cannot load the URDF" in err and "box.obj" in err and str(path) in err, err
    assert not out.exists() or not any(out.iterdir())


def test_user_urdf_runs_end_to_end(tmp_path: Path) -> None:
    """A user's 3-joint URDF: datasets made, trained and tested; the IK controller, which lands on
    each target's IK angles, ends within 1e-3 mm and 1e-3 deg of every target pose."""
    import pandas as pd

    from dreach.runs import experiment
    from dreach.spec import spec_from_dict

    path = _user_urdf(tmp_path)
    spec = spec_from_dict({
        "robot": {"kind": "urdf", "path": str(path), "tool_link": "tip"},
        "dataset": {"train": {"n": 2, "seed": 1, "path": str(tmp_path / "tr.csv")},
                    "test": {"n": 4, "seed": 2, "path": str(tmp_path / "te.csv")}},
        "network": {"preset": "dreach"}, "schedule": [{"reward": "towards", "targets": 1}],
        "evaluation": {"learning": "frozen", "targets": 4}, "output": {"plots": False, "steps_csv": False},
    })
    assert spec.robot.dof == 3
    res = experiment.run(spec, tmp_path / "out", show_progress=False, make_datasets=True)
    rows = pd.read_csv(tmp_path / "out" / "targets.csv")
    ik = rows[rows["controller"] == "ik"]
    assert len(ik) == 4 and ik["reached"].all()
    assert ik["ee_pos_err_mm"].max() < 1e-3 and ik["ee_rot_err_deg"].max() < 1e-3
    assert len(rows[rows["controller"] == "snn"]) == 1 + 4
    assert not res.interrupted
