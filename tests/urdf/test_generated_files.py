"""Generated robot files (chain URDFs, render meshes) live in one per-user folder that every
dreach process reuses: processes that die without exit handlers leave no folders behind."""

import os
import subprocess
import sys
from pathlib import Path

MAKE_CHAIN = "from dreach.urdf.describe import chain_robot; print(chain_robot(3).urdf_path)"


def _run(tmp: Path, code: str) -> str:
    env = {**os.environ, "TMPDIR": str(tmp)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.strip()


def test_processes_share_one_folder_and_leave_nothing_else(tmp_path):
    first = Path(_run(tmp_path, MAKE_CHAIN))
    assert Path(_run(tmp_path, MAKE_CHAIN)) == first  # a second process: the same file
    # a process killed at once (no exit handlers run) after writing its files
    killed = subprocess.run(
        [sys.executable, "-c", MAKE_CHAIN + "; import os, signal; os.kill(os.getpid(), signal.SIGKILL)"],
        env={**os.environ, "TMPDIR": str(tmp_path)}, capture_output=True, text=True, timeout=120)
    assert killed.returncode == -9
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"dreach-generated-{os.getuid()}"]
    folder = tmp_path / f"dreach-generated-{os.getuid()}"
    assert first.parent == folder and first.read_text().startswith("<?xml")
    assert sorted(p.name for p in folder.iterdir()) == ["chain3.urdf"]  # no temporary files left


def test_unchanged_files_are_not_rewritten_and_changed_ones_are(tmp_path):
    from dreach.urdf.files import write_generated

    path = tmp_path / "x.urdf"
    write_generated(path, "<robot/>")
    ino = path.stat().st_ino
    write_generated(path, "<robot/>")
    assert path.stat().st_ino == ino  # same content: left alone
    write_generated(path, "<robot name='b'/>")
    assert path.read_text() == "<robot name='b'/>" and path.stat().st_ino != ino  # replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.urdf"]


def test_a_folder_writable_by_others_is_not_used(tmp_path):
    shared = tmp_path / f"dreach-generated-{os.getuid()}"
    shared.mkdir()
    shared.chmod(0o777)
    path = Path(_run(tmp_path, MAKE_CHAIN))
    assert path.parent != shared and not any(shared.iterdir())
