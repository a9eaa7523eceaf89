"""dreach's files, in and out, in one place.

Writes never leave a half-written file (a locked temporary beside the target, then a rename);
output dirs are owned by one run and proved dreach's by their manifest (sizes and sha256 of every
file); every input is a regular file read within a stated size, JSON within a depth; no write
lands on an input (the input guard); signals become a stop the closed loop reads.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import hashlib
import json
import os
import re
import signal
import stat
import tempfile
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from .exceptions import OutputError, WeightsError


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) or raise OutputError naming it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create output directory ({exc.strerror})") from None
    if not os.access(path, os.W_OK):
        raise OutputError(f"{path}: output directory is not writable")
    return path


TEMP_MARK = ".dreach-"  # temporaries are ``.NAME.dreach-XXXX.tmp`` beside NAME (``.NAME.*.tmp``)


@contextlib.contextmanager
def temp_beside(path: str | os.PathLike[str]) -> Iterator[tuple[int, Path]]:
    """A new temporary file beside ``path`` (fd, path), flock'ed while it lives, renamed over
    ``path`` by :func:`commit_temp` when the body returns; removed if the body raises.

    The lock tells a live temporary from a killed run's: :func:`remove_stale_temporaries` removes
    only the unlocked ones.
    """
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    ensure_writable_dir(parent)
    if target.is_dir():
        raise OutputError(f"{target}: is a directory, expected a file name free for dreach")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}{TEMP_MARK}", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would give
        yield fd, Path(tmp)
        commit_temp(Path(tmp), target)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise OutputError(f"{target}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)


def remove_stale_temporaries(path: str | os.PathLike[str]) -> None:
    """Remove the temporaries of ``path`` that no live process holds (a killed writer's)."""
    target = Path(path)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        return
    for tmp in parent.glob(f".{glob_escape(target.name)}.*.tmp"):
        try:
            fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if stat.S_ISREG(os.fstat(fd).st_mode):
                tmp.unlink()
        except OSError:
            pass  # held by a live writer, or gone
        finally:
            os.close(fd)


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters taken literally."""
    return glob.escape(name)


_OWNED: dict[str, tuple[OutputDir, str]] = {}  # absolute target path -> (owner, name)


def commit_temp(tmp: Path, target: Path) -> None:
    """Rename the finished ``tmp`` over ``target``. For a file of an owned output dir, its size
    and sha256 go into the manifest first (and the file it replaces must still be dreach's)."""
    check_inputs((), [target])
    owned = _OWNED.get(os.path.abspath(target))
    if owned is not None:
        owner, name = owned
        owner._will_replace(name, tmp)
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    If the body raises (or the process is interrupted), ``path`` keeps its old content, if any.
    """
    with temp_beside(path) as (fd, _tmp):
        handle = os.fdopen(os.dup(fd), mode, newline="" if "b" not in mode else None)
        try:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        finally:
            handle.close()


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
    # deferred: importlib.metadata costs ~25 ms and io loads with every command (cli.main)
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
    # deferred: numpy and zipfile stay off the CLI's start-up path (io loads with every command)
    import zipfile

    import numpy as np

    with atomic_open(path, "wb") as handle, zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(arrays[key]), allow_pickle=False)


MAX_NPZ_BYTES = 8 << 30  # a 4096-DoF network's checkpoint is well under 1 GiB


def read_npz(path: str | os.PathLike[str], what: str = "checkpoint") -> dict:
    """Every array of an .npz (no pickles); WeightsError naming the file if it cannot be read."""
    import numpy as np  # deferred: numpy stays off the CLI's start-up path

    p = Path(path)
    check_regular(p, f"{what} (.npz)", MAX_NPZ_BYTES, WeightsError)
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


# --------------------------------------------------------------------------- bounded reads
MAX_JSON_DEPTH = 32  # dreach's own JSON nests 4 deep at most
EXCERPT_CHARS = 60


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (escaped, one line): what a message may quote."""
    if isinstance(value, str | bytes) and len(value) > limit:
        value = value[:limit]  # never repr megabytes only to cut them
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def check_regular(path: str | os.PathLike[str], what: str, limit: int,
                  error: type[Exception] = OutputError, note: bool = True) -> os.stat_result:
    """``path`` must be a regular file of at most ``limit`` bytes (so that reading it ends and
    fits): ``error`` naming the file and what it is otherwise. Notes it as an input (unless
    ``note`` is false: dreach's own manifest)."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{p}: {what} file not found") from None
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: is {_kind(st.st_mode)}, expected a {what} file (a regular file)")
    if st.st_size > limit:
        raise error(f"{p}: {st.st_size} bytes; a {what} file holds at most {limit} bytes")
    if note:
        note_input(p)
    return st


def read_input(path: str | os.PathLike[str], what: str, limit: int,
               error: type[Exception] = OutputError, note: bool = True) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them (see
    :func:`check_regular`); opened without blocking, so a FIFO is refused, not waited on."""
    p = Path(path)
    check_regular(p, what, limit, error, note)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{p}: is {_kind(st.st_mode)}, expected a {what} file (a regular file)")
        with os.fdopen(os.dup(fd), "rb") as handle:
            raw = handle.read(limit + 1)
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if len(raw) > limit:
        raise error(f"{p}: more than {limit} bytes; a {what} file holds at most {limit} bytes")
    return raw


def json_depth(text: str) -> int:
    """How deep arrays and objects nest in JSON ``text`` (strings skipped), without parsing it."""
    import numpy as np  # deferred: numpy stays off the CLI's start-up path

    bare = re.sub(r'"(?:[^"\\]|\\.)*"', '""', text).encode("utf-8", "replace")
    arr = np.frombuffer(bare, np.uint8)
    step = (np.isin(arr, (ord("["), ord("{"))).astype(np.int64)
            - np.isin(arr, (ord("]"), ord("}"))).astype(np.int64))
    return int(np.cumsum(step).max(initial=0))


def parse_json(raw: bytes, source: str, error: type[Exception] = OutputError,
               max_depth: int = MAX_JSON_DEPTH) -> Any:
    """UTF-8 JSON bytes -> objects; ``error`` (one line naming ``source``) if not JSON, nested
    deeper than ``max_depth``, or holding a number too large or not finite."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise error(f"{source}: not UTF-8 JSON text") from None
    if json_depth(text) > max_depth:
        raise error(f"{source}: JSON nested deeper than {max_depth} levels; not a file dreach wrote")

    def no_constant(name: str) -> Any:
        raise ValueError(f"{name} is not a JSON number")

    try:
        return json.loads(text, parse_constant=no_constant)
    except (ValueError, RecursionError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise error(f"{source}: damaged JSON ({excerpt(first, 80)})") from None


def read_json(path: str | os.PathLike[str], what: str, limit: int,
              error: type[Exception] = OutputError, note: bool = True) -> Any:
    """A bounded JSON file (see :func:`read_input` and :func:`parse_json`)."""
    return parse_json(read_input(path, what, limit, error, note), str(path), error)


# ---------------------------------------------------------------------------- input guard
_GUARD: list[dict[str, tuple[int, int] | None]] = []  # open guards: resolved path -> (dev, ino)
_CLAIMED: set[str] = set()  # resolved roots of the output dirs this process holds


@contextlib.contextmanager
def input_guard() -> Iterator[None]:
    """Inside: every input dreach reads (:func:`note_input`) is remembered, and no write of
    dreach's (:func:`commit_temp`, an output dir's claim) may land on one."""
    _GUARD.append({})
    try:
        yield
    finally:
        _GUARD.pop()


def note_input(path: str | os.PathLike[str] | None) -> None:
    """Remember ``path`` (through symlinks) as an input of the running command."""
    if path is None or not _GUARD:
        return
    key = os.path.realpath(path)
    if any(key.startswith(root + os.sep) for root in _CLAIMED):
        return  # a claimed output dir's own file (a checkpoint read to resume)
    try:
        st = os.stat(key)
        ident = (st.st_dev, st.st_ino)
    except OSError:
        ident = None
    _GUARD[-1][key] = ident


def check_inputs(inputs: tuple, outputs: list, where: Path | None = None) -> None:
    """OutputError if a path of ``outputs`` is one of ``inputs`` or of the noted inputs (the same
    path through symlinks, or the same file through a hard link)."""
    known: dict[str, tuple[int, int] | None] = dict(_GUARD[-1]) if _GUARD else {}
    for inp in inputs:
        if inp is not None and str(inp):
            key = os.path.realpath(inp)
            try:
                st = os.stat(key)
                known[key] = (st.st_dev, st.st_ino)
            except OSError:
                known[key] = None
    if not known:
        return
    idents = {v: k for k, v in known.items() if v is not None}
    for out in outputs:
        key = os.path.realpath(out)
        hit = key if key in known else None
        if hit is None:
            try:
                st = os.stat(key)
                hit = idents.get((st.st_dev, st.st_ino))
            except OSError:
                pass
        if hit is not None:
            place = f" in {where}" if where is not None else ""
            raise OutputError(f"{hit}: is an input of this command and a file dreach writes"
                              f"{place} ({out}); give another output path (inputs are never "
                              "modified)")


# ------------------------------------------------------------------------ owned output dirs
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "dreach-output-dir"
MANIFEST_VERSION = 2  # 2: a run id and every file's size and sha256 (1: names only)
MAX_MANIFEST_BYTES = 16_000_000
DIGESTS_KEPT = 2  # a file's last digests: the one being renamed in and the one it replaces


class OutputDir:
    """An output directory owned by one run: its manifest lists every file dreach wrote there.

    A directory is dreach's only when its ``manifest.json`` proves it: ``format:
    dreach-output-dir``, a ``run_id`` and, for every file, the size and sha256 dreach wrote (put
    in the manifest just before the file is renamed into place). :meth:`claim` refuses a directory
    that holds another run's outputs unless asked to resume it (same command and spec sha256) or
    to overwrite it; ``--overwrite`` removes the listed files only if every one of them still
    holds dreach's bytes, and otherwise removes nothing and names the first that does not. A
    manifest without the tag is another program's: the directory is refused. Temporary files of
    listed names (``.NAME.*.tmp``) that no live process holds are removed on every claim.
    """

    def __init__(self, path: Path, manifest: dict, resumed: bool, lock_fd: int | None = None) -> None:
        self.root = path
        self.manifest = manifest
        self.resumed = resumed
        self._lock_fd = lock_fd
        if lock_fd is not None:
            _CLAIMED.add(os.path.realpath(path))
        self._hashers: dict[str, tuple[Any, int]] = {}  # appended files: running sha256, bytes

    @staticmethod
    def _lock(root: Path) -> int:
        """An exclusive flock on the directory itself: two processes never write into one dir."""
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
        for key in [k for k, (owner, _) in _OWNED.items() if owner is self]:
            del _OWNED[key]
        if self._lock_fd is not None:
            _CLAIMED.discard(os.path.realpath(self.root))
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
        if not str(path).strip():
            raise OutputError("--out: an empty path; give an output directory")
        if resume and not root.is_dir():
            raise OutputError(f"{root}: nothing to resume (no such directory); drop --resume to "
                              "start")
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
        if not (root / MANIFEST).exists():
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
        check_inputs((*inputs,), [root / n for n in (*planned, *listed, MANIFEST)], root)
        if old is None:
            if resume:
                raise OutputError(f"{root}: nothing to resume (no {MANIFEST} of an earlier run); "
                                  "drop --resume to start")
            cls._refuse_taken(root, planned, set())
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
            earlier = cls(root, old, resumed=False)
            earlier.check_removable()
            cls._refuse_taken(root, planned, listed)
            earlier.remove_files()
            return cls._fresh(root, command, spec_sha256, lock)
        status = old.get("status", "complete")
        resume_txt = f"pass --resume to continue it{resume_hint}, " if resumable else "pass "
        raise OutputError(f"{root}: holds the outputs of another run ({old.get('command')}, {status}); "
                          f"{resume_txt}--overwrite to replace it (removes only the files dreach "
                          "wrote there, if unchanged), or give another --out")

    @staticmethod
    def _refuse_taken(root: Path, planned: tuple[str, ...], listed: set[str]) -> None:
        """A planned output name held by a file the manifest does not list is the user's."""
        taken = [n for n in planned if n not in listed and (root / n).is_file()]
        if taken:
            raise OutputError(f"{root}: holds {taken[0]}, not written by dreach (not in a dreach "
                              f"{MANIFEST}); give another --out")

    @classmethod
    def _fresh(cls, root: Path, command: str, spec_sha256: str, lock: int) -> OutputDir:
        out = cls(root, {"format": MANIFEST_FORMAT, "format_version": MANIFEST_VERSION,
                         "run_id": uuid.uuid4().hex, "command": command, "spec_sha256": spec_sha256,
                         "status": "running", "files": [MANIFEST], "digests": {}},
                  resumed=False, lock_fd=lock)
        out.remove_temporaries()
        out.save_manifest()
        return out

    @staticmethod
    def _read_manifest(root: Path) -> dict | None:
        path = root / MANIFEST
        if not path.exists() and not path.is_symlink():
            return None
        data = read_json(path, "manifest", MAX_MANIFEST_BYTES, OutputError, note=False)
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            raise OutputError(f"{path}: not a dreach manifest (no format: {MANIFEST_FORMAT}): "
                              "another program's (or a dreach's from before manifests were "
                              "tagged); dreach leaves this directory alone: give another --out")
        files = data.get("files")
        if not isinstance(files, list) or not all(
                isinstance(f, str) and f and "\x00" not in f and not Path(f).is_absolute()
                and ".." not in Path(f).parts for f in files):
            raise OutputError(f"{path}: files: not a list of names inside the directory; give "
                              "another --out")
        digests = data.get("digests", {})
        if not isinstance(digests, dict) or not all(
                isinstance(v, list) and all(_is_digest(d) for d in v) for v in digests.values()):
            raise OutputError(f"{path}: digests: not sizes and sha256 of files; give another --out")
        data["files"] = sorted(set(files) | {MANIFEST})
        data["digests"] = digests
        return data

    # ---------------------------------------------------------------------- files
    def path(self, name: str, replace: bool = False) -> Path:
        """The path of output ``name`` (relative), registered in the manifest before any write.

        A file already there that the manifest does not list is the user's: OutputError, unless
        ``replace`` (the user named that very file to be replaced).
        """
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise OutputError(f"{name}: output names must stay inside {self.root}")
        target = self.root / name
        if target.is_dir():
            raise OutputError(f"{target}: is a directory, expected a file name free for dreach")
        if name not in self.manifest["files"]:
            if (target.exists() or target.is_symlink()) and not replace:
                raise OutputError(f"{target}: exists and was not written by dreach; move it or "
                                  "give another --out")
            self.manifest["files"] = sorted({*self.manifest["files"], name})
            self.save_manifest()
        if replace:
            self.manifest["digests"].pop(name, None)
        _OWNED[os.path.abspath(target)] = (self, name)
        return target

    def _will_replace(self, name: str, tmp: Path) -> None:
        """Before ``tmp`` is renamed over output ``name``: the file there must be dreach's, and the
        new bytes' size and sha256 go into the manifest (the old ones kept: a kill between the
        two leaves the old file, still provably dreach's)."""
        target = self.root / name
        known = self.manifest["digests"].get(name)
        if known is not None and (target.exists() or target.is_symlink()) \
                and not self._is_ours(name, quick=True):
            raise OutputError(f"{target}: changed since dreach wrote it; dreach does not replace "
                              "it (move it away, or give another --out)")
        st = tmp.stat()  # the rename keeps its inode and mtime: what quick checks compare
        entry = {"bytes": st.st_size, "sha256": sha256_file(tmp), "mtime_ns": st.st_mtime_ns,
                 "inode": st.st_ino}
        self.manifest["digests"][name] = ([entry] + [d for d in (known or []) if d != entry])[
            :DIGESTS_KEPT]
        self.save_manifest()

    def record(self, name: str) -> None:
        """Put the current size and sha256 of output ``name`` (a file dreach changes in place,
        such as a journal cut back to a checkpoint) into the manifest."""
        hasher, size = self._running_hash(name)
        self.manifest["digests"][name] = [{"bytes": size, "sha256": hasher.copy().hexdigest()}]
        self.save_manifest()

    def will_append(self, name: str, data: bytes) -> None:
        """Before ``data`` is appended to output ``name``: the size and sha256 the file will have
        go into the manifest, beside the ones it has (a kill before the append leaves a file
        still provably dreach's)."""
        hasher, size = self._running_hash(name)
        now = {"bytes": size, "sha256": hasher.copy().hexdigest()}
        hasher.update(data)
        self._hashers[name] = (hasher, size + len(data))
        self.manifest["digests"][name] = [{"bytes": size + len(data),
                                           "sha256": hasher.copy().hexdigest()}, now]
        self.save_manifest()

    def _running_hash(self, name: str) -> tuple[Any, int]:
        """The sha256 object and size of output ``name`` as it is on disk (hashing only what was
        added since the last call, when the file only grew)."""
        p = self.root / name
        size = p.stat().st_size if p.exists() else 0
        hasher, done = self._hashers.get(name, (None, 0))
        if hasher is None or done > size:
            hasher, done = hashlib.sha256(), 0
        if size > done:
            with open(p, "rb") as handle:
                handle.seek(done)
                for block in iter(lambda: handle.read(1 << 20), b""):
                    hasher.update(block)
        self._hashers[name] = (hasher, size)
        return hasher, size

    def forget(self, name: str) -> None:
        """Drop the running digest of an appended file (it was cut back or rewritten)."""
        self._hashers.pop(name, None)

    def _is_ours(self, name: str, quick: bool = False) -> bool:
        """Whether output ``name`` is a regular file holding bytes dreach recorded writing (with
        ``quick``, the very file dreach renamed there, untouched since, is taken without hashing:
        what a run replacing its own checkpoint checks)."""
        p = self.root / name
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            return True  # nothing there: nothing of anyone's to lose
        if not stat.S_ISREG(st.st_mode) or not p.parent.resolve().is_relative_to(self.root.resolve()):
            return False
        known = self.manifest["digests"].get(name) or []
        if quick and any(d.get("inode") == st.st_ino and d.get("mtime_ns") == st.st_mtime_ns
                         and d["bytes"] == st.st_size for d in known):
            return True
        sizes = {d["bytes"] for d in known}
        return st.st_size in sizes and sha256_file(p) in {d["sha256"] for d in known
                                                          if d["bytes"] == st.st_size}

    def check_removable(self) -> None:
        """OutputError naming the first listed file that is not as dreach wrote it (``--overwrite``
        then removes nothing)."""
        legacy = "format_version" not in self.manifest
        for name in self.manifest["files"]:
            if name == MANIFEST or self._is_ours(name):
                continue
            p = self.root / name
            if legacy:
                raise OutputError(f"{self.root}: written by an older dreach that recorded no file "
                                  f"digests, so --overwrite cannot tell its files from yours "
                                  f"(first: {name}); move what you keep and remove the directory, "
                                  "or give another --out")
            raise OutputError(f"{p}: --overwrite refused, nothing removed: this file is not as "
                              "dreach wrote it (changed since, or replaced); move it out of "
                              f"{self.root}, or give another --out")

    def update(self, **fields: Any) -> None:
        """Set manifest fields (status, wall_s, ...) and rewrite it atomically."""
        self.manifest.update(fields)
        self.save_manifest()

    def save_manifest(self) -> None:
        """Rewrite manifest.json atomically."""
        digests = self.manifest.get("digests")
        if isinstance(digests, dict):
            listed = set(self.manifest["files"])
            self.manifest["digests"] = {k: v for k, v in digests.items() if k in listed}
        write_json_atomic(self.root / MANIFEST, self.manifest)

    def remove_temporaries(self) -> None:
        """Remove the temporaries a killed run left, of the manifest and every registered name."""
        for name in {*self.manifest["files"], MANIFEST}:
            remove_stale_temporaries(self.root / name)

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
        self.manifest["digests"] = {}


def _is_digest(d: Any) -> bool:
    return (isinstance(d, dict) and isinstance(d.get("bytes"), int)
            and not isinstance(d.get("bytes"), bool) and isinstance(d.get("sha256"), str))


# ------------------------------------------------------------------------------------ signals
class Interrupted(BaseException):
    """A stop asked by a signal (SIGINT, SIGTERM, SIGHUP); ``exit_code`` is 128 + its number.

    Not a KeyboardInterrupt, so that no layer between the signal and :func:`dreach.cli.main`
    (typer turns KeyboardInterrupt into a silent exit 130) swallows which signal it was.
    """

    def __init__(self, signum: int) -> None:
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
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                if hasattr(signal, name):
                    sig = getattr(signal, name)
                    self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGTERM and SIGHUP raise :class:`Interrupted` like SIGINT (so ``finally`` blocks run)."""
    for name in StopFlag.SIGNALS:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _raise_interrupted)
