"""dreach's files, in and out: the one atomic writer (a locked temporary beside the target, then
a rename, so no write leaves a half-written file), stable .npz bytes, bounded reads (every input a
regular file read within a stated size, JSON within a depth) and the input guard (no write lands
on an input). The owned output dirs are in :mod:`dreach.files.outdir`, signals in :mod:`dreach.files.signals`.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import hashlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from ..exceptions import OutputError, WeightsError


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


# The files of the output dirs this process holds (dreach.files.outdir): their commits ask the owner.
_OWNED: dict[str, tuple[object, Callable[[Path], None]]] = {}  # absolute path -> (owner, hook)


def own_file(target: Path, owner: object, before_replace: Callable[[Path], None]) -> None:
    """Make ``target`` a file of the output dir ``owner``: :func:`commit_temp` then calls
    ``before_replace(tmp)`` before renaming the finished ``tmp`` over it (the owner checks the old
    file and records the new one; :meth:`dreach.files.outdir.OutputDir.will_replace`)."""
    _OWNED[os.path.abspath(target)] = (owner, before_replace)


def disown_files(owner: object) -> None:
    """Forget every file of ``owner`` (the output dir is released)."""
    for key in [k for k, (o, _) in _OWNED.items() if o is owner]:
        del _OWNED[key]


def commit_temp(tmp: Path, target: Path) -> None:
    """Rename the finished ``tmp`` over ``target``. For a file of an owned output dir, its size
    and sha256 go into the manifest first (and the file it replaces must still be dreach's)."""
    check_inputs((), [target])
    owned = _OWNED.get(os.path.abspath(target))
    if owned is not None:
        owned[1](tmp)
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
# What an .npz's arrays may inflate to: the largest checkpoint of a network the engine builds
# (dreach.snn.network.MAX_NETWORK_BYTES, 4 GiB) is 2/3 of it, 2.7 GiB.
MAX_NPZ_INFLATED_BYTES = 3 << 30


def check_npz_inflated(path: Path, what: str) -> None:
    """WeightsError, before anything is inflated, when the arrays of the .npz ``path`` would take
    more than :data:`MAX_NPZ_INFLATED_BYTES` (the sizes its zip directory states, which bound what
    each member yields), or when an array's header claims more bytes than its member holds (numpy
    would allocate the claimed array first)."""
    import zipfile

    import numpy as np

    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return  # not a zip: np.load says what it is
    with zf:
        infos = zf.infolist()
        total = sum(i.file_size for i in infos)
        if total > MAX_NPZ_INFLATED_BYTES:
            raise WeightsError(f"{path}: its arrays inflate to {total} bytes; a dreach {what} holds "
                               f"at most {MAX_NPZ_INFLATED_BYTES} (refused before inflating)")
        for info in infos:
            try:
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    header = {(1, 0): np.lib.format.read_array_header_1_0,
                              (2, 0): np.lib.format.read_array_header_2_0}.get(version)
                    if header is None:
                        continue
                    shape, _, dtype = header(fh)
            except Exception:  # noqa: BLE001 - a damaged member: np.load says how
                continue
            claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
            if claimed > info.file_size:
                raise WeightsError(f"{path}: {excerpt(info.filename)} claims a {claimed}-byte array "
                                   f"in a {info.file_size}-byte member; not a file dreach wrote")


def read_npz(path: str | os.PathLike[str], what: str = "checkpoint") -> dict:
    """Every array of an .npz (no pickles); WeightsError naming the file if it cannot be read."""
    import numpy as np  # deferred: numpy stays off the CLI's start-up path

    p = Path(path)
    check_regular(p, f"{what} (.npz)", MAX_NPZ_BYTES, WeightsError)
    check_npz_inflated(p, what)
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


def read_upto(handle, limit: int, first: int) -> bytes:
    """At most ``limit`` bytes of ``handle``, asking for ``first`` (the size the file says) and
    then 1 MiB at a time: ``read(limit)`` would allocate the whole limit up front (2 GiB for a
    100-byte dataset)."""
    chunks, total, want = [], 0, max(1, min(first, limit))
    while total < limit:
        block = handle.read(min(want, limit - total))
        if not block:
            break
        chunks.append(block)
        total += len(block)
        want = 1 << 20
    return b"".join(chunks)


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
            raw = read_upto(handle, limit + 1, st.st_size + 1)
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


def claim_root(path: str | os.PathLike[str]) -> None:
    """Files under ``path`` (an output dir this process holds) are its own, not inputs."""
    _CLAIMED.add(os.path.realpath(path))


def unclaim_root(path: str | os.PathLike[str]) -> None:
    """Undo :func:`claim_root` (the output dir is released)."""
    _CLAIMED.discard(os.path.realpath(path))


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
