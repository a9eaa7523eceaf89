"""Robot descriptions: which URDF, which joints are driven, their limits, tool and base frames, home.

One :class:`Robot` describes any serial arm the simulation (:mod:`dreach.arms.sim`) and the IK
(:mod:`dreach.arms.ik`) work on. Instances come from :func:`describe`:

- ``ur5``: the UR5 of example-robot-data with its documented limits (+-360 deg, elbow +-180 deg,
  180 deg/s), home at all zeros, and the paper's dataset box ([-0.6, 0.6] m, orientation around
  the identity);
- ``chain``: the generated N-joint serial chain (its URDF written at run time, see ``chain_urdf_text``);
- the other built-in arms of example-robot-data (:data:`BUILTIN`), limits and speeds read from
  their URDF;
- a user's URDF: ``path``, ``tool_link`` and optionally the ``joints`` expected between base and tool.

The base frame is the URDF's root link. The driven joints are every movable joint on the path from
the root to the tool link, base to tip; joints elsewhere in the tree (fingers, grippers) stay at 0.
``continuous`` joints are loaded as revolute joints with their URDF limits, or +-360 deg. A copy of
the URDF with ``package://`` URIs resolved to absolute paths is what pybullet and placo load.
Every problem is a one-line :class:`~dreach.exceptions.RobotError` naming the file.

One module because the four sources end in the one :class:`Robot` through :func:`describe`: the
built-ins and a user's arm through the same URDF reader, and every generated file (resolved URDF
copies, the chain's URDF) through the same per-user folder and :func:`write_generated`.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import functools
import hashlib
import io
import os
import shutil
import stat
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np

from ..exceptions import RobotError
from ..files.io import glob_escape, read_input, write_text_atomic
from ..geometry import axis_angle_matrices, xyz_rpy_to_matrix

CHAIN_MAX_DOF = 4096
CHAIN_LINK_M = 0.1
CHAIN_LIMIT_DEG = 180.0
CHAIN_LINK_MASS_KG = 0.1
CHAIN_EFFORT_NM = 50.0
CONTINUOUS_LIMIT_DEG = 360.0
MAX_JOINT_LIMIT = 1000.0  # rad (m): ~160 turns; keeps every angle in degrees far from overflow
REACH_SAMPLES = 4000
REACH_SEED = 12345
BOX_QUANTILES = (0.05, 0.95)  # the default dataset box: this central range of sampled positions
BOX_ROUND_M = 0.05
MOVABLE = ("revolute", "continuous")


@dataclass(frozen=True)
class Builtin:
    """A built-in arm: where its URDF sits in example-robot-data and the choices made for it."""

    urdf: str
    tool_link: str
    home_deg: tuple[float, ...] | None  # None: 0 where allowed, else the middle of the range
    note: str


BUILTIN: dict[str, Builtin] = {
    "ur5": Builtin("ur_description/urdf/ur5_robot.urdf", "tool0", None,
                   "Universal Robots UR5; documented limits; the paper's robot"),
    "ur3": Builtin("ur_description/urdf/ur3_robot.urdf", "tool0", None, "Universal Robots UR3"),
    "ur10": Builtin("ur_description/urdf/ur10_robot.urdf", "tool0", None, "Universal Robots UR10"),
    "panda": Builtin("panda_description/urdf/panda.urdf", "panda_hand_tcp",
                     (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0),
                     "Franka Emika Panda; tool = the hand's TCP between the fingers; home = 'ready'"),
    "xarm7": Builtin("xarm_description/urdf/xarm7.urdf", "link_eef", None, "UFactory xArm7"),
    "z1": Builtin("z1_description/urdf/z1.urdf", "gripperStator", None,
                  "Unitree Z1; tool = the gripper's fixed jaw (the gripper joint is not driven)"),
    "kinova": Builtin("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", None,
                      "Kinova Jaco2 j2s6s200; continuous joints 1, 4, 6 limited to +-360 deg"),
    "so100": Builtin("so_arm_description/urdf/so100.urdf", "gripper", None,
                     "SO-100 (5 DoF); tool = the gripper body (the jaw joint is not driven)"),
    "so101": Builtin("so_arm_description/urdf/so101.urdf", "gripper_frame_link", None,
                     "SO-101 (5 DoF); tool = its gripper frame (the jaw joint is not driven)"),
}

UR5_UPPER_DEG = (360.0, 360.0, 180.0, 360.0, 360.0, 360.0)
UR5_SPEED_DEG_S = 180.0
UR5_BOX_M = (-0.6, 0.6)


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm: URDF, driven joints (base to tip), limits, frames, home, kinematic chain.

    ``origins`` (n, 4, 4) is the fixed transform from the previous joint's frame (or the base) to
    each joint's frame, ``axes`` (n, 3) the joint axes in their own frames, ``tool_origin`` (4, 4)
    the last joint's frame to the tool: a plain-numpy FK (:meth:`fk_matrix`) read from the XML,
    independent of pybullet and pinocchio.
    """

    name: str
    key: str
    urdf_path: Path
    source: str
    base_link: str
    tool_link: str
    joint_names: tuple[str, ...]
    lower_deg: np.ndarray
    upper_deg: np.ndarray
    speed_limit_deg_s: np.ndarray
    home_deg: np.ndarray
    origins: np.ndarray
    axes: np.ndarray
    tool_origin: np.ndarray
    gravity: bool = True
    is_chain: bool = False
    paper_box: bool = False
    note: str = ""
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def fk_matrix(self, q_deg: np.ndarray) -> np.ndarray:
        """Tool pose(s) (..., 4, 4) in the base frame for joint angles (..., n) in degrees."""
        q = np.deg2rad(np.asarray(q_deg, dtype=float))
        batch = q.shape[:-1]
        t = np.broadcast_to(np.eye(4), batch + (4, 4)).copy()
        for i in range(self.n_joints):
            rot = np.broadcast_to(np.eye(4), batch + (4, 4)).copy()
            rot[..., :3, :3] = axis_angle_matrices(self.axes[i], q[..., i])
            t = t @ self.origins[i] @ rot
        return t @ self.tool_origin

    def reach(self) -> dict:
        """Sampled FK workspace: reach (m, from the first joint's origin) and the default dataset box.

        ``box_m`` (3, 2) holds, per axis, the central 90 % of the tool positions of 4000 uniform
        configurations (fixed seed), rounded outward to 5 cm; the UR5 keeps the paper's
        [-0.6, 0.6] m. Same robot, same numbers.
        """
        if "reach" not in self._cache:
            rng = np.random.default_rng(REACH_SEED)
            q = rng.uniform(self.lower_deg, self.upper_deg, size=(REACH_SAMPLES, self.n_joints))
            pos = self.fk_matrix(q)[:, :3, 3]
            shoulder = self.origins[0][:3, 3]
            reach = float(np.linalg.norm(pos - shoulder, axis=1).max())
            if self.paper_box:
                box = np.array([UR5_BOX_M] * 3)
            else:
                lo, hi = np.quantile(pos, BOX_QUANTILES, axis=0)
                box = np.stack([np.floor(lo / BOX_ROUND_M), np.ceil(hi / BOX_ROUND_M)], 1) * BOX_ROUND_M
                box = np.round(box, 6)
            self._cache["reach"] = {"reach_m": reach, "box_m": box,
                                    "lowest_z_m": float(pos[:, 2].min()),
                                    "highest_z_m": float(pos[:, 2].max())}
        return self._cache["reach"]

    def home_tool_matrix(self) -> np.ndarray:
        """Tool pose (4, 4) at the home configuration."""
        return self.fk_matrix(self.home_deg)


# ------------------------------------------------------------------------------------- files
@functools.lru_cache(maxsize=1)
def generated_dir() -> Path:
    """Where generated robot files (URDFs, meshes) go: one folder per user under the system's
    temporary directory, reused by every dreach process, so that processes which end without
    running exit handlers (SIGKILL, pool workers) leave nothing behind. Files there are written
    with :func:`write_generated` (compared, then replaced atomically). A folder that is not ours
    (another owner, a symlink) is never used: a private one, removed at exit, replaces it."""
    path = Path(tempfile.gettempdir()) / f"dreach-generated-{os.getuid()}"
    try:
        path.mkdir(mode=0o700, exist_ok=True)
        st = path.lstat()
        if stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and not stat.S_IMODE(st.st_mode) & 0o022:
            return path
    except OSError:
        pass
    private = Path(tempfile.mkdtemp(prefix="dreach-generated-"))
    atexit.register(shutil.rmtree, private, True)
    return private


def write_generated(path: Path, text: str) -> Path:
    """Write a generated file into :func:`generated_dir` unless it already holds exactly ``text``
    (a temporary file, then a rename: processes writing the same file at once never see half of
    it)."""
    path = Path(path)
    try:
        if path.read_text() == text:
            os.utime(path)  # in use: not a stale copy (see _prune_copies)
            return path
    except (OSError, UnicodeDecodeError):
        pass
    write_text_atomic(path, text)
    return path


def robot_data_share() -> Path:
    """The installed example-robot-data ``share`` folder (holds ``example-robot-data/robots``)."""
    try:
        share = Path(
            str(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
        )
    except metadata.PackageNotFoundError:
        raise RobotError("the example-robot-data package is not installed") from None
    if not (share / "example-robot-data" / "robots").is_dir():
        raise RobotError(f"{share}: example-robot-data has no robots folder")
    return share


def _package_dirs(urdf: Path) -> list[Path]:
    """Where ``package://NAME/...`` may live: ROS_PACKAGE_PATH, the URDF's ancestors, example-robot-data."""
    dirs = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    dirs += list(urdf.resolve().parents)
    try:
        share = robot_data_share()
        dirs += [share, share / "example-robot-data" / "robots"]
    except RobotError:
        pass
    return dirs


def _resolve_package(uri: str, urdf: Path, dirs: list[Path]) -> str:
    """Absolute path of a ``package://NAME/rest`` URI (RobotError if no search folder holds it)."""
    rest = uri[len("package://"):]
    pkg, _, sub = rest.partition("/")
    for d in dirs:
        for cand in (d / pkg / sub, d / sub if d.name == pkg else None):
            if cand is not None and cand.exists():
                return str(cand.resolve())
    raise RobotError(f"{urdf}: {uri} not found (searched ROS_PACKAGE_PATH, the URDF's parent "
                     "folders and example-robot-data)")


MAX_URDF_BYTES = 64_000_000


def _parse(path: Path) -> ET.Element:
    raw = read_input(path, "URDF", MAX_URDF_BYTES, RobotError)  # a regular file, bounded
    try:
        root = ET.parse(io.BytesIO(raw)).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotError(f"{path}: not a loadable URDF ({str(exc).splitlines()[0]})") from None
    if root.tag != "robot":
        raise RobotError(f"{path}: not a loadable URDF (root element <{root.tag}>, expected <robot>)")
    return root


def _floats(text: str | None, n: int, default: float, where: str) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        vals = np.array([float(v) for v in text.split()])
    except ValueError:
        raise RobotError(f"{where}: expected {n} numbers, got {text!r}") from None
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise RobotError(f"{where}: expected {n} finite numbers, got {text!r}")
    return vals


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float | None
    upper: float | None
    velocity: float | None
    mimic: bool
    elem: ET.Element


def _read_joints(root: ET.Element, path: Path) -> tuple[set[str], list[_Joint]]:
    links = {e.get("name") for e in root.findall("link")}
    if not links:
        raise RobotError(f"{path}: not a loadable URDF (no <link> elements)")
    joints = []
    for e in root.findall("joint"):
        name = e.get("name")
        parent, child = e.find("parent"), e.find("child")
        if not name or parent is None or child is None:
            raise RobotError(f"{path}: not a loadable URDF (a <joint> lacks a name, parent or child)")
        where = f"{path}: joint {name}"
        o = e.find("origin")
        origin = xyz_rpy_to_matrix(
            _floats(None if o is None else o.get("xyz"), 3, 0.0, where + " origin xyz"),
            _floats(None if o is None else o.get("rpy"), 3, 0.0, where + " origin rpy"),
        )
        a = e.find("axis")
        axis = _floats(None if a is None else a.get("xyz"), 3, 0.0, where + " axis")
        if a is None:
            axis = np.array([1.0, 0.0, 0.0])  # the URDF default
        lim = e.find("limit")

        def num(attr: str, lim=lim, where=where) -> float | None:
            if lim is None or lim.get(attr) is None:
                return None
            value = float(_floats(lim.get(attr), 1, 0.0, f"{where} limit {attr}")[0])
            if attr in ("lower", "upper") and abs(value) > MAX_JOINT_LIMIT:
                raise RobotError(f"{where} limit {attr}: {value:g}; allowed: within "
                                 f"±{MAX_JOINT_LIMIT:g} (rad, or m for a prismatic joint)")
            return value

        joints.append(_Joint(name, e.get("type", ""), parent.get("link"), child.get("link"), origin,
                             axis, num("lower"), num("upper"), num("velocity"),
                             e.find("mimic") is not None, e))
    for j in joints:
        for link in (j.parent, j.child):
            if link not in links:
                raise RobotError(f"{path}: joint {j.name} names link {link!r}, which is not defined")
    return links, joints


def _chain_to(path: Path, links: set[str], joints: list[_Joint], tool: str) -> tuple[str, list[_Joint]]:
    """Root link and the joints from it to ``tool``, base to tip (RobotError if not a tree)."""
    if tool not in links:
        names = sorted(links)
        shown = ", ".join(names[:12]) + (f", ... ({len(names)} links)" if len(names) > 12 else "")
        raise RobotError(f"{path}: unknown link {tool!r} for tool_link; links: {shown}")
    parent_of: dict[str, _Joint] = {}
    for j in joints:
        if j.child in parent_of:
            raise RobotError(f"{path}: link {j.child} has two parent joints ({parent_of[j.child].name}, "
                             f"{j.name}); a URDF must be a tree")
        parent_of[j.child] = j
    roots = sorted(links - set(parent_of))
    if len(roots) != 1:
        raise RobotError(f"{path}: not a single tree (root links: {', '.join(roots) or 'none'})")
    out, link, seen = [], tool, set()
    while link in parent_of:
        if link in seen:
            raise RobotError(f"{path}: the joints form a loop at link {link}")
        seen.add(link)
        out.append(parent_of[link])
        link = parent_of[link].parent
    return roots[0], out[::-1]


def _key(*parts: object) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def load_urdf_robot(path: str | Path, tool_link: str, joints: list[str] | None = None,
                    name: str | None = None, home_deg: tuple[float, ...] | None = None,
                    source: str | None = None, note: str = "") -> Robot:
    """Describe the serial arm from a URDF's root link to ``tool_link`` (RobotError on any problem).

    ``joints``, when given, must name exactly the movable joints between base and tool (in any
    order): a joint elsewhere in the tree is "on a branch", a movable joint on the path that is
    missing is named too. Driven joints must be revolute or continuous.
    """
    path = Path(path)
    root = _parse(path)
    links, all_joints = _read_joints(root, path)
    base, chain = _chain_to(path, links, all_joints, tool_link)
    if not chain:
        raise RobotError(f"{path}: tool_link {tool_link} is the root link; nothing moves it")
    on_path = {j.name for j in chain}
    movable = [j for j in chain if j.kind != "fixed"]
    for j in movable:
        if j.kind not in MOVABLE:
            raise RobotError(f"{path}: joint {j.name} between {base} and {tool_link} is {j.kind or 'untyped'}; "
                             "allowed: revolute, continuous (or fixed)")
        if j.mimic:
            raise RobotError(f"{path}: joint {j.name} between {base} and {tool_link} is a mimic joint; "
                             "not supported")
        if not np.linalg.norm(j.axis) > 0:
            raise RobotError(f"{path}: joint {j.name} has a zero axis")
    if joints is not None:
        by_name = {j.name: j for j in all_joints}
        for jn in joints:
            if jn not in by_name:
                raise RobotError(f"{path}: unknown joint {jn!r} in joints; joints from {base} to "
                                 f"{tool_link}: {', '.join(j.name for j in movable)}")
            if jn not in on_path:
                raise RobotError(f"{path}: joint {jn} is on a branch, not between {base} and "
                                 f"{tool_link} (joints there: {', '.join(j.name for j in movable)})")
            if by_name[jn].kind == "fixed":
                raise RobotError(f"{path}: joint {jn} is fixed; allowed: revolute, continuous")
        missing = [j.name for j in movable if j.name not in joints]
        if missing:
            raise RobotError(f"{path}: joint(s) {', '.join(missing)} between {base} and {tool_link} "
                             "are missing from joints (every movable joint there is driven)")
    if not movable:
        raise RobotError(f"{path}: no revolute joint between {base} and {tool_link}")
    # fixed transforms folded into each joint's origin, and into the tool's
    origins, axes, lower, upper, speed = [], [], [], [], []
    acc = np.eye(4)
    for j in chain:
        acc = acc @ j.origin
        if j.kind == "fixed":
            continue
        origins.append(acc)
        axes.append(j.axis / np.linalg.norm(j.axis))
        acc = np.eye(4)
        if j.kind == "continuous":
            lo = -np.deg2rad(CONTINUOUS_LIMIT_DEG) if j.lower is None or j.lower == j.upper else j.lower
            hi = np.deg2rad(CONTINUOUS_LIMIT_DEG) if j.upper is None or j.lower == j.upper else j.upper
        else:
            if j.lower is None or j.upper is None or not j.lower < j.upper:
                raise RobotError(f"{path}: revolute joint {j.name} needs <limit lower upper> with "
                                 f"lower < upper, got {j.lower}, {j.upper}")
            lo, hi = j.lower, j.upper
        lower.append(np.rad2deg(lo))
        upper.append(np.rad2deg(hi))
        speed.append(np.rad2deg(j.velocity) if j.velocity and j.velocity > 0 else np.inf)
    lower_deg, upper_deg = np.array(lower), np.array(upper)
    if home_deg is None:
        home = np.where((lower_deg <= 0) & (upper_deg >= 0), 0.0, 0.5 * (lower_deg + upper_deg))
    else:
        home = np.asarray(home_deg, dtype=float)
    resolved = _write_resolved(path, root, {j.name for j in movable if j.kind == "continuous"},
                               dict(zip([j.name for j in movable], zip(lower, upper, strict=True),
                                        strict=True)))
    names = tuple(j.name for j in movable)
    return Robot(
        name=name or path.stem, key=_key(str(path.resolve()), tool_link, names), urdf_path=resolved,
        source=source or str(path), base_link=base, tool_link=tool_link, joint_names=names,
        lower_deg=lower_deg, upper_deg=upper_deg, speed_limit_deg_s=np.array(speed), home_deg=home,
        origins=np.array(origins), axes=np.array(axes), tool_origin=acc, note=note,
    )


def _write_resolved(path: Path, root: ET.Element, continuous: set[str], limits_deg: dict) -> Path:
    """A copy of the URDF with package:// URIs made absolute and relative mesh paths anchored at
    the URDF's folder; driven continuous joints become revolute with explicit limits; a joint not
    driven that shares its name with a link is renamed (pinocchio could not tell the frames apart)."""
    dirs = None
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        if uri.startswith("package://"):
            dirs = dirs if dirs is not None else _package_dirs(path)
            mesh.set("filename", _resolve_package(uri, path, dirs))
        elif uri.startswith("file://"):
            mesh.set("filename", uri[len("file://"):])
        elif uri and not os.path.isabs(uri):
            mesh.set("filename", str((path.resolve().parent / uri).resolve()))
    link_names = {e.get("name") for e in root.findall("link")}
    driven = set(limits_deg)
    for e in root.findall("joint"):
        if e.get("name") in link_names and e.get("name") not in driven:  # ambiguous pinocchio frame
            e.set("name", e.get("name") + "_joint")
        if e.get("name") in continuous:
            e.set("type", "revolute")
            lim = e.find("limit")
            if lim is None:
                lim = ET.SubElement(e, "limit", {"effort": "100", "velocity": "3.14"})
            lo, hi = limits_deg[e.get("name")]
            lim.set("lower", repr(float(np.deg2rad(lo))))
            lim.set("upper", repr(float(np.deg2rad(hi))))
    text = ET.tostring(root, encoding="unicode")
    source = _key(str(path.resolve()))
    out = generated_dir() / f"{path.stem}-{source}-{_key(text)}.urdf"
    written = write_generated(out, '<?xml version="1.0"?>\n' + text)
    _prune_copies(generated_dir(), f"{glob_escape(path.stem)}-{source}-*.urdf", keep=written)
    return written


STALE_COPY_S = 3600.0  # a copy of an edited URDF no process has touched for this long


def _prune_copies(folder: Path, pattern: str, keep: Path) -> None:
    """Remove the older copies of one URDF (its earlier edits) not used for STALE_COPY_S, so
    generated files do not pile up under the temporary directory (a running process reads its
    copy when it starts; an hour later, none is being read)."""
    now = time.time()
    for old in folder.glob(pattern):
        if old != keep:
            with contextlib.suppress(OSError):
                if now - old.stat().st_mtime > STALE_COPY_S:
                    old.unlink()


# ------------------------------------------------------------------------------------- chain
def chain_joint_names(n: int) -> list[str]:
    """Names of the chain's joints, base to tip."""
    return [f"j{i}" for i in range(n)]


def chain_axes(n: int) -> np.ndarray:
    """Joint axes (n, 3): z for even joints, y for odd ones."""
    axes = np.zeros((n, 3))
    axes[0::2, 2] = 1.0
    axes[1::2, 1] = 1.0
    return axes


def chain_urdf_text(n: int) -> str:
    """URDF of an ``n``-joint chain.

    Joint ``j{i}`` is revolute, about z for even i and about y for odd i, limits +-180 deg. Joint 0
    sits at the base origin; every following joint, and finally the fixed ``tool0`` frame, sits
    0.1 m further along the previous link's z axis: at all-zero angles a vertical line of 0.1*N m.
    Links carry a small inertia (0.1 kg) so pybullet can simulate them and no geometry.
    """
    inertial = (
        f'<inertial><origin xyz="0 0 {CHAIN_LINK_M / 2}"/><mass value="{CHAIN_LINK_MASS_KG}"/>'
        '<inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>'
    )
    lim = np.deg2rad(CHAIN_LIMIT_DEG)
    tiny = (  # massless frames still get an inertial block, or pybullet warns on stderr
        '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
        "</inertial>"
    )
    parts = [
        f'<?xml version="1.0"?>\n<robot name="chain{n}">',
        f'<link name="base_link">{tiny}</link>',
    ]
    parent = "base_link"
    for i, axis in enumerate(chain_axes(n)):
        z = 0.0 if i == 0 else CHAIN_LINK_M
        parts.append(f'<link name="l{i}">{inertial}</link>')
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="l{i}"/>'
            f'<origin xyz="0 0 {z}" rpy="0 0 0"/><axis xyz="{axis[0]:g} {axis[1]:g} {axis[2]:g}"/>'
            f'<limit lower="{-lim:.12f}" upper="{lim:.12f}" effort="{CHAIN_EFFORT_NM}" '
            f'velocity="{np.pi}"/></joint>'
        )
        parent = f"l{i}"
    parts.append(f'<link name="tool0">{tiny}</link>')
    parts.append(
        f'<joint name="tool0_fixed_joint" type="fixed"><parent link="{parent}"/>'
        f'<child link="tool0"/><origin xyz="0 0 {CHAIN_LINK_M}" rpy="0 0 0"/></joint>'
    )
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_chain_urdf(n: int, directory: Path) -> Path:
    """Write the chain's URDF into ``directory`` and return its path."""
    return write_generated(Path(directory) / f"chain{n}.urdf", chain_urdf_text(n))


@functools.lru_cache(maxsize=8)
def chain_robot(n: int) -> Robot:
    """The generated ``n``-joint chain (no gravity: a kinematic scaling test, not a machine)."""
    if not 1 <= n <= CHAIN_MAX_DOF:
        raise RobotError(f"chain: dof {n} is out of range; allowed: 1-{CHAIN_MAX_DOF}")
    origins = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    origins[1:, 2, 3] = CHAIN_LINK_M
    tool = np.eye(4)
    tool[2, 3] = CHAIN_LINK_M
    return Robot(
        name="chain", key=f"chain{n}", urdf_path=write_chain_urdf(n, generated_dir()),
        source="generated", base_link="base_link", tool_link="tool0",
        joint_names=tuple(chain_joint_names(n)), lower_deg=np.full(n, -CHAIN_LIMIT_DEG),
        upper_deg=np.full(n, CHAIN_LIMIT_DEG), speed_limit_deg_s=np.full(n, 180.0),
        home_deg=np.zeros(n), origins=origins, axes=chain_axes(n), tool_origin=tool,
        gravity=False, is_chain=True, note="generated serial chain (z, y, z, ... axes, 0.1 m links)",
    )


# ----------------------------------------------------------------------------------- built-in
@functools.lru_cache(maxsize=16)
def builtin_robot(name: str) -> Robot:
    """A built-in arm of example-robot-data by name (see :data:`BUILTIN`)."""
    if name not in BUILTIN:
        raise RobotError(f"unknown robot {name!r}; allowed: {', '.join(BUILTIN)}, chain")
    b = BUILTIN[name]
    src = robot_data_share() / "example-robot-data" / "robots" / b.urdf
    robot = load_urdf_robot(src, b.tool_link, name=name, home_deg=b.home_deg,
                            source=f"example-robot-data {b.urdf}", note=b.note)
    if name == "ur5":  # the documented limits and speed (the URDF says the same positions)
        upper = np.array(UR5_UPPER_DEG)
        robot = dataclasses.replace(robot, lower_deg=-upper, upper_deg=upper, paper_box=True,
                                    speed_limit_deg_s=np.full(6, UR5_SPEED_DEG_S), _cache={})
    return robot


def describe(spec) -> Robot:
    """The :class:`Robot` of a :class:`~dreach.spec.RobotSpec` (cached per process)."""
    if spec.kind == "ur5":
        return builtin_robot("ur5")
    if spec.kind == "chain":
        return chain_robot(spec.dof)
    if spec.name is not None:
        return builtin_robot(spec.name)
    return user_robot(spec.path, spec.tool_link, None if spec.joints is None else tuple(spec.joints))


@functools.lru_cache(maxsize=16)
def user_robot(path: str, tool_link: str, joints: tuple[str, ...] | None) -> Robot:
    return load_urdf_robot(path, tool_link, None if joints is None else list(joints))


def robot_by_name(name: str, dof: int | None = None) -> Robot:
    """``ur5``, ``chain`` (with ``dof``) or a built-in name, as given on the command line."""
    if name == "chain":
        if dof is None:
            raise RobotError(f"chain: --dof: required for the chain; allowed: 1-{CHAIN_MAX_DOF}")
        return chain_robot(dof)
    return builtin_robot(name)



def robots() -> list[str]:
    """The built-in arms' names (``robot: {kind: urdf, name: NAME}``, or ``kind: ur5``); a
    generated serial chain is ``kind: chain``."""
    return list(BUILTIN)


def robot(name: str) -> Robot:
    """A built-in arm's description (:class:`Robot`): ``urdf_path`` (a loadable URDF, meshes
    resolved), ``joint_names``, ``lower_deg`` / ``upper_deg``, ``speed_limit_deg_s``,
    ``home_deg``, ``tool_link``; ``chainN`` for an N-joint generated chain."""
    if isinstance(name, str) and name.startswith("chain") and name[5:].isdigit():
        return chain_robot(int(name[5:]))
    return builtin_robot(name)


def robots_table() -> list[dict]:
    """One row per built-in robot (``dreach robots``): joints with limits, speed and home, frames,
    sampled reach and the default dataset box."""
    rows = []
    for name in BUILTIN:
        r = builtin_robot(name)
        reach = r.reach()
        box = reach["box_m"]
        joints = [{"name": j, "lower_deg": float(lo), "upper_deg": float(hi), "speed_deg_s": float(v),
                   "home_deg": float(h)}
                  for j, lo, hi, v, h in zip(r.joint_names, r.lower_deg, r.upper_deg,
                                              r.speed_limit_deg_s, r.home_deg, strict=True)]
        box_text = (f"[{box[0, 0]:g}, {box[0, 1]:g}] m (the paper's)" if r.paper_box else
                    " ".join(f"{a} [{lo:g}, {hi:g}]" for a, (lo, hi) in zip("xyz", box, strict=True)) + " m")
        rows.append({"name": name, "dof": r.n_joints, "base_link": r.base_link, "tool_link": r.tool_link,
                     "source": r.source, "note": r.note, "reach_m": reach["reach_m"],
                     "box_m": box.tolist(), "box_text": box_text, "joints": joints})
    return rows
