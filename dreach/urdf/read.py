"""The URDF reader: a file's joints between its root and the tool link, their limits, and a copy
with ``package://`` URIs resolved that pybullet and placo load. Every problem is one line
naming the file."""

from __future__ import annotations

import io
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import RobotError
from ..files.io import glob_escape, read_input
from ..geometry import xyz_rpy_to_matrix
from .files import file_key, generated_dir, prune_copies, robot_data_share, write_generated
from .robot import CONTINUOUS_LIMIT_DEG, MAX_JOINT_LIMIT, MOVABLE, Robot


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
        name=name or path.stem, key=file_key(str(path.resolve()), tool_link, names), urdf_path=resolved,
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
    source = file_key(str(path.resolve()))
    out = generated_dir() / f"{path.stem}-{source}-{file_key(text)}.urdf"
    written = write_generated(out, '<?xml version="1.0"?>\n' + text)
    prune_copies(generated_dir(), f"{glob_escape(path.stem)}-{source}-*.urdf", keep=written)
    return written


