"""``dreach render``: replay a finished run from its outputs as a GIF or an MP4, without simulating.

A replay reads ``spec.resolved.yaml`` (the robot), ``steps.csv`` (the driven joints' angles per step)
and ``target_poses.csv`` (each target's pose and the angles of the joints held at it), places the
arm of every step in a headless pybullet scene (TinyRenderer: no display, no GPU; or OpenGL
through pybullet's EGL plugin), draws the target
marker, the end effector's trail since the target appeared and a caption (controller, phase, target,
step, mean joint distance, end-effector error), and encodes the frames (GIF through Pillow, MP4
through imageio-ffmpeg). ``--controller both`` shows the SNN and the IK baseline side by side on
the same test targets; the one that finishes a target first holds its last pose until the other
finishes too. The output file is written to a temporary file and renamed; written into a run's
output dir (the default), it is first listed in that dir's manifest, so ``--overwrite`` of the run
removes it with the run's other files.

One module because its three sections (loading, frames, writing) are the stages of this one
command, each used only by the next and by :func:`render_run`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from PIL import Image, ImageDraw, ImageFont

from .arms.sim.scene import UR5_REACH_M, Camera, Scene, chain_link_positions, chain_link_radius_m, joint_positions_m
from .exceptions import DreachError, OutputError
from .files.io import check_regular, excerpt, remove_stale_temporaries
from .files.outdir import OutputDir
from .files.video import write_gif, write_mp4
from .spec import load_spec
from .urdf.chain import chain_robot
from .urdf.describe import builtin_robot, describe

FORMATS = (".gif", ".mp4")
MAX_IDS = 1_000_000
STEP_NEEDS = ["controller", "seed", "phase", "reward", "target_id", "step", "joint", "angle_deg",
              "dist_deg"]
TRAIL_RGB = (255, 140, 0)
CAPTION_BG = (30, 33, 40)
CAPTION_FG = (245, 245, 245)
TARGET_RGB = (230, 20, 20)  # the target marker
LABELS = {"snn": "SNN", "ik": "IK"}
POSE_NUMBERS = ("x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w")


@dataclass
class Visit:
    """One controller's steps at one target (from its first step until it was scored or cut)."""

    controller: str
    phase: str
    reward: str
    target_id: int
    step: np.ndarray  # (n,) step within the target
    angle_deg: np.ndarray  # (n, dof) driven joints after each step
    mean_dist_deg: np.ndarray  # (n,) mean distance over the driven joints (paper Eq. 4)

    def __len__(self) -> int:
        return len(self.step)


@dataclass
class TargetPose:
    """A target's pose and the IK angles of every joint (deg)."""

    pos_m: np.ndarray
    quat_xyzw: np.ndarray
    q_deg: np.ndarray


@dataclass
class Replay:
    """What a render shows: per panel (controller) its visits, in order, and the target poses."""

    run_dir: Path
    kind: str
    n_joints: int
    dof: int
    panels: list[list[Visit]]
    poses: dict[tuple[str, int], TargetPose]
    robot: object = None  # the robot description (dreach.urdf.robot.Robot); None: from kind, n_joints

    def description(self):
        """The robot description (:class:`dreach.urdf.robot.Robot`)."""
        if self.robot is None:
            self.robot = chain_robot(self.n_joints) if self.kind == "chain" else builtin_robot(self.kind)
        return self.robot

    def pose(self, visit: Visit) -> TargetPose:
        """The pose of a visit's target."""
        return self.poses[(visit.phase, visit.target_id)]


# ------------------------------------------------------------------------------------ loading
def parse_ids(text: str | None) -> set[int] | None:
    """``"0-9,12"`` -> {0, ..., 9, 12}; None stays None."""
    if text is None:
        return None
    out: set[int] = set()
    try:
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            lo, _, hi = part.partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
            if b < a or a < 0:
                raise ValueError
            if b - a + len(out) > MAX_IDS:
                raise DreachError(f"render: --targets: at most {MAX_IDS} ids, got {text!r}")
            out.update(range(a, b + 1))
    except ValueError:
        raise DreachError(f"render: --targets: expected ids like 0-9,12, got {text!r}") from None
    if not out:
        raise DreachError(f"render: --targets: no ids in {text!r}")
    return out


def parse_size(text: str) -> tuple[int, int]:
    """``"480x360"`` -> (480, 360); both even (MP4's yuv420p needs it) and 32-4096."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise DreachError(f"render: --size: expected WIDTHxHEIGHT like 480x360, got {text!r}") from None
    if not (32 <= w <= 4096 and 32 <= h <= 4096) or w % 2 or h % 2:
        raise DreachError(f"render: --size: width and height must be even numbers from 32 to 4096, got {text!r}")
    return w, h


MAX_CSV_BYTES = 8 << 30  # a run's steps.csv; read whole, as pandas does


def _read_csv(path: Path, numeric: tuple[str, ...] = (), integer: tuple[str, ...] = ()) -> pd.DataFrame:
    """A run's CSV (a regular file within MAX_CSV_BYTES); the ``numeric`` columns present must be
    finite numbers, the ``integer`` ones whole numbers that fit int64: DreachError otherwise."""
    check_regular(path, "run output CSV", MAX_CSV_BYTES, DreachError)
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DreachError(f"{path}: cannot read ({excerpt(first, 80)})") from None
    for col in (*numeric, *integer):
        if col not in frame.columns:
            continue
        values = pd.to_numeric(frame[col], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if col in integer:
            bad |= (np.abs(values) > 2**53) | (values != np.round(values))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DreachError(f"{path}: column {col}, line {row + 2}: "
                              f"{excerpt(frame[col].iloc[row], 40)} is not a "
                              f"{'whole' if col in integer else 'finite'} number; was it edited?")
        frame[col] = values.astype(np.int64) if col in integer else values
    return frame


def load_replay(run_dir: Path, controller: str = "snn", seed: int | None = None,
                phase: str | None = None, targets: set[int] | None = None) -> Replay:
    """Read a run's outputs and select the visits a render shows.

    Args:
        run_dir: the output directory of ``dreach run`` / ``train`` / ``evaluate``.
        controller: ``snn``, ``ik`` or ``both`` (both: the test phase, SNN beside IK).
        seed: which run (default: the spec's first seed).
        phase: only this phase (default: every phase; the test phase for ``ik`` and ``both``).
        targets: only these target ids.
    """
    run_dir = Path(run_dir)
    spec_path = run_dir / "spec.resolved.yaml"
    if not spec_path.is_file():
        raise DreachError(f"{run_dir}: not a run directory (no spec.resolved.yaml)")
    spec = load_spec(spec_path)
    steps_path = run_dir / "steps.csv"
    if not steps_path.is_file():
        if not spec.output.steps_csv:
            raise DreachError(f"{steps_path}: not written, the run had output.steps_csv: false; "
                              "run it again with output.steps_csv: true to render it")
        raise DreachError(f"{steps_path}: not found (the run did not finish writing its outputs)")
    poses_path = run_dir / "target_poses.csv"
    if not poses_path.is_file():
        raise DreachError(f"{poses_path}: not found; the run was written by an older dreach, "
                          "run it again to render it")
    if controller not in ("snn", "ik", "both"):
        raise DreachError(f"render: --controller: got {controller!r}; allowed: snn, ik, both")
    seed = int(spec.runs.seeds[0]) if seed is None else int(seed)
    if seed not in [int(s) for s in spec.runs.seeds]:
        raise DreachError(f"render: --seed: {seed} is not a seed of this run; allowed: "
                          f"{', '.join(str(s) for s in spec.runs.seeds)}")
    names = ["snn", "ik"] if controller == "both" else [controller]
    if phase is None and controller != "snn":
        phase = "test"
    steps = _read_csv(steps_path, numeric=("angle_deg", "dist_deg"),
                      integer=("seed", "target_id", "step", "joint"))
    missing = [c for c in STEP_NEEDS if c not in steps.columns]
    if missing:
        raise DreachError(f"{steps_path}: missing columns {', '.join(missing)}; not a steps.csv of dreach")
    steps = steps[steps["seed"] == seed]
    panels = []
    for name in names:
        rows = steps[steps["controller"] == name]
        if phase is not None:
            rows = rows[rows["phase"] == phase]
        visits = [v for v in _visits(rows, spec.robot.dof)
                  if targets is None or v.target_id in targets]
        if not visits:
            what = f"controller {name}, seed {seed}" + (f", phase {phase}" if phase else "")
            what += ", the chosen --targets" if targets is not None else ""
            raise DreachError(f"{steps_path}: no steps for {what}")
        panels.append(visits)
    if controller == "both":
        panels = _pair(panels, steps_path)
    return Replay(run_dir, spec.robot.kind, spec.robot.n_joints, spec.robot.dof, panels,
                  _poses(_read_csv(poses_path, numeric=POSE_NUMBERS + tuple(
                      f"q{i + 1}_deg" for i in range(spec.robot.n_joints)), integer=("target_id",)),
                      spec.robot.n_joints, poses_path), describe(spec.robot))


def _visits(rows: pd.DataFrame, dof: int) -> list[Visit]:
    """Split one controller's rows (file order: visit by visit, step by step, joint by joint)."""
    if rows.empty:
        return []
    joint = rows["joint"].to_numpy()
    n = len(rows) // dof
    if len(rows) % dof or not np.array_equal(joint, np.tile(np.arange(dof), n)):
        raise DreachError("steps.csv: rows are not one per driven joint and step; was it edited?")
    head = rows.iloc[::dof]
    angle = rows["angle_deg"].to_numpy(dtype=float).reshape(n, dof)
    dist = rows["dist_deg"].to_numpy(dtype=float).reshape(n, dof).mean(axis=1)
    step = head["step"].to_numpy(dtype=np.int64)
    phase = head["phase"].astype(str).to_numpy()
    tid = head["target_id"].to_numpy(dtype=np.int64)
    reward = head["reward"].astype(str).to_numpy()
    ctrl = head["controller"].astype(str).to_numpy()
    new = np.ones(n, dtype=bool)
    new[1:] = (step[1:] == 0) | (phase[1:] != phase[:-1]) | (tid[1:] != tid[:-1])
    starts = np.flatnonzero(new).tolist() + [n]
    return [Visit(ctrl[a], phase[a], reward[a], int(tid[a]), step[a:b], angle[a:b], dist[a:b])
            for a, b in zip(starts[:-1], starts[1:])]


def _pair(panels: list[list[Visit]], path: Path) -> list[list[Visit]]:
    snn, ik = panels
    n = min(len(snn), len(ik))
    if [v.target_id for v in snn[:n]] != [v.target_id for v in ik[:n]]:
        raise DreachError(f"{path}: the SNN and IK test visits are not the same targets in the "
                          "same order; render them one at a time (--controller snn / ik)")
    return [snn[:n], ik[:n]]


def _poses(frame: pd.DataFrame, n_joints: int, path: Path) -> dict[tuple[str, int], TargetPose]:
    q_cols = [f"q{i + 1}_deg" for i in range(n_joints)]
    missing = [c for c in ["phase", "target_id", "x_m", "quat_w", *q_cols] if c not in frame.columns]
    if missing:
        raise DreachError(f"{path}: missing columns {missing[:3]} for a {n_joints}-joint robot")
    out: dict[tuple[str, int], TargetPose] = {}
    pos = frame[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    quat = frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(dtype=float)
    q = frame[q_cols].to_numpy(dtype=float)
    for k, (ph, tid) in enumerate(zip(frame["phase"].astype(str), frame["target_id"])):
        key = (ph, int(tid))
        if key in out and not np.allclose(out[key].pos_m, pos[k]):
            raise DreachError(f"{path}: phase {ph!r} names two different targets {tid} (a schedule "
                              "phase named like the test phase); rename it and run again")
        out[key] = TargetPose(pos[k], quat[k], q[k])
    return out


# ----------------------------------------------------------------------------------- frames
def frame_plan(replay: Replay, every: int) -> list[tuple[int, int]]:
    """(visit index, step index) of every frame: each visit's steps 0, K, 2K, ... (the visits
    of both panels run side by side, as long as the longer of the two)."""
    plan = []
    for v in range(len(replay.panels[0])):
        n = max(len(panel[v]) for panel in replay.panels)
        plan.extend((v, k) for k in range(0, n, every))
    return plan


def _camera(replay: Replay, width: int, height: int):
    """A fixed camera that sees the whole replay, and the radius (m) of the sphere it frames."""
    robot = replay.description()
    if replay.kind == "ur5":
        radius = 0.85 * UR5_REACH_M
        return Camera.framing([0.0, 0.0, 0.05], radius, width, height), radius
    # any other arm: a sphere around the targets and the joints of sampled steps
    points = [pose.pos_m[None] for pose in replay.poses.values()]
    for panel in replay.panels:
        for visit in panel:
            held = replay.pose(visit).q_deg[replay.dof:]
            for k in sorted(set(np.linspace(0, len(visit) - 1, 24).astype(int).tolist())):
                q = np.concatenate([visit.angle_deg[k], held])
                points.append(chain_link_positions(q) if robot.is_chain else joint_positions_m(robot, q))
    pts = np.vstack(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    # the chain's links are thin cylinders; other arms' links are bodies of ~10 % of their reach
    margin = (2 * chain_link_radius_m(replay.n_joints) if robot.is_chain
              else 0.1 * float(np.linalg.norm(hi - lo)))
    radius = max(float(np.linalg.norm(pts - center, axis=1).max()) + margin, 0.1)
    return Camera.framing(center, radius, width, height), radius


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the bitmap font, one size
        return ImageFont.load_default()


def _caption(draw, width: int, height: int, lines: list[str], font) -> None:
    pad = max(3, height // 90)
    line_h = font.getbbox("Ag")[3] + pad
    draw.rectangle([0, 0, width, 2 * pad + line_h * len(lines)], fill=CAPTION_BG)
    for i, text in enumerate(lines):
        draw.text((pad + 2, pad + i * line_h), text, font=font, fill=CAPTION_FG)


@dataclass
class FrameInfo:
    """What one panel of one frame shows."""

    controller: str
    phase: str
    target_id: int
    step: int
    mean_dist_deg: float
    ee_err_mm: float
    target_px: tuple[float, float]


def iter_frames(replay: Replay, size: tuple[int, int], every: int = 1, with_masks: bool = False,
                renderer: str = "tiny") -> Iterator[tuple[np.ndarray, list[FrameInfo], list]]:
    """Render the replay: yields (image (H, W, 3) uint8, per panel FrameInfo, per panel
    (segmentation mask: body id per pixel, the scene's image before the overlays) if
    ``with_masks``)."""
    width, height = size
    n_panels = len(replay.panels)
    pw = width // n_panels
    robot = replay.description()
    lower, upper = robot.lower_deg, robot.upper_deg
    camera, radius_m = _camera(replay, pw, height)
    scene = Scene(robot, marker_radius_m=0.045 * radius_m, renderer=renderer)
    font = _font(max(10, min(height // 26, pw // 24)))
    try:
        trails: list[list[np.ndarray]] = [[] for _ in range(n_panels)]
        last_visit = -1
        for v, k in frame_plan(replay, every):
            if v != last_visit:
                trails = [[] for _ in range(n_panels)]
                last_visit = v
            canvas = Image.new("RGB", (width, height))
            infos, masks = [], []
            for p, panel in enumerate(replay.panels):
                visit = panel[v]
                pose = replay.pose(visit)
                i = min(k, len(visit) - 1)  # a panel that has finished holds its last pose
                q = np.clip(np.concatenate([visit.angle_deg[i], pose.q_deg[replay.dof:]]),
                            lower, upper)
                scene.set_angles_deg(q)
                scene.set_target(pose.pos_m, pose.quat_xyzw)
                ee = scene.tool_position_m()
                if i == k:
                    trails[p].append(ee)
                rgb, seg = scene.render(camera)
                img = Image.fromarray(rgb)
                draw = ImageDraw.Draw(img)
                px, front = camera.project(np.array(trails[p]))
                pts = [tuple(x) for x, ok in zip(px.tolist(), front) if ok]
                if len(pts) > 1:
                    draw.line(pts, fill=TRAIL_RGB, width=max(2, height // 180), joint="curve")
                err_mm = 1000.0 * float(np.linalg.norm(ee - pose.pos_m))
                info = FrameInfo(visit.controller, visit.phase, visit.target_id,
                                 int(visit.step[i]), float(visit.mean_dist_deg[i]), err_mm,
                                 tuple(camera.project(pose.pos_m[None])[0][0]))
                done = " (done)" if i < k else ""
                label = LABELS.get(visit.controller, visit.controller)
                _caption(draw, pw, height, [
                    f"{label} | {visit.phase} ({visit.reward}) | target {visit.target_id}",
                    f"step {info.step}{done} | dist {info.mean_dist_deg:.1f} deg | EE {err_mm:.0f} mm",
                ], font)
                canvas.paste(img, (p * pw, 0))
                infos.append(info)
                masks.append((seg, rgb) if with_masks else None)
            if n_panels > 1:
                ImageDraw.Draw(canvas).line([(pw, 0), (pw, height)], fill=CAPTION_BG, width=2)
            yield np.asarray(canvas), infos, masks
    finally:
        scene.close()


@dataclass
class RenderResult:
    """What a render wrote and how fast it went."""

    out: Path
    frames: int
    render_s: float  # scene, overlay and caption
    wall_s: float  # everything, encoding included

    @property
    def render_fps(self) -> float:
        """Frames rendered per second (encoding excluded)."""
        return self.frames / self.render_s if self.render_s > 0 else math.inf


def render_run(run_dir: Path, out: Path | None = None, controller: str = "snn",
               targets: str | None = None, fps: float = 20.0, size: str = "480x360",
               every: int = 1, seed: int | None = None, phase: str | None = None,
               overwrite: bool = False, show_progress: bool = True,
               renderer: str = "tiny") -> RenderResult:
    """Replay ``run_dir`` into a GIF or MP4 (see the module docstring)."""
    start = time.perf_counter()
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / f"replay_{controller}.gif"
    if out.suffix.lower() not in FORMATS:
        raise DreachError(f"render: --out: {out}: unknown format; allowed: .gif, .mp4")
    if out.exists() and not overwrite:
        raise OutputError(f"{out}: exists; give --overwrite to replace it")
    if not 1 <= fps <= 60:
        raise DreachError(f"render: --fps: allowed 1-60, got {fps}")
    if every < 1:
        raise DreachError(f"render: --every: must be a positive integer, got {every}")
    if renderer not in ("tiny", "egl"):
        raise DreachError(f"render: --renderer: got {renderer!r}; allowed: tiny, egl")
    dims = parse_size(size)
    try:
        replay = load_replay(run_dir, controller, seed, phase, parse_ids(targets))
    except (KeyError, IndexError, TypeError, ValueError) as exc:  # outputs edited past the checks
        raise DreachError(f"{run_dir}: damaged run outputs ({type(exc).__name__}: "
                          f"{excerpt(str(exc), 80)}); run it again") from None
    n_frames = len(frame_plan(replay, every))
    render_s = 0.0

    def frames() -> Iterator[np.ndarray]:
        nonlocal render_s
        bar, close = _progress(n_frames, out.name, show_progress)
        try:
            t = time.perf_counter()
            for image, _, _ in iter_frames(replay, dims, every, renderer=renderer):
                render_s += time.perf_counter() - t
                bar()
                yield image
                t = time.perf_counter()
        finally:
            close()

    owner = OutputDir.attach(out.parent)  # a run's dir: the file is listed before it is written
    try:
        remove_stale_temporaries(out)  # a killed render's (none of a live one: they are locked)
        if owner is not None:
            owner.path(out.name, replace=overwrite)
        if out.suffix.lower() == ".gif":
            written = write_gif(frames(), out, fps, exact=(TRAIL_RGB, CAPTION_BG, CAPTION_FG, TARGET_RGB))
        else:
            written = write_mp4(frames(), out, fps, dims)
    finally:
        if owner is not None:
            owner.release()
    return RenderResult(out, written, render_s, time.perf_counter() - start)


def _progress(total: int, label: str, enabled: bool):
    """A rich progress bar on stderr; returns (advance, close)."""
    if not enabled:
        return (lambda: None), (lambda: None)
    # deferred: rich.progress (~0.1 s) loads only when a bar is shown
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    progress = Progress(TextColumn("[bold]render {task.description}"), BarColumn(),
                        MofNCompleteColumn(), TextColumn("frames"), TimeRemainingColumn(),
                        console=Console(stderr=True), transient=True)
    progress.start()
    task = progress.add_task(label, total=total)
    return (lambda: progress.advance(task)), progress.stop
