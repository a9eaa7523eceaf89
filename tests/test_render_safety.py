"""A render's output is whole or not there: an encoder's error keeps the old file and is one line,
ffmpeg stays quiet and dies with dreach, a killed render's temporaries go on the next render, and
damaged run outputs are one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tiny import ROOT, cli_lines, refused, tiny_spec

from dreach import render
from dreach.exceptions import OutputError
from dreach.runs import experiment
from dreach.spec import ExperimentSpec

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rs") / "run"
    spec = ExperimentSpec.model_validate(tiny_spec([5], evaluation={"targets": 1}))
    experiment.run(spec, out, show_progress=False)
    return out


def fake_ffmpeg(tmp_path: Path, body: str) -> Path:
    """An executable standing in for ffmpeg (its last argument is the output file)."""
    exe = tmp_path / "ffmpeg"
    exe.write_text(f"#!{sys.executable}\nimport sys, time\nout = sys.argv[-1]\n{body}\n")
    exe.chmod(0o755)
    return exe


def test_an_encoder_failure_at_the_trailer_keeps_the_old_mp4(run_dir, tmp_path, monkeypatch, capsys):
    import imageio_ffmpeg

    good = tmp_path / "v.mp4"
    render.render_run(run_dir, good, every=20, show_progress=False)
    before = good.read_bytes()
    exe = fake_ffmpeg(tmp_path, "sys.stdin.buffer.read()\nopen(out, 'wb').write(b'trunc')\n"
                      "sys.stderr.write('[mp4 @ 0x1] muxing trailer\\nav_interleaved_write_frame(): "
                      "No space left on device\\n')\nsys.exit(1)")
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(exe))
    line = refused(capsys, "render", str(run_dir), "--out", str(good), "--every", "20",
                   "--overwrite", "--no-progress", match="No space left on device")
    assert "ffmpeg failed" in line and "nothing replaced" in line
    assert good.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_an_encoder_that_stops_reading_is_an_error_not_a_hang(run_dir, tmp_path, monkeypatch):
    import imageio_ffmpeg

    exe = fake_ffmpeg(tmp_path, "sys.stderr.write('Unknown encoder libx264\\n')\nsys.exit(1)")
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", lambda: str(exe))
    with pytest.raises(OutputError, match="Unknown encoder"):
        render.render_run(run_dir, tmp_path / "v.mp4", every=20, show_progress=False)
    assert not (tmp_path / "v.mp4").exists()


def test_a_killed_renders_temporaries_go_with_the_next_render(run_dir, tmp_path):
    out = tmp_path / "v.gif"
    stale = tmp_path / ".v.gif.dreach-abc123.tmp"  # what a SIGKILLed render leaves
    stale.write_bytes(b"GIF89a half")
    stale_mp4 = tmp_path / ".w.mp4.dreach-xyz.tmp"
    stale_mp4.write_bytes(b"\x00\x00 half")
    render.render_run(run_dir, out, every=20, show_progress=False)
    render.render_run(run_dir, tmp_path / "w.mp4", every=20, show_progress=False)
    assert not stale.exists() and not stale_mp4.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.gif", "w.mp4"]


def test_ffmpeg_dies_with_a_killed_render(run_dir, tmp_path):
    exe = fake_ffmpeg(tmp_path, f"open({str(tmp_path / 'child.pid')!r}, 'w').write(str(__import__('os').getpid()))\n"
                      "time.sleep(600)")
    prelude = (f"import imageio_ffmpeg\nimageio_ffmpeg.get_ffmpeg_exe = lambda: {str(exe)!r}\n"
               "from dreach.cli import main\nsys.argv = ['dreach', *sys.argv[1:]]\nmain()\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", f"import sys\n{prelude}", "render", str(run_dir),
                             "--out", str(tmp_path / "v.mp4"), "--every", "20", "--no-progress"],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pid_file = tmp_path / "child.pid"
    deadline = time.monotonic() + 120
    while not (pid_file.exists() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    child = int(pid_file.read_text())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(100):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        with open(f"/proc/{child}/stat") as fh:
            if fh.read().split(")")[-1].split()[0] == "Z":
                break  # dead, waiting to be reaped by init
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("ffmpeg outlived its parent")
    cli_out = subprocess.run([sys.executable, "-m", "dreach.cli", "render", str(run_dir), "--out",
                              str(tmp_path / "v.mp4"), "--every", "20", "--no-progress"],
                             env=env, cwd=ROOT, capture_output=True, text=True)  # the same --out
    assert cli_out.returncode == 0, cli_out.stderr
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize("damage", [
    lambda t: t.replace(",0,", ",x,", 1),  # a word where a joint index goes
    lambda t: t[: len(t) // 2],  # cut in the middle of a row
    lambda t: "\ufeff" + t.replace(",", ";"),  # another separator
    lambda t: t.replace(",0,", ",99999999999999999999999,", 1),
])
def test_a_damaged_steps_csv_is_one_line(run_dir, tmp_path, capsys, damage):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    steps = copy / "steps.csv"
    steps.write_text(damage(steps.read_text()))
    code, _, err = cli_lines(capsys, "render", str(copy), "--out", str(tmp_path / "v.gif"),
                             "--no-progress")
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0], err
    assert not (tmp_path / "v.gif").exists()
