"""What it takes to see an arm: link visuals for the chain, the target marker, a headless camera.

The generated chain's URDF (:mod:`dreach.arms.sim.chain`) has no geometry; :func:`chain_visual_urdf_text`
adds a cylinder to each of its links without touching the kinematics. The target marker is a
sphere at the target's position with three short axes (x red-orange, y green, z blue) for its
orientation. :class:`Scene` renders a robot with pybullet's TinyRenderer (no display needed) and
projects world points into its images with the same camera.
"""

from __future__ import annotations

import contextlib
import functools
import math
import pkgutil
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...exceptions import DreachError
from ...geometry import axis_angle_matrix
from ...urdf.chain import chain_robot
from ...urdf.describe import builtin_robot
from ...urdf.files import generated_dir, write_generated
from ...urdf.robot import Robot
from .chain import CHAIN_LINK_M, chain_axes, chain_urdf_text
from .quiet import import_pybullet, quiet_fds

TARGET_RGBA = (0.90, 0.08, 0.08, 1.0)
AXIS_RGBA = ((1.0, 0.55, 0.0, 1.0), (0.1, 0.75, 0.1, 1.0), (0.1, 0.3, 1.0, 1.0))
BACKGROUND_RGB = (236, 239, 243)
UR5_LINK_RGBA = ((0.78, 0.80, 0.83, 1.0), (0.36, 0.50, 0.68, 1.0))
UR5_REACH_M = 0.95  # shoulder height plus the UR5's 0.85 m reach, rounded up


def chain_link_rgba(i: int) -> tuple[float, ...]:
    """Alternating greys so the joints of a long chain can be told apart."""
    return (0.55, 0.58, 0.62, 1.0) if i % 2 == 0 else (0.30, 0.33, 0.38, 1.0)


def chain_link_radius_m(n: int) -> float:
    """Link radius: thicker for longer chains so they stay visible when the camera backs off."""
    return float(np.clip(0.01 * math.sqrt(n), 0.015, 0.08))


def chain_visual_urdf_text(n: int) -> str:
    """The chain's URDF (same joints, frames and inertias) with a cylinder along each link."""
    root = ET.fromstring(chain_urdf_text(n).split("\n", 1)[1])
    radius = chain_link_radius_m(n)
    links = {link.get("name"): link for link in root.findall("link")}
    for i in range(n):
        visual = ET.SubElement(links[f"l{i}"], "visual")
        ET.SubElement(visual, "origin", xyz=f"0 0 {CHAIN_LINK_M / 2}", rpy="0 0 0")
        geometry = ET.SubElement(visual, "geometry")
        ET.SubElement(geometry, "cylinder", radius=f"{radius:g}", length=f"{CHAIN_LINK_M:g}")
        material = ET.SubElement(visual, "material", name=f"grey{i % 2}")
        ET.SubElement(material, "color", rgba=" ".join(f"{c:g}" for c in chain_link_rgba(i)))
    base = ET.SubElement(links["base_link"], "visual")
    ET.SubElement(base, "origin", xyz=f"0 0 {-radius}", rpy="0 0 0")
    geometry = ET.SubElement(base, "geometry")
    ET.SubElement(geometry, "box", size=f"{6 * radius:g} {6 * radius:g} {2 * radius:g}")
    material = ET.SubElement(base, "material", name="base")
    ET.SubElement(material, "color", rgba="0.2 0.2 0.22 1")
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def stl_to_obj(src: Path, dst: Path) -> None:
    """Convert a binary STL to OBJ with smooth vertex normals (the UR5 STLs store zero normals,
    which TinyRenderer lights as black)."""
    data = Path(src).read_bytes()
    n = int(np.frombuffer(data[80:84], "<u4")[0])
    rec = np.frombuffer(data[84:84 + 50 * n], dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)),
                                                               ("a", "<u2")]))
    tri = rec["v"].astype(float)  # (n, 3 corners, 3)
    verts, index = np.unique(np.round(tri.reshape(-1, 3), 7), axis=0, return_inverse=True)
    faces = index.reshape(n, 3)
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted
    normals = np.zeros_like(verts)
    for corner in range(3):
        np.add.at(normals, faces[:, corner], face_n)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"vn {x:.5f} {y:.5f} {z:.5f}" for x, y, z in normals]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in (faces + 1)]
    write_generated(Path(dst), "\n".join(lines) + "\n")


@functools.lru_cache(maxsize=1)
def ur5_render_urdf_path() -> Path:
    """The UR5 URDF with its collision meshes (about 5k triangles, as OBJ with normals) as visuals:
    TinyRenderer draws it about 4x faster than the detailed visual meshes (6.5 MB of COLLADA)."""
    text = builtin_robot("ur5").urdf_path.read_text()
    for stl in sorted(set(re.findall(r'filename="([^"]+/collision/\w+\.stl)"', text))):
        obj = generated_dir() / f"ur5_{Path(stl).stem}.obj"
        stl_to_obj(Path(stl), obj)
        text = text.replace(stl.replace("/collision/", "/visual/").replace(".stl", ".dae"), str(obj))
    return write_generated(generated_dir() / "ur5_robot_render.urdf", text)


@functools.lru_cache(maxsize=8)
def chain_visual_urdf_path(n: int) -> Path:
    """The chain's URDF with a cylinder per link (for the GUI and ``dreach render``)."""
    chain_robot(n)  # the same range check as the chain itself
    return write_generated(generated_dir() / f"chain{n}_visual.urdf", chain_visual_urdf_text(n))


def chain_link_positions(q_deg: np.ndarray) -> np.ndarray:
    """Positions (n + 1, 3) of the chain's joints and its tool frame, base to tip (m)."""
    q = np.deg2rad(np.asarray(q_deg, dtype=float))
    axes = chain_axes(q.shape[0])
    r = np.eye(3)
    p = np.zeros(3)
    out = [p.copy()]
    for i, a in enumerate(q):
        c, s = math.cos(a), math.sin(a)
        rot = (np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) if axes[i, 2]
               else np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]))
        r = r @ rot
        p = p + r[:, 2] * CHAIN_LINK_M
        out.append(p.copy())
    return np.array(out)


def p_tiny() -> int:
    """pybullet's ER_TINY_RENDERER constant."""
    return _pybullet().ER_TINY_RENDERER


def _pybullet():
    """The pybullet module, imported without its banner on stdout."""
    return import_pybullet()


# ------------------------------------------------------------------------------ target marker
def add_target_marker(client, radius_m: float) -> list[int]:
    """Create the target marker in a pybullet client (visual only, no collision); body ids
    [sphere, x axis, y axis, z axis]."""
    p = _pybullet()

    sphere = client.createVisualShape(p.GEOM_SPHERE, radius=radius_m, rgbaColor=TARGET_RGBA)
    bodies = [client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=sphere,
                                     basePosition=[0.0, 0.0, -100.0])]
    length, thick = 2.4 * radius_m, 0.22 * radius_m
    for k in range(3):
        half = [thick / 2] * 3
        half[k] = length / 2
        shift = [0.0, 0.0, 0.0]
        shift[k] = length / 2  # the box runs from the sphere's centre outwards along its axis
        shape = client.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=AXIS_RGBA[k],
                                         visualFramePosition=shift)
        bodies.append(client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape,
                                             basePosition=[0.0, 0.0, -100.0]))
    return bodies


def place_target_marker(client, bodies: list[int], pos_m, quat_xyzw) -> None:
    """Move the marker to a target pose (position in m, quaternion x, y, z, w)."""
    pos = [float(v) for v in pos_m]
    quat = [float(v) for v in quat_xyzw]
    client.resetBasePositionAndOrientation(bodies[0], pos, [0.0, 0.0, 0.0, 1.0])
    for body in bodies[1:]:
        client.resetBasePositionAndOrientation(body, pos, quat)


def target_radius_m(reach_m: float) -> float:
    """Marker radius for a robot of this reach (3 cm for the UR5)."""
    return 0.032 * reach_m / UR5_REACH_M


def view_reach_m(robot: Robot) -> float:
    """How far (m) the robot reaches from its base: what views and markers are sized to (the UR5:
    shoulder height plus reach; a chain: its length; other arms: their sampled reach from the
    shoulder plus the shoulder's height)."""
    if robot.is_chain:
        return CHAIN_LINK_M * robot.n_joints
    if robot.name == "ur5":
        return UR5_REACH_M
    return float(robot.reach()["reach_m"] + np.linalg.norm(robot.origins[0][:3, 3]))


def gui_camera(robot: Robot) -> tuple[float, float, float, list[float]]:
    """The GUI's camera (distance m, yaw deg, pitch deg, look-at point) that shows the whole arm."""
    reach = min(view_reach_m(robot), 4.0)
    look_z = 0.1 if robot.name == "ur5" and not robot.is_chain else 0.4 * reach
    return 1.7 * reach, 50.0, -22.0, [0.0, 0.0, look_z]


def joint_positions_m(robot: Robot, q_deg: np.ndarray) -> np.ndarray:
    """Positions (n + 1, 3) of the robot's joints and its tool frame, base to tip (m)."""
    q = np.deg2rad(np.asarray(q_deg, dtype=float))
    t = np.eye(4)
    out = []
    for i in range(robot.n_joints):
        t = t @ robot.origins[i]
        out.append(t[:3, 3].copy())
        rot = np.eye(4)
        rot[:3, :3] = axis_angle_matrix(robot.axes[i], float(q[i]))
        t = t @ rot
    out.append((t @ robot.tool_origin)[:3, 3])
    return np.array(out)


# ----------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class Camera:
    """A pinhole camera as pybullet takes it (column-major OpenGL view and projection)."""

    width: int
    height: int
    view: tuple[float, ...]
    proj: tuple[float, ...]

    @classmethod
    def framing(cls, center_m, radius_m: float, width: int, height: int, yaw_deg: float = 50.0,
                pitch_deg: float = -22.0, fov_deg: float = 40.0) -> Camera:
        """A camera that keeps a sphere (centre, radius) in view, seen from yaw/pitch."""
        p = _pybullet()

        aspect = width / height
        half = math.radians(fov_deg) / 2  # vertical half-angle; the horizontal one is wider if aspect > 1
        half = min(half, math.atan(math.tan(half) * aspect))
        dist = 1.08 * radius_m / math.sin(half)
        view = p.computeViewMatrixFromYawPitchRoll([float(c) for c in center_m], dist, yaw_deg,
                                                   pitch_deg, 0.0, 2)
        proj = p.computeProjectionMatrixFOV(fov_deg, aspect, 0.02 * dist, dist + 3.0 * radius_m)
        return cls(width, height, tuple(view), tuple(proj))

    def project(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (N, 2) (x right, y down, centre of pixel (0, 0) at 0.5) of world points
        (N, 3), and whether each lies in front of the camera."""
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        homo = np.hstack([pts, np.ones((len(pts), 1))])
        view = np.asarray(self.view).reshape(4, 4).T
        proj = np.asarray(self.proj).reshape(4, 4).T
        clip = homo @ (proj @ view).T
        w = clip[:, 3]
        ndc = clip[:, :2] / np.where(np.abs(w) < 1e-12, 1e-12, w)[:, None]
        px = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * self.width,
                              (1.0 - ndc[:, 1]) * 0.5 * self.height])
        return px, w > 0


# ------------------------------------------------------------------------------------ scene
class Scene:
    """A robot, the target marker and a camera in a headless pybullet client.

    Args:
        robot: a robot description (:func:`dreach.urdf.describe.describe`), or ``ur5`` / ``chain``.
        n_joints: joints of the arm (all of them, driven and held; the chain's length).
        marker_radius_m: the target sphere's radius (default: scaled to the robot's reach).
        renderer: ``tiny`` (pybullet's TinyRenderer, on the CPU) or ``egl`` (OpenGL through
            pybullet's EGL plugin: a GPU where the driver offers one).
    """

    def __init__(self, robot: Robot | str, n_joints: int | None = None,
                 marker_radius_m: float | None = None, renderer: str = "tiny") -> None:
        if isinstance(robot, str):
            robot = chain_robot(int(n_joints)) if robot == "chain" else builtin_robot(robot)
        self.robot = robot
        ur5 = robot.name == "ur5" and not robot.is_chain
        self.kind = "chain" if robot.is_chain else ("ur5" if ur5 else robot.name)
        self.n_joints = robot.n_joints
        with quiet_fds():
            # deferred: pybullet prints a banner on stdout when imported: it loads inside quiet_fds, here
            import pybullet as p
            from pybullet_utils import bullet_client

            self.client = bullet_client.BulletClient(connection_mode=p.DIRECT)
            self._renderer = p.ER_TINY_RENDERER
            if renderer == "egl":  # before any body is loaded, or the plugin never sees them
                egl = pkgutil.get_loader("eglRenderer")
                plugin = self.client.loadPlugin(egl.get_filename(), "_eglRendererPlugin") if egl else -1
                if plugin < 0:
                    self.client.disconnect()
                    raise DreachError("render: --renderer egl: pybullet's EGL plugin could not be "
                                      "loaded here; use --renderer tiny")
                self._renderer = p.ER_BULLET_HARDWARE_OPENGL
            elif renderer != "tiny":
                raise DreachError(f"render: --renderer: got {renderer!r}; allowed: tiny, egl")
            urdf = (ur5_render_urdf_path() if ur5 else chain_visual_urdf_path(self.n_joints)
                    if robot.is_chain else robot.urdf_path)
            self.body = self.client.loadURDF(str(urdf), useFixedBase=True)
        index, self._tool_link = {}, -1
        for j in range(self.client.getNumJoints(self.body)):
            info = self.client.getJointInfo(self.body, j)
            index[info[1].decode()] = j
            if info[12].decode() == robot.tool_link:
                self._tool_link = j
        self._joints = [index[n] for n in robot.joint_names]
        if ur5:  # the STL meshes carry no colour
            for link in range(-1, self.client.getNumJoints(self.body)):
                self.client.changeVisualShape(self.body, link, rgbaColor=UR5_LINK_RGBA[link % 2])
        self.reach_m = view_reach_m(robot)
        radius = target_radius_m(min(self.reach_m, 2.0)) if marker_radius_m is None else marker_radius_m
        self.marker = add_target_marker(self.client, radius)
        self._q_deg = np.zeros(self.n_joints)

    def set_angles_deg(self, q_deg: np.ndarray) -> None:
        """Place every joint (n_joints,) in degrees."""
        self._q_deg = np.asarray(q_deg, dtype=float).reshape(self.n_joints)
        q = np.deg2rad(self._q_deg)
        self.client.resetJointStatesMultiDof(self.body, self._joints, [[v] for v in q],
                                             [[0.0]] * self.n_joints)

    def tool_position_m(self) -> np.ndarray:
        """Position (3,) of the tool frame for the angles last set (numpy FK for the chain)."""
        if self.robot.is_chain:
            return chain_link_positions(self._q_deg)[-1]
        state = self.client.getLinkState(self.body, self._tool_link, computeForwardKinematics=True)
        return np.array(state[4])

    def set_target(self, pos_m, quat_xyzw) -> None:
        """Move the target marker."""
        place_target_marker(self.client, self.marker, pos_m, quat_xyzw)

    def render(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """The image (H, W, 3) uint8 on a plain background and its segmentation (H, W) (body id
        per pixel, -1 for background)."""
        quiet = quiet_fds() if self._renderer != p_tiny() else contextlib.nullcontext()
        with quiet:  # the EGL plugin prints its driver's name on stdout
            _, _, rgba, _, seg = self.client.getCameraImage(
                camera.width, camera.height, list(camera.view), list(camera.proj),
                renderer=self._renderer, shadow=0)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[..., :3]
        seg = np.asarray(seg).reshape(camera.height, camera.width)
        rgb = np.where((seg < 0)[..., None], np.array(BACKGROUND_RGB, np.uint8), rgb)
        return np.ascontiguousarray(rgb), seg

    def close(self) -> None:
        """Disconnect the client."""
        if self.client is not None:
            with quiet_fds():
                self.client.disconnect()
            self.client = None
