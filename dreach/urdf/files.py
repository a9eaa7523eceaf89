"""The files dreach generates for robots (resolved URDF copies, the chain's URDF): one folder per
user under the system's temporary directory, written only when their text changed."""

from __future__ import annotations

import atexit
import contextlib
import functools
import hashlib
import os
import shutil
import stat
import tempfile
import time
from importlib import metadata
from pathlib import Path

from ..exceptions import RobotError
from ..files.io import write_text_atomic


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
            os.utime(path)  # in use: not a stale copy (see prune_copies)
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


def file_key(*parts: object) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


STALE_COPY_S = 3600.0  # a copy of an edited URDF no process has touched for this long


def prune_copies(folder: Path, pattern: str, keep: Path) -> None:
    """Remove the older copies of one URDF (its earlier edits) not used for STALE_COPY_S, so
    generated files do not pile up under the temporary directory (a running process reads its
    copy when it starts; an hour later, none is being read)."""
    now = time.time()
    for old in folder.glob(pattern):
        if old != keep:
            with contextlib.suppress(OSError):
                if now - old.stat().st_mtime > STALE_COPY_S:
                    old.unlink()


