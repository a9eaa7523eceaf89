"""Numba, configured in one place: the compile flags, the threading layer, and a cache that
cannot go stale.

Every compiled function of the engine (``dreach.snn.kernels``), of ``dreach.bench.floor``,
which inlines the engine's functions, and of ``dreach.arms.ik.kernel``, which calls
``dreach.geometry.log3``, is decorated with :func:`kernel`. Numba's own cache checks
only the source file of the function it compiled, but a compiled function carries the code of
every function it calls or inlines, which lives in other files: an edit to
``snn/kernels/neurons.py`` would leave the cached ``block_cycle`` of ``snn/kernels/cycle.py``
running the old neuron update. So the freshness stamp of every function cached here is a SHA-256
of every source file of the package that holds compiled code (every ``.py`` under ``dreach/``
that mentions ``jit``) and of the function's own file: an edit to any of them recompiles what
could contain it. Each data file also holds its entry's stamp and key, checked on loading: numba's
index is rewritten by every save without a lock, and two processes saving at once could leave it
naming a file that holds another entry's code. Should numba's cache internals change shape,
:func:`kernel` compiles without a cache (slower imports, never stale).
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

# Exactness first: no fastmath (NEST's rounding order matters), numpy's error model (no
# division checks in the hot loops), the GIL released.
NJIT_FLAGS = {"nogil": True, "fastmath": False, "error_model": "numpy"}

# numba's OpenMP layer crashes next to NEST's OpenMP runtime in one process; workqueue does not.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

PACKAGE_DIR = Path(__file__).resolve().parent


def _file_digest(path: Path) -> tuple[bytes, bool]:
    """(SHA-256, mentions ``jit``) of a file."""
    st = os.stat(path)
    return _digest_of(str(path), st.st_mtime_ns, st.st_size)


@functools.cache
def _digest_of(path: str, mtime_ns: int, size: int) -> tuple[bytes, bool]:
    # (mtime and size in the key: a file edited while the process runs is read again)
    data = Path(path).read_bytes()
    return hashlib.sha256(data).digest(), b"jit" in data


def compiled_sources() -> list[Path]:
    """Every ``.py`` file under the package that mentions ``jit`` (those that can hold compiled
    code), sorted."""
    return sorted(p for p in PACKAGE_DIR.rglob("*.py") if _file_digest(p)[1])


def source_stamp(py_file: str | os.PathLike) -> str:
    """SHA-256 of :func:`compiled_sources` and ``py_file``: the freshness stamp of a cached
    function defined in ``py_file``."""
    h = hashlib.sha256()
    own = Path(py_file).resolve()
    files = compiled_sources()
    for path in files + ([] if own in files else [own]):
        h.update(str(path.relative_to(PACKAGE_DIR) if path.is_relative_to(PACKAGE_DIR)
                     else path).encode())
        h.update(_file_digest(path)[0])
    return h.hexdigest()


def _checked_file_class(caching):
    """numba's index-and-data cache file whose data files hold their entry's stamp and key beside
    the compiled code; a load whose file holds another entry's is a miss (a compile).

    numba's index names a data file per key and is rewritten by every save (read, pick a free
    file number, write the index, then the data), with no lock: two processes saving at once (two
    test workers, or one started before a source edit and one after) can leave the index naming a
    file that holds another signature's or another source's code, which numba would then run."""

    class CheckedIndexDataCacheFile(caching.IndexDataCacheFile):
        def save(self, key, data):
            super().save(key, (self._source_stamp, key, data))

        def load(self, key):
            got = super().load(key)
            if isinstance(got, tuple) and len(got) == 3 and got[0] == self._source_stamp \
                    and got[1] == key:
                return got[2]
            return None

    return CheckedIndexDataCacheFile


def _stamped_cache_class():
    """numba's FunctionCache whose locators stamp with :func:`source_stamp` and whose data files
    are checked against their entry (:func:`_checked_file_class`); None if numba's cache classes
    are not where this numba version was expected to keep them."""
    try:
        # deferred: numba.core.caching is internal; where a numba version lacks it, this returns None
        from numba.core import caching

        class _Stamped:
            def get_source_stamp(self):
                return source_stamp(self._py_file)

        locators = [type(f"Stamped{c.__name__}", (_Stamped, c), {}) for c in (
            caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
            caching.UserWideCacheLocator)]
        impl = type("StampedCacheImpl", (caching.CompileResultCacheImpl,),
                    {"_locator_classes": locators})
        checked = _checked_file_class(caching)

        def __init__(self, py_func):
            caching.FunctionCache.__init__(self, py_func)
            plain = self._cache_file
            self._cache_file = checked(cache_path=plain._cache_path,
                                       filename_base=self._impl.filename_base,
                                       source_stamp=plain._source_stamp)

        return type("StampedFunctionCache", (caching.FunctionCache,),
                    {"_impl_class": impl, "__init__": __init__})
    except (ImportError, AttributeError):
        return None


_CACHE_CLASS = _stamped_cache_class()


def _with_noalias(flags):
    """numba's compiler flags with ``noalias`` set: every pointer argument of the compiled
    function (each array's data among them) is marked ``noalias`` for LLVM."""
    flags.noalias = True
    return flags


def kernel(fn=None, *, parallel: bool = False, inline: str = "never", cache: bool = True,
           noalias: bool = False):
    """``numba.njit`` with :data:`NJIT_FLAGS` and the stamped cache (``cache=False``: none).

    ``noalias=True`` promises that no two array arguments of a call share memory. LLVM then
    vectorises the function's loops without the runtime checks of their arrays' ranges against
    each other, which cost ~60 CPU cycles per call of a short loop over five arrays in the step
    loop. numba has that flag (it sets it for its parallel gufuncs) but no decorator option for
    it, so it is set on the dispatcher's compiler; where a numba version lacks that hook the
    function compiles without it (the checks stay, nothing else changes)."""
    def wrap(f):
        disp = numba.njit(parallel=parallel, inline=inline, **NJIT_FLAGS)(f)
        compiler = getattr(disp, "_compiler", None)
        if noalias and hasattr(compiler, "_customize_flags"):
            compiler._customize_flags = _with_noalias
        if cache and _CACHE_CLASS is not None and hasattr(disp, "py_func"):  # (not NUMBA_DISABLE_JIT)
            try:
                disp._cache = _CACHE_CLASS(disp.py_func)  # what ``cache=True`` does, stamped
            except (RuntimeError, AttributeError):  # no writable cache directory (or numba's
                pass  # cache internals of another shape): compile every time
        return disp
    return wrap if fn is None else wrap(fn)
