"""dreach render: frame counts, moving frames, the target where the camera projects it, videos that
decode back, the replay's own outputs (poses, pathway weights), the GUI under Xvfb, Fig. 9 labels."""

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from PIL import Image

from dreach import render
from dreach.arms.sim.chain import chain_fk
from dreach.arms.sim.scene import Camera, Scene, chain_link_positions
from dreach.runs import experiment
from dreach.snn.coding import pathway_means
from dreach.spec import ExperimentSpec

ROOT = Path(__file__).resolve().parents[1]
EVERY = 3


def _spec_data(out: Path, **over) -> dict:
    data = {
        "name": "render_tiny",
        "robot": {"kind": "ur5", "dof": 2},  # 2 driven joints, 4 held at their IK angles
        "dataset": {"train": {"n": 100, "seed": 1, "path": str(ROOT / "data/ur5_train.csv")},
                    "test": {"n": 100, "seed": 2, "path": str(ROOT / "data/ur5_test.csv")}},
        "schedule": [{"reward": "towards", "steps": 30}],
        "metrics": {"hold_steps": 5, "miss_reset_steps": 5, "timeout_steps": 25},
        "evaluation": {"targets": 3, "baseline": True},
        "runs": {"seeds": [5]},
        "output": {"dir": str(out), "plots": False},
    }
    data.update(over)
    return data


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "run"
    experiment.run(ExperimentSpec.model_validate(_spec_data(out)), out, show_progress=False)
    return out


def _expected_frames(steps: pd.DataFrame, controllers: list[str], phase: str | None, every: int) -> int:
    """Frames from steps.csv by a plain loop: per visit (a new target or step 0), ceil(n / every) of
    the longest panel."""
    lengths = []
    for name in controllers:
        rows = steps[(steps["controller"] == name) & (steps["joint"] == 0)]
        if phase:
            rows = rows[rows["phase"] == phase]
        visits, prev = [], None
        for step, tid, ph in zip(rows["step"], rows["target_id"], rows["phase"]):
            if prev is None or step == 0 or (tid, ph) != prev:
                visits.append(0)
            visits[-1] += 1
            prev = (tid, ph)
        lengths.append(visits)
    return sum(math.ceil(max(n) / every) for n in zip(*lengths))


def test_gif_has_one_frame_per_kth_step_and_decodes_back(run_dir, tmp_path):
    steps = pd.read_csv(run_dir / "steps.csv")
    res = render.render_run(run_dir, tmp_path / "a.gif", controller="snn", every=EVERY,
                            size="320x240", show_progress=False)
    expected = _expected_frames(steps, ["snn"], None, EVERY)
    assert res.frames == expected
    replay = render.load_replay(run_dir, "snn")
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == expected
        assert im.size == (320, 240)
        # every decoded frame (a changed box over the previous one) is the rendered frame, up to
        # the 255-colour palette
        for k, (frame, _, _) in enumerate(render.iter_frames(replay, (320, 240), every=EVERY)):
            im.seek(k)
            err = np.abs(np.asarray(im.convert("RGB")).astype(int) - frame)
            assert err.mean() < 6.0 and np.percentile(err, 99) < 40, k


def test_mp4_side_by_side_decodes_back_with_the_same_frames_and_size(run_dir, tmp_path):
    import imageio_ffmpeg

    steps = pd.read_csv(run_dir / "steps.csv")
    res = render.render_run(run_dir, tmp_path / "b.mp4", controller="both", every=EVERY,
                            size="480x240", fps=10, show_progress=False)
    expected = _expected_frames(steps, ["snn", "ik"], "test", EVERY)
    assert res.frames == expected
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "b.mp4"))
    meta = reader.__next__()
    assert tuple(meta["size"]) == (480, 240)
    assert sum(1 for _ in reader) == expected


def test_consecutive_frames_differ_while_the_arm_moves(run_dir):
    replay = render.load_replay(run_dir, "snn", phase="test")
    moved = changed = 0
    prev = None
    for image, infos, _ in render.iter_frames(replay, (240, 180), every=1):
        if prev is not None:
            p_img, p_info = prev
            same_visit = (p_info.target_id, p_info.phase) == (infos[0].target_id, infos[0].phase)
            if same_visit and infos[0].step == p_info.step + 1:
                visit = next(v for v in replay.panels[0] if v.target_id == infos[0].target_id)
                if np.abs(visit.angle_deg[infos[0].step] - visit.angle_deg[p_info.step]).max() > 0.5:
                    moved += 1
                    scene_rows = slice(60, None)  # below the caption, which changes every step
                    changed += bool(np.any(image[scene_rows] != p_img[scene_rows]))
        prev = (image, infos[0])
    assert moved > 10
    assert changed == moved


def test_the_sphere_is_where_the_camera_projects_the_target():
    scene = Scene("ur5", 6)
    try:
        scene.set_angles_deg(np.zeros(6))
        target = np.array([-0.25, 0.45, 0.5])  # well away from the arm at its zero pose
        scene.set_target(target, [0.0, 0.0, 0.0, 1.0])
        cam = Camera.framing([0.0, 0.0, 0.05], 0.8, 480, 360)
        rgb, seg = scene.render(cam)
        px, front = cam.project(target[None])
        assert front.all()
        cx, cy = (int(v) for v in px[0])
        r, g, b = (int(v) for v in rgb[cy, cx])
        assert r > 100 and r > 3 * g and r > 3 * b  # the sphere's red (shaded)
        assert seg[cy, cx] == scene.marker[0]
        far = rgb[cy, min(cx + 60, 479)].astype(int)  # 60 px to the right: background, not red
        assert not (far[0] > 100 and far[0] > 3 * far[1])
    finally:
        scene.close()


def test_replayed_frames_show_the_sphere_at_each_targets_projection_and_the_run_ee_error(run_dir):
    replay = render.load_replay(run_dir, "both")
    targets = pd.read_csv(run_dir / "targets.csv")
    seen = hits = 0
    last: dict = {}
    for _, infos, masks in render.iter_frames(replay, (480, 240), every=1, with_masks=True):
        for info, (mask, raw) in zip(infos, masks):
            x, y = (int(v) for v in info.target_px)
            body = mask[y, x]  # bodies: 0 the arm, 1 the sphere, 2-4 its orientation axes
            seen += 1
            if body == 1:
                hits += 1
                r, g, b = (int(v) for v in raw[y, x])  # the scene, before trail and caption
                assert r > 100 and r > 3 * g and r > 3 * b
            else:
                assert body in (0, 2, 3, 4)  # hidden by the arm or by an axis pointing at us
            last[(info.controller, info.target_id)] = info.ee_err_mm
    assert hits > 0.5 * seen
    # the end-effector error at each visit's last step is the run's own (targets.csv, FK in the run)
    test = targets[targets["phase"] == "test"]
    for row in test.itertuples():
        assert last[(row.controller, row.target_id)] == pytest.approx(row.ee_pos_err_mm, abs=0.05)


def test_target_poses_hold_the_held_joints_and_each_targets_pose(run_dir):
    poses = pd.read_csv(run_dir / "target_poses.csv")
    data = pd.read_csv(ROOT / "data/ur5_test.csv")
    test = poses[poses["phase"] == "test"].set_index("target_id")
    assert sorted(test.index) == [0, 1, 2]
    ref = data.set_index("id").loc[test.index]
    for col in ["x_m", "y_m", "z_m", "quat_w", "q3_deg", "q6_deg"]:
        np.testing.assert_allclose(test[col], ref[col], atol=1e-6)


def test_pathway_means_match_a_plain_loop_and_the_up_down_means(run_dir):
    rng = np.random.default_rng(1)
    w = rng.uniform(0, 10, (2, 3, 8, 6))  # N_s = 4, N_a = 3
    got = pathway_means(w)
    for b in range(2):
        for j in range(3):
            ref = [w[b, j, :4, :3].mean(), w[b, j, :4, 3:].mean(), w[b, j, 4:, :3].mean(),
                   w[b, j, 4:, 3:].mean()]
            np.testing.assert_allclose(got[b, j], ref, rtol=1e-12)
    steps = pd.read_csv(run_dir / "steps.csv")
    snn = steps[steps["controller"] == "snn"]
    # equal sensory populations: the mean onto up is the mean of the two pathways onto up
    np.testing.assert_allclose((snn["w_smaller_up"] + snn["w_greater_up"]) / 2, snn["w_mean_up"],
                               atol=2e-6)
    np.testing.assert_allclose((snn["w_smaller_down"] + snn["w_greater_down"]) / 2,
                               snn["w_mean_down"], atol=2e-6)


def test_a_render_into_the_run_dir_is_in_its_manifest_and_goes_with_overwrite(run_dir, tmp_path):
    import json

    from dreach.files.outdir import OutputDir

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    res = render.render_run(run, targets="0", phase="test", every=10, size="160x120",
                            show_progress=False)
    assert res.out == run / "replay_snn.gif" and res.out.is_file()
    listed = json.loads((run / "manifest.json").read_text())["files"]
    assert "replay_snn.gif" in listed and "target_poses.csv" in listed
    OutputDir.claim(run, "run", "another", overwrite=True).release()  # what run --overwrite does
    assert not (run / "replay_snn.gif").exists() and not (run / "target_poses.csv").exists()


def test_a_urdf_arm_replays_with_its_own_fk(tmp_path):
    """The Panda (kind urdf): the sphere where the camera projects each target and, at each visit's
    last step, the render's end-effector error equal to the run's (targets.csv)."""
    out = tmp_path / "panda"
    data = _spec_data(out, robot={"kind": "urdf", "name": "panda", "dof": 2},
                      dataset={"train": {"n": 10, "seed": 1, "path": str(ROOT / "data/panda_train.csv")},
                               "test": {"n": 25, "seed": 2, "path": str(ROOT / "data/panda_test.csv")}},
                      schedule=[{"reward": "towards", "steps": 10}],
                      evaluation={"targets": 2, "baseline": True})
    experiment.run(ExperimentSpec.model_validate(data), out, show_progress=False)
    replay = render.load_replay(out, "both")
    seen = hits = 0
    last: dict = {}
    for _, infos, masks in render.iter_frames(replay, (320, 160), every=1, with_masks=True):
        for info, (mask, _) in zip(infos, masks):
            x, y = (int(v) for v in info.target_px)
            seen += 1
            hits += mask[y, x] == 1  # bodies: 0 the arm, 1 the sphere, 2-4 its axes
            last[(info.controller, info.target_id)] = info.ee_err_mm
    assert hits > 0.5 * seen
    test = pd.read_csv(out / "targets.csv").query("phase == 'test'")
    assert len(test) == 4
    for row in test.itertuples():
        assert last[(row.controller, row.target_id)] == pytest.approx(row.ee_pos_err_mm, abs=0.05)


def test_egl_draws_what_tinyrenderer_draws():
    from dreach.exceptions import DreachError

    try:
        egl = Scene("ur5", 6, renderer="egl")
    except DreachError as exc:
        pytest.skip(f"no EGL here: {exc}")
    tiny = Scene("ur5", 6)
    try:
        cam = Camera.framing([0.0, 0.0, 0.05], 0.8, 320, 240)
        masks = []
        for scene in (egl, tiny):
            scene.set_angles_deg([30.0, -60.0, 80.0, -40.0, 90.0, 0.0])
            scene.set_target([-0.25, 0.45, 0.5], [0.0, 0.0, 0.0, 1.0])
            masks.append(scene.render(cam)[1])
        for body in (egl.body, egl.marker[0]):  # the arm and the sphere: same size, same place
            (ey, ex), (ty, tx) = (np.nonzero(m == body) for m in masks)
            assert len(ey) > 20 and abs(len(ey) - len(ty)) < 0.1 * len(ty)
            assert abs(ex.mean() - tx.mean()) < 1.5 and abs(ey.mean() - ty.mean()) < 1.5
    finally:
        egl.close()
        tiny.close()


@pytest.mark.parametrize("n", [13, 64])
def test_generated_chains_render_with_the_tip_where_the_fk_puts_it(n):
    q = np.random.default_rng(n).uniform(-50, 50, n)
    pts = chain_link_positions(q)
    np.testing.assert_allclose(pts[-1], chain_fk(q)[0], atol=1e-12)
    scene = Scene("chain", n)
    try:
        scene.set_angles_deg(q)
        center = (pts.min(axis=0) + pts.max(axis=0)) / 2
        cam = Camera.framing(center, float(np.linalg.norm(pts - center, axis=1).max()) + 0.1, 320, 240)
        _, seg = scene.render(cam)
        # the middle of every 4th link is drawn by the chain's body (or hidden behind another link)
        mids, front = cam.project((pts[:-1] + pts[1:]) / 2)
        inside = [(int(x), int(y)) for (x, y), ok in zip(mids, front) if ok and 0 <= x < 320 and 0 <= y < 240]
        assert len(inside) >= 0.9 * n
        assert all(seg[y, x] == scene.body for x, y in inside[::4])
    finally:
        scene.close()


def test_render_errors_are_one_line_naming_the_option(run_dir, tmp_path):
    off = tmp_path / "off"
    off.mkdir()
    data = yaml.safe_load((run_dir / "spec.resolved.yaml").read_text())
    data["output"]["steps_csv"] = False
    (off / "spec.resolved.yaml").write_text(yaml.safe_dump(data))
    cases = [
        ([str(off)], "output.steps_csv"),
        ([str(run_dir), "--out", str(tmp_path / "x.avi")], "--out"),
        ([str(run_dir), "--size", "481x360"], "--size"),
        ([str(run_dir), "--targets", "9-1"], "--targets"),
        ([str(run_dir), "--controller", "nest"], "--controller"),
    ]
    for args, needle in cases:
        proc = subprocess.run([sys.executable, "-m", "dreach.cli", "render", *args, "--no-progress"],
                              capture_output=True, text=True, cwd=ROOT)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], proc.stderr
    existing = tmp_path / "mine.gif"
    existing.write_bytes(b"not yours")
    proc = subprocess.run([sys.executable, "-m", "dreach.cli", "render", str(run_dir), "--out",
                           str(existing), "--no-progress"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr
    assert existing.read_bytes() == b"not yours"


# ----------------------------------------------------------------------------------- the GUI
def _start_xvfb(*extra: str):
    """An Xvfb display (``:N``) and its process, or None when Xvfb is not installed."""
    if shutil.which("Xvfb") is None:
        return None, None
    read, write = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "800x600x24",
                             "-nolisten", "tcp", *extra], pass_fds=(write,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(write)
    with os.fdopen(read) as handle:
        number = handle.readline().strip()
    if not number:
        proc.kill()
        return None, None
    return f":{number}", proc


def _sphere_and_arm(shot: np.ndarray) -> bool:
    """The dreach view (the GUI's plain background, no side panels) with a red blob (the sphere)
    and the arm's light grey."""
    r, g, b = (shot[..., k].astype(int) for k in range(3))
    background = (np.abs(r - 178) < 12) & (np.abs(g - 178) < 12) & (np.abs(b - 204) < 12)
    red = (r > 90) & (r > 2.5 * g) & (r > 2.5 * b)  # the shaded sphere
    grey = (r >= 150) & (r <= 250) & (np.abs(r - g) < 12) & (np.abs(g - b) < 12)
    if background.mean() < 0.8 or red.sum() < 20 or grey.sum() < 300:
        return False
    ys, xs = np.nonzero(red)
    h, w = ys.max() - ys.min() + 1, xs.max() - xs.min() + 1
    return red.sum() > 0.5 * h * w  # a disc fills its box (pi/4), the world's red axis line does not


def test_run_gui_shows_the_arm_and_the_target_sphere(tmp_path):
    from PIL import ImageGrab

    display, xvfb = _start_xvfb()
    if display is None:
        if not os.environ.get("DISPLAY"):
            pytest.skip("no display can be made: Xvfb (Debian package xvfb) is not installed "
                        "and DISPLAY is not set")
        display = os.environ["DISPLAY"]
    spec = tmp_path / "gui.yaml"
    data = _spec_data(tmp_path / "out", schedule=[{"reward": "towards", "steps": 60}],
                      evaluation={"targets": 1, "baseline": False})
    data["robot"]["dof"] = 6
    spec.write_text(yaml.safe_dump(data))
    env = {**os.environ, "DISPLAY": display}
    run = subprocess.Popen([sys.executable, "-m", "dreach.cli", "run", str(spec), "--gui", "--realtime",
                            "--no-progress"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True)
    found = False
    try:
        deadline = time.monotonic() + 240
        while run.poll() is None and time.monotonic() < deadline and not found:
            time.sleep(0.5)
            try:
                shot = np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))
            except OSError:
                continue
            found = _sphere_and_arm(shot)
            if found:
                Image.fromarray(shot).save(tmp_path / "gui.png")
        if not found and run.poll() is not None:
            said = run.stderr.read()
            if run.returncode == 2 and "cannot open its OpenGL window" in said:
                # dreach's own check found pybullet's GUI unusable here (tested below with GLX off)
                pytest.skip(f"pybullet's GUI cannot start on this Xvfb: {said.strip()}")
            raise AssertionError(f"the run ended (exit {run.returncode}) before a screenshot showed "
                                 f"the arm and the sphere: {said[-2000:]}")
        assert found, "no screenshot showed the arm and the sphere"
        assert run.wait(timeout=240) == 0, run.stderr.read()
    finally:
        if run.poll() is None:
            run.kill()
        if xvfb is not None:
            xvfb.kill()
            xvfb.wait()


def test_run_gui_where_opengl_cannot_start_is_one_line_and_the_run_is_marked_failed(tmp_path):
    """pybullet's GUI ends the process from C (exit 0, nothing said) where the display has no GLX:
    dreach tries it in a child first, so the user reads one line and the manifest says failed.

    dreach runs in a subprocess here, not in-process like test_one_line_cli.py's display test: were
    the child's check gone, pybullet would end the test process itself with exit 0 (measured:
    plain pytest then reports nothing and exits 0)."""
    display, xvfb = _start_xvfb("-extension", "GLX")
    if display is None:
        pytest.skip("Xvfb (Debian package xvfb) is not installed: no display without GLX can be made")
    try:
        spec = tmp_path / "gui.yaml"
        spec.write_text(yaml.safe_dump(_spec_data(tmp_path / "out")))
        env = {**os.environ, "DISPLAY": display}
        proc = subprocess.run([sys.executable, "-m", "dreach.cli", "run", str(spec), "--gui",
                               "--no-progress"], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=240)
    finally:
        xvfb.kill()
        xvfb.wait()
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: robot.gui: pybullet cannot open its OpenGL "
                                                 "window")
    quoted = lines[0].split(" (", 1)[1].split(");", 1)[0]  # pybullet's own last line
    assert quoted and not quoted.startswith("exit code"), lines[0]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["status"] == "failed"


def test_run_gui_without_a_display_is_one_line_naming_the_option(tmp_path):
    spec = tmp_path / "gui.yaml"
    spec.write_text(yaml.safe_dump(_spec_data(tmp_path / "out")))
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    proc = subprocess.run([sys.executable, "-m", "dreach.cli", "run", str(spec), "--gui", "--no-progress"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "robot.gui" in lines[0] and "xvfb-run" in lines[0], proc.stderr
    assert not (tmp_path / "out" / "steps.csv").exists()


# ------------------------------------------------------------------------------------ Fig. 9
def test_fig9_phase_labels_do_not_overlap(tmp_path):
    from dreach.runs.plots import plot_fig9

    lengths = {"train1": 400, "train2": 6, "train3": 5, "train4": 7, "test": 300}
    rows = []
    for name, n in lengths.items():
        for k in range(n):
            rows.append({"phase": name, "reward": "towards", "angle_deg": k, "target_deg": 0.0,
                         "dist_deg": 1.0, "dopamine": 0.0, "w_smaller_up": 1.0, "w_smaller_down": 2.0,
                         "w_greater_up": 3.0, "w_greater_down": 4.0})
    boxes = plot_fig9(pd.DataFrame(rows), tmp_path / "fig9.png")
    assert len(boxes) == len(lengths)
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            apart = a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]
            assert apart, (a, b)
    assert Image.open(tmp_path / "fig9.png").size[0] > 500
