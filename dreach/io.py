"""File output that never leaves a half-written file: write to a temporary file, then rename."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .exceptions import OutputError


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) or raise OutputError naming it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create output directory ({exc.strerror})") from None
    if not os.access(path, os.W_OK):
        raise OutputError(f"{path}: output directory is not writable")
    return path


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    If the body raises (or the process is interrupted), ``path`` keeps its old content, if any.
    """
    target = Path(path)
    ensure_writable_dir(target.parent if str(target.parent) else Path("."))
    if target.is_dir():
        raise OutputError(f"{target}: is a directory, expected a file name free for dreach")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would give
        with os.fdopen(fd, mode, newline="" if "b" not in mode else None) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as handle:
        handle.write(text)


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON atomically (stable bytes for equal objects)."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def package_versions(*names: str) -> dict[str, str]:
    """Installed versions of the named distributions ('missing' when absent)."""
    from importlib import metadata

    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "missing"
    return out


# ------------------------------------------------------------------------------ stable .npz
def write_npz_atomic(path: str | os.PathLike[str], arrays: dict) -> None:
    """Write ``arrays`` as an uncompressed .npz with fixed zip timestamps and sorted keys.

    ``np.savez`` stamps each member with the current time, so equal arrays give other bytes a
    second later; this writer gives the same bytes for the same arrays (and ``np.load`` reads it).
    """
    import zipfile

    import numpy as np

    with atomic_open(path, "wb") as handle, zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(arrays[key]), allow_pickle=False)


def read_npz(path: str | os.PathLike[str], what: str = "checkpoint") -> dict:
    """Every array of an .npz (no pickles); WeightsError naming the file if it cannot be read."""
    import numpy as np

    from .exceptions import WeightsError

    p = Path(path)
    if p.is_dir():
        raise WeightsError(f"{p}: is a directory, expected a {what} (.npz)")
    try:
        with np.load(p, allow_pickle=False) as npz:
            out = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise WeightsError(f"{p}: {what} file not found") from None
    except Exception as exc:  # noqa: BLE001 - whatever np.load raises on bad bytes (a damaged
        # zip, a bad .npy header: SyntaxError or tokenize.TokenError from its literal parser, ...)
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise WeightsError(f"{p}: not a readable .npz {what} ({first})") from None
    if not out:
        raise WeightsError(f"{p}: the .npz holds no arrays; expected a dreach {what}")
    return out


# ------------------------------------------------------------------------ owned output dirs
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "dreach-output-dir"
# Files every dreach version before manifests listed their files wrote (removable by --overwrite).
LEGACY_FILES = ("targets.csv", "steps.csv", "target_poses.csv", "weights.npz", "spec.resolved.yaml",
                MANIFEST, "reached.png", "fig9_joint0.png", "fig8.csv", "fig8.png", "bench.csv",
                "bench.json", "bench.png", "bench.md")


class OutputDir:
    """An output directory owned by one run: its manifest lists every file dreach wrote there.

    :meth:`claim` refuses a directory that holds another run's outputs unless asked to resume it
    (same command and spec sha256) or to overwrite it (which removes only the listed files).
    Every file is registered (manifest rewritten) before it is written, so a kill at any moment
    leaves nothing that a later ``--overwrite`` or ``--resume`` does not find, and temporary
    files of registered names (``.NAME.*.tmp``) are removed on every claim.
    """

    def __init__(self, path: Path, manifest: dict, resumed: bool, lock_fd: int | None = None) -> None:
        self.root = path
        self.manifest = manifest
        self.resumed = resumed
        self._lock_fd = lock_fd

    @staticmethod
    def _lock(root: Path) -> int:
        """An exclusive flock on the directory itself: two processes never write into one dir."""
        import fcntl

        fd = os.open(root, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(f"{root}: another dreach process is writing into this directory; wait "
                              "for it or give another --out") from None
        return fd

    def release(self) -> None:
        """Let another process claim the directory (the OS also does so when this one dies)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # ---------------------------------------------------------------------- claiming
    @classmethod
    def claim(cls, path: str | os.PathLike[str], command: str, spec_sha256: str, *,
              resume: bool = False, overwrite: bool = False, planned: tuple[str, ...] = (),
              inputs: tuple[str | os.PathLike[str], ...] = (), resume_hint: str = "",
              resumable: bool = True) -> OutputDir:
        """Take ``path`` for a run of ``command`` (see the class docstring); OutputError if not."""
        root = Path(path)
        if root.exists() and not root.is_dir():
            raise OutputError(f"{root}: is a file, expected an output directory")
        ensure_writable_dir(root)
        lock = cls._lock(root)
        try:
            return cls._claim_locked(root, lock, command, spec_sha256, resume, overwrite, planned,
                                     inputs, resume_hint, resumable)
        except BaseException:
            os.close(lock)
            raise

    @classmethod
    def attach(cls, path: str | os.PathLike[str]) -> OutputDir | None:
        """The existing output dir at ``path``, locked, to add a file derived from its run (what
        ``dreach render`` writes there); None if it holds no manifest (not an output dir)."""
        root = Path(path)
        if not (root / MANIFEST).is_file():
            return None
        lock = cls._lock(root)
        try:
            return cls(root, cls._read_manifest(root), resumed=True, lock_fd=lock)
        except BaseException:
            os.close(lock)
            raise

    @classmethod
    def _claim_locked(cls, root: Path, lock: int, command: str, spec_sha256: str, resume: bool,
                      overwrite: bool, planned: tuple[str, ...], inputs, resume_hint: str,
                      resumable: bool) -> OutputDir:
        old = cls._read_manifest(root)
        listed = set(old["files"]) if old else set()
        touched = {(root / n).resolve() for n in (*planned, *listed, MANIFEST)}
        for inp in inputs:
            if inp is not None and Path(inp).resolve() in touched:
                raise OutputError(f"{inp}: is an input of this command and a file dreach writes in "
                                  f"{root}; give another --out (inputs are never modified)")
        if old is None:
            if resume:
                raise OutputError(f"{root}: nothing to resume (no {MANIFEST} of an earlier run); "
                                  "drop --resume to start")
            taken = [n for n in planned if (root / n).exists()]
            if taken:
                raise OutputError(f"{root}: holds {taken[0]}, not written by dreach (no {MANIFEST}); "
                                  "give another --out")
            return cls._fresh(root, command, spec_sha256, lock)
        if resume:
            if old.get("command") != command or old.get("spec_sha256") != spec_sha256:
                what = ("command " + str(old.get("command"))) if old.get("command") != command \
                    else "spec (its sha256 differs)"
                raise OutputError(f"{root}: cannot resume: the earlier run used another {what}; "
                                  "pass --overwrite to start over or give another --out")
            out = cls(root, old, resumed=True, lock_fd=lock)
            out.remove_temporaries()
            return out
        if overwrite:
            cls(root, old, resumed=False).remove_files()
            return cls._fresh(root, command, spec_sha256, lock)
        status = old.get("status", "complete")
        resume_txt = f"pass --resume to continue it{resume_hint}, " if resumable else "pass "
        raise OutputError(f"{root}: holds the outputs of another run ({old.get('command')}, {status}); "
                          f"{resume_txt}--overwrite to replace it (removes only the files dreach "
                          "wrote there), or give another --out")

    @classmethod
    def _fresh(cls, root: Path, command: str, spec_sha256: str, lock: int) -> OutputDir:
        out = cls(root, {"format": MANIFEST_FORMAT, "command": command, "spec_sha256": spec_sha256,
                         "status": "running", "files": [MANIFEST]}, resumed=False, lock_fd=lock)
        out.save_manifest()
        return out

    @staticmethod
    def _read_manifest(root: Path) -> dict | None:
        path = root / MANIFEST
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_bytes().decode("utf-8"))
        except (OSError, ValueError, UnicodeDecodeError):
            raise OutputError(f"{path}: damaged manifest; remove the directory's dreach files by "
                              "hand or give another --out") from None
        if not isinstance(data, dict):
            raise OutputError(f"{path}: not a dreach manifest; give another --out")
        files = data.get("files")
        if files is None:  # written before manifests listed their files
            files = [n for n in LEGACY_FILES if (root / n).exists()] + [MANIFEST]
        if not isinstance(files, list) or not all(
                isinstance(f, str) and f and "\x00" not in f and not Path(f).is_absolute()
                and ".." not in Path(f).parts for f in files):
            raise OutputError(f"{path}: files: not a list of names inside the directory; give "
                              "another --out")
        data["files"] = sorted(set(files) | {MANIFEST})
        return data

    # ---------------------------------------------------------------------- files
    def path(self, name: str) -> Path:
        """The path of output ``name`` (relative), registered in the manifest before any write."""
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise OutputError(f"{name}: output names must stay inside {self.root}")
        if name not in self.manifest["files"]:
            self.manifest["files"] = sorted({*self.manifest["files"], name})
            self.save_manifest()
        target = self.root / name
        if target.is_dir():
            raise OutputError(f"{target}: is a directory, expected a file name free for dreach")
        return target

    def update(self, **fields: Any) -> None:
        """Set manifest fields (status, wall_s, ...) and rewrite it atomically."""
        self.manifest.update(fields)
        self.save_manifest()

    def save_manifest(self) -> None:
        """Rewrite manifest.json atomically."""
        write_json_atomic(self.root / MANIFEST, self.manifest)

    def remove_temporaries(self) -> None:
        """Remove leftover temporary files of every registered name (a killed run's)."""
        for name in self.manifest["files"]:
            p = self.root / name
            if p.parent.is_dir():
                for tmp in p.parent.glob(f".{p.name}.*.tmp"):
                    with contextlib.suppress(OSError):
                        tmp.unlink()

    def remove_files(self) -> None:
        """Remove every file the manifest lists (and their temporaries, then empty subdirs)."""
        self.remove_temporaries()
        dirs = set()
        for name in self.manifest["files"]:
            p = self.root / name
            if p.is_file() or p.is_symlink():
                try:
                    p.unlink()
                except OSError as exc:
                    raise OutputError(f"{p}: cannot remove ({exc.strerror})") from None
            if len(Path(name).parts) > 1:
                dirs.add(p.parent)
        for d in sorted(dirs, key=lambda x: -len(x.parts)):
            with contextlib.suppress(OSError):
                d.rmdir()
        self.manifest["files"] = [MANIFEST]


# ------------------------------------------------------------------------------------ signals
class Interrupted(BaseException):
    """A stop asked by a signal (SIGINT, SIGTERM, SIGHUP); ``exit_code`` is 128 + its number.

    Not a KeyboardInterrupt, so that no layer between the signal and :func:`dreach.cli.main`
    (typer turns KeyboardInterrupt into a silent exit 130) swallows which signal it was.
    """

    def __init__(self, signum: int) -> None:
        import signal

        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


class StopFlag:
    """Turns SIGINT/SIGTERM/SIGHUP into a request the closed loop reads between cycles.

    Inside ``with StopFlag() as stop:`` the first signal only sets ``stop.signum`` (the loop ends
    after the current cycle and writes a checkpoint); a second one raises :class:`Interrupted`.
    Outside, :func:`install_signal_handlers` makes every one of them raise at once.
    """

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def _handler(self, signum, frame) -> None:
        if self.signum is not None:
            raise Interrupted(signum)
        self.signum = signum

    def __enter__(self) -> StopFlag:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                if hasattr(signal, name):
                    sig = getattr(signal, name)
                    self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGTERM and SIGHUP raise :class:`Interrupted` like SIGINT (so ``finally`` blocks run)."""
    import signal

    for name in StopFlag.SIGNALS:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _raise_interrupted)
