"""The output directories dreach owns: :class:`OutputDir` claims one for a run (locked, refused
when it holds another run's or the user's files), and its ``manifest.json`` lists every file
dreach wrote there with its size and sha256, which is what ``--resume`` and ``--overwrite`` trust.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import os
import stat
import uuid
from pathlib import Path
from typing import Any

from ..exceptions import OutputError
from .io import (
    TEMP_MARK,
    check_inputs,
    claim_root,
    disown_files,
    ensure_writable_dir,
    glob_escape,
    own_file,
    read_json,
    read_upto,
    remove_stale_temporaries,
    sha256_file,
    unclaim_root,
    write_json_atomic,
)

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
            claim_root(path)
        self._hashers: dict[str, tuple[Any, int]] = {}  # appended files: running sha256, bytes
        self._known: dict[str, tuple[int, int]] = {}  # files this run wrote or verified: inode, bytes
        self.untrusted: set[str] = set()  # replaceable files a resume found changed: not to be read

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
        disown_files(self)
        if self._lock_fd is not None:
            unclaim_root(self.root)
            os.close(self._lock_fd)
            self._lock_fd = None

    # ---------------------------------------------------------------------- claiming
    @classmethod
    def claim(cls, path: str | os.PathLike[str], command: str, spec_sha256: str, *,
              resume: bool = False, overwrite: bool = False, planned: tuple[str, ...] = (),
              inputs: tuple[str | os.PathLike[str], ...] = (), resume_hint: str = "",
              resumable: bool = True, rebuildable: tuple[str, ...] = (),
              replaceable: tuple[str, ...] = ()) -> OutputDir:
        """Take ``path`` for a run of ``command`` (see the class docstring); OutputError if not.
        ``rebuildable``: name prefixes of files whose absence a resume makes up for by computing
        them again (rl-compare's cells); ``replaceable``: of rebuildable files that, changed, a
        resume never reads but computes again (a sweep's task results: see :attr:`untrusted`).
        Every other listed file that is gone or changed is refused."""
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
                                     inputs, resume_hint, resumable, rebuildable, replaceable)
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
                      resumable: bool, rebuildable: tuple[str, ...] = (),
                      replaceable: tuple[str, ...] = ()) -> OutputDir:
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
            out.verify_all(rebuildable, replaceable)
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
            self._known.pop(name, None)
        own_file(target, self, functools.partial(self.will_replace, name))
        return target

    def will_replace(self, name: str, tmp: Path) -> None:
        """Before ``tmp`` is renamed over output ``name``: the file there must be dreach's, and the
        new bytes' size and sha256 go into the manifest (the old ones kept: a kill between the
        two leaves the old file, still provably dreach's)."""
        target = self.root / name
        known = self.manifest["digests"].get(name)
        if known is not None and (target.exists() or target.is_symlink()) \
                and not self._is_ours(name, quick=True):
            raise OutputError(f"{target}: changed since dreach wrote it; dreach does not replace "
                              "it (move it away, or give another --out)")
        self.check_intact()
        st = tmp.stat()  # the rename keeps its inode and mtime: what quick checks compare
        entry = {"bytes": st.st_size, "sha256": sha256_file(tmp), "mtime_ns": st.st_mtime_ns,
                 "inode": st.st_ino}
        self.manifest["digests"][name] = ([entry] + [d for d in (known or []) if d != entry])[
            :DIGESTS_KEPT]
        self.save_manifest()
        self._known[name] = (st.st_ino, st.st_size)  # what the rename puts there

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

    def discard(self, name: str) -> None:
        """Remove output ``name`` (a file of this run's it no longer needs: a finished run's
        journals) and stop watching it; the manifest still lists it until updated."""
        (self.root / name).unlink(missing_ok=True)
        self._known.pop(name, None)
        self._hashers.pop(name, None)

    def discard_all(self, names: list[str]) -> None:
        """Remove outputs ``names`` and their manifest entries, safe against a kill at any point:
        the manifest first marks them ``discarding`` (a resume then takes one that is gone as
        removed by dreach, not by someone else), then the files go, then the entries."""
        if not names:
            return
        self.update(discarding=sorted(names))
        for name in names:
            self.discard(name)
        gone = set(names)
        self.manifest.pop("discarding", None)
        self.update(files=[n for n in self.manifest["files"] if n not in gone])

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

    # ---------------------------------------------------------------------- trust nothing
    def _inside(self, name: str) -> bool:
        """Whether output ``name`` resolves to itself under the root (no directory of its path is a
        symlink leading elsewhere)."""
        real_root = os.path.realpath(self.root)
        return os.path.realpath(self.root / name) == os.path.normpath(os.path.join(real_root, name))

    def verify_all(self, rebuildable: tuple[str, ...] = (), replaceable: tuple[str, ...] = ()) -> None:
        """What ``--resume`` does before it reads or extends anything: every file the manifest lists
        must be a regular file inside the directory (no symlink) holding bytes dreach recorded
        writing, or absent where dreach may not have written it yet; OutputError naming the first
        that is not (nothing is changed then). A file whose last write a kill cut between the
        manifest and the rename is completed from its temporary (its bytes are the recorded ones)."""
        for name in self.manifest["files"]:
            if name != MANIFEST:
                self._verify(name, bool(rebuildable) and name.startswith(rebuildable),
                             bool(replaceable) and name.startswith(replaceable))

    def _verify(self, name: str, rebuildable: bool = False, replaceable: bool = False) -> None:
        p = self.root / name
        known = self.manifest["digests"].get(name) or []
        fix = "move it out of the directory and pass --overwrite to start over, or give another --out"
        try:
            st = os.lstat(p)
        except FileNotFoundError:
            if not known or any(d["bytes"] == 0 for d in known) or self._finish_rename(name) \
                    or rebuildable or name in self.manifest.get("discarding", ()):
                # dreach had not written it yet (or had written nothing), computes it again, or
                # was removing it when the run was killed (discard_all)
                return
            raise OutputError(f"{p}: gone: the manifest lists it with {known[0]['bytes']} bytes; "
                              "--resume refused, nothing changed: pass --overwrite to start over, or "
                              "give another --out") from None
        except OSError as exc:
            raise OutputError(f"{p}: cannot check ({exc.strerror}); --resume refused") from None
        if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode) or not self._inside(name):
            what = "a symlink" if stat.S_ISLNK(st.st_mode) else (
                "not a regular file" if not stat.S_ISREG(st.st_mode) else "reached through a symlink")
            raise OutputError(f"{p}: is {what}, not a file dreach wrote; --resume refused, nothing "
                              f"changed: {fix}")
        if not known or not self._is_ours(name):
            if replaceable:
                self.untrusted.add(name)  # never read; computed again and replaced
                return
            raise OutputError(f"{p}: changed since dreach wrote it (its size or sha256 is not the "
                              f"manifest's); --resume refused, nothing changed: {fix}")
        self._known[name] = (st.st_ino, st.st_size)

    def _finish_rename(self, name: str) -> bool:
        """A temporary of ``name`` holding its newest recorded bytes (a kill came between the
        manifest and the rename) is renamed into place; whether one was."""
        p = self.root / name
        newest = self.manifest["digests"][name][0]
        if not p.parent.is_dir() or not self._inside(name):
            return False
        for tmp in p.parent.glob(f".{glob_escape(p.name)}{TEMP_MARK}*.tmp"):
            try:
                st = os.lstat(tmp)
                if stat.S_ISREG(st.st_mode) and st.st_size == newest["bytes"] \
                        and sha256_file(tmp) == newest["sha256"]:
                    os.replace(tmp, p)
                    return True
            except OSError:
                continue
        return False

    def check_intact(self) -> None:
        """Every file this run wrote or verified is still there as it left it (same inode and
        size); OutputError naming the first that is not: the run stops rather than end with outputs
        that miss what was removed (checked at every commit and checkpoint)."""
        for name, (ino, size) in self._known.items():
            p = self.root / name
            try:
                st = os.lstat(p)
                ok = stat.S_ISREG(st.st_mode) and st.st_ino == ino and st.st_size == size
            except OSError:
                ok = False
            if not ok:
                raise OutputError(f"{p}: gone or changed while this run was writing it; the run "
                                  "stops (its outputs would miss what was there): start again with "
                                  "--overwrite, or give another --out")

    def _open_own(self, name: str, flags: int) -> int:
        """An fd of output ``name`` opened without following a symlink, inside the root."""
        p = self.root / name
        if not self._inside(name):
            raise OutputError(f"{p}: reached through a symlink; dreach writes only inside "
                              f"{self.root}: give another --out")
        try:
            fd = os.open(p, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise OutputError(f"{p}: cannot open ({exc.strerror}); a symlink or a file dreach did "
                              "not write? give another --out") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OutputError(f"{p}: not a regular file dreach wrote; give another --out")
        return fd

    def append(self, name: str, data: bytes) -> None:
        """Append ``data`` to output ``name`` (registered first), flushed to disk: the file must be
        the one this run left (or new and empty), never a symlink; its digest goes into the
        manifest before the bytes (see :meth:`will_append`)."""
        p = self.path(name)
        p.parent.mkdir(exist_ok=True)
        fd = self._open_own(name, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        try:
            st = os.fstat(fd)
            want = self._known.get(name)
            if (want is None and st.st_size) or (want is not None and (st.st_ino, st.st_size) != want):
                raise OutputError(f"{p}: gone or changed while this run was writing it; the run "
                                  "stops (its outputs would miss what was there): start again "
                                  "with --overwrite, or give another --out")
            self.check_intact()
            self.will_append(name, data)  # digest first
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
            self._known[name] = (st.st_ino, st.st_size + len(data))
        finally:
            os.close(fd)

    def truncate(self, name: str, size: int) -> None:
        """Cut output ``name`` (verified: see :meth:`verify_all`) back to ``size`` bytes, never
        through a symlink, and record its new digest."""
        if not (self.root / name).exists():
            return
        fd = self._open_own(name, os.O_RDWR)
        try:
            os.ftruncate(fd, size)
            os.fsync(fd)
            st = os.fstat(fd)
        finally:
            os.close(fd)
        self.forget(name)
        self.record(name)
        self._known[name] = (st.st_ino, st.st_size)

    def read_own(self, name: str, limit: int = 1 << 34) -> bytes:
        """The bytes of output ``name``, which must be as dreach recorded writing them (size and
        sha256 in the manifest; never through a symlink); OutputError naming it otherwise."""
        p = self.root / name
        fd = self._open_own(name, os.O_RDONLY)
        try:
            with os.fdopen(os.dup(fd), "rb") as fh:
                data = read_upto(fh, limit + 1, os.fstat(fd).st_size + 1)
        finally:
            os.close(fd)
        sha = hashlib.sha256(data).hexdigest()
        if not any(d["bytes"] == len(data) and d["sha256"] == sha
                   for d in self.manifest["digests"].get(name) or []):
            raise OutputError(f"{p}: changed since dreach wrote it (its size or sha256 is not the "
                              "manifest's); the run stops: start again with --overwrite, or give "
                              "another --out")
        return data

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
        self._known.clear()


def _is_digest(d: Any) -> bool:
    return (isinstance(d, dict) and isinstance(d.get("bytes"), int)
            and not isinstance(d.get("bytes"), bool) and isinstance(d.get("sha256"), str))
