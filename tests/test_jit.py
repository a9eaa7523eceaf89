"""dreach.jit: one set of numba flags, and a cache that recompiles a function when any source it
could contain changes (numba's own cache checks only the function's own file)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap

from dreach import jit
from dreach.arms.ik import kernel as ik_kernel
from dreach.bench import floor
from dreach.snn import kernels as K
from dreach.snn.kernels import cycle, layout, neurons, plasticity, rng, sources, spikes, stick

ROOT = jit.PACKAGE_DIR.parent


def _run(pkg_dir, numba_plain: bool, cache_dir) -> str:
    """g() of the package in ``pkg_dir`` in a fresh interpreter (the stamp over that package)."""
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(pkg_dir.parent)!r})
        from pathlib import Path
        import dreach.jit as J
        J.PACKAGE_DIR = Path({str(pkg_dir)!r})
        import pkg.b
        print(pkg.b.g())
        """)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache_dir),
           "PKG_PLAIN": "1" if numba_plain else ""}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def _package(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    deco = textwrap.dedent("""
        import os
        import numba
        from dreach.jit import kernel
        deco = numba.njit(cache=True) if os.environ.get("PKG_PLAIN") else kernel
        """)
    (pkg / "a.py").write_text(deco + "\n@deco\ndef f():\n    return 1\n")
    (pkg / "b.py").write_text(deco + "\nfrom .a import f\n\n@deco\ndef g():\n    return f() * 10\n")
    return pkg


def test_an_edit_to_a_called_function_recompiles_its_caller(tmp_path):
    """g (b.py) calls f (a.py); f is edited after both were cached. numba's own cache still runs
    the old f inside g (the stale cache this module exists for); the stamped cache the new one."""
    for plain, name in ((True, "plain"), (False, "stamped")):
        pkg = _package(tmp_path / name)
        cache = tmp_path / f"cache_{name}"
        assert _run(pkg, plain, cache) == "10"
        (pkg / "a.py").write_text((pkg / "a.py").read_text().replace("return 1", "return 2"))
        assert _run(pkg, plain, cache) == ("10" if plain else "20"), name


def test_the_stamp_covers_every_compiled_source_and_nothing_else(tmp_path, monkeypatch):
    pkg = _package(tmp_path)
    (pkg / "plain.py").write_text("X = 1\n")
    monkeypatch.setattr(jit, "PACKAGE_DIR", pkg)
    assert jit.compiled_sources() == [pkg / "a.py", pkg / "b.py"]
    before = jit.source_stamp(pkg / "b.py")
    (pkg / "plain.py").write_text("X = 2\n")  # no compiled code: same stamp
    assert jit.source_stamp(pkg / "b.py") == before
    (pkg / "a.py").write_text((pkg / "a.py").read_text() + "# edited\n")
    assert jit.source_stamp(pkg / "b.py") != before


def test_the_engine_the_floor_and_the_ik_kernel_use_the_stamped_cache_and_the_flags():
    """Every compiled function of the engine, the floor and the IK kernel: the stamped cache,
    stamped by today's sources, and the one set of flags (no fastmath, numpy's error model, no
    GIL)."""
    phases = (cycle, layout, neurons, plasticity, rng, sources, spikes, stick)
    funcs = list({id(f): f for m in phases for f in vars(m).values() if hasattr(f, "py_func")}.values())
    funcs += [floor._neurons, floor._hashes, floor._compares, floor._draws]
    funcs += [ik_kernel._matmul3, ik_kernel._fk_jac, ik_kernel._solve_spd6, ik_kernel.dls_solve]
    assert len(funcs) > 30
    for f in funcs:
        assert type(f._cache).__name__ == "StampedFunctionCache", f
        locator = f._cache._impl.locator
        assert locator.get_source_stamp() == jit.source_stamp(f.py_func.__code__.co_filename)
        for key, value in jit.NJIT_FLAGS.items():
            assert f.targetoptions[key] == value, (f, key)
    assert K.run_cycle.targetoptions["parallel"] is True
    assert "parallel" not in K.run_cycle_serial.targetoptions or \
        not K.run_cycle_serial.targetoptions["parallel"]


def test_the_loops_compiled_cycle_and_the_batch_fk_use_the_stamped_cache_and_the_flags():
    """The loop's compiled rules and cycle, the kinematic step, the batch FK, the sums in numpy's
    order and the pathway means: the stamped cache and the one set of flags, like the engine's."""
    from dreach import sums
    from dreach.arms.sim import fk, kinematic
    from dreach.loop import cycle as loop_cycle
    from dreach.loop import joint_sums, metrics, reward, schedule
    from dreach.snn import weight_means

    mods = (fk, kinematic, loop_cycle, joint_sums, metrics, reward, schedule, sums, weight_means)
    funcs = list({id(f): f for m in mods for f in vars(m).values() if hasattr(f, "py_func")}.values())
    assert len(funcs) >= 16
    for f in funcs:
        assert type(f._cache).__name__ == "StampedFunctionCache", f
        assert f._cache._impl.locator.get_source_stamp() == jit.source_stamp(f.py_func.__code__.co_filename)
        for key, value in jit.NJIT_FLAGS.items():
            assert f.targetoptions[key] == value, (f, key)


def _define_line(f) -> str:
    """The LLVM ``define`` of ``f``'s (first) compiled signature, numba's calling convention."""
    ir = f.inspect_llvm(f.signatures[0])
    name = f.py_func.__name__
    lines = [ln for ln in ir.splitlines() if ln.startswith("define") and name in ln
             and "cpython" not in ln and "cfunc" not in ln]
    assert len(lines) == 1, lines
    return lines[0]


def test_noalias_marks_the_array_arguments_and_only_where_asked():
    """``kernel(noalias=True)`` gives every pointer argument of the compiled function LLVM's
    ``noalias`` (what lets its loops vectorise without runtime range checks); without it only
    numba's own return and exception pointers carry it. The step loop's leaves that ask for it
    get it."""
    import numpy as np

    def add_into(a, b, n):
        for k in range(n):
            a[k] += b[k]

    marked = jit.kernel(noalias=True, cache=False)(add_into)
    plain = jit.kernel(cache=False)(add_into)
    a, b = np.zeros(8), np.ones(8)
    marked(a, b, 8)
    plain(a, b, 8)
    assert list(a) == [2.0] * 8
    # the arrays' data pointers (argument field 4 of numba's array struct)
    data_noalias = re.compile(r"ptr noalias [^,]*%arg\.[ab]\.4\b")
    assert len(data_noalias.findall(_define_line(marked))) == 2
    assert data_noalias.findall(_define_line(plain)) == []
    leaves = (neurons.iaf_step, neurons.iaf_step_2ch, sources.source_hash, sources.source_pop,
              sources.source_pop_split, sources.source_fix, sources.source_fix_split,
              spikes.collect_spikes)
    for f in leaves:
        assert f._compiler._customize_flags is jit._with_noalias, f
    for f in (plasticity.pre_spike, plasticity.post_arrivals, plasticity.vt_step, cycle.block_cycle):
        assert f._compiler._customize_flags is not jit._with_noalias, f


def _tmp_kernel_module(tmp_path, name: str):
    """A module in ``tmp_path`` (its cache in ``tmp_path/__pycache__``) with ``twice``, a
    :func:`jit.kernel` function."""
    import importlib.util

    path = tmp_path / f"{name}.py"
    path.write_text("from dreach.jit import kernel\n\n\n@kernel\ndef twice(x):\n    return x * 2\n")
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_an_index_naming_another_entrys_file_is_a_miss_not_its_code(tmp_path):
    """numba's index maps each signature to a data file and is rewritten by every save, without a
    lock; two processes saving at once can leave it naming the file of another entry. Here the
    index's two entries (int64 and float64) are swapped: numba's own cache file would run the
    float64 code for an int64 call (6.0 for 6); the checked one compiles again and gets 6."""
    mod = _tmp_kernel_module(tmp_path, "twice_swapped")
    assert mod.twice(3) == 6 and mod.twice(1.5) == 3.0
    cache_file = mod.twice._cache._cache_file
    index = cache_file._load_index()
    (a, fa), (b, fb) = index.items()
    assert {a[0], b[0]} == {mod.twice.signatures[0], mod.twice.signatures[1]}
    cache_file._save_index({a: fb, b: fa})

    again = jit.kernel(mod.twice.py_func)  # a fresh dispatcher: what a new process would load
    got = again(3)
    assert type(got) is int and got == 6
    assert dict(again.stats.cache_misses) != {}
    got = again(1.5)
    assert type(got) is float and got == 3.0


def test_a_data_file_of_another_stamp_is_a_miss(tmp_path):
    """An index of this stamp naming a data file another source version wrote (a process started
    before an edit saving after one that started later): numba's cache file returns its code,
    the checked one nothing."""
    from numba.core import caching

    checked = jit._checked_file_class(caching)
    for cls, want in ((caching.IndexDataCacheFile, "old code"), (checked, None)):
        where = tmp_path / cls.__name__
        where.mkdir()
        old = cls(cache_path=str(where), filename_base="f-1.py311", source_stamp="old")
        old.save("key", "old code")
        new = cls(cache_path=str(where), filename_base="f-1.py311", source_stamp="new")
        new._save_index(old._load_index())  # the index of the new stamp names the old file
        assert new.load("key") == want
    fresh = checked(cache_path=str(tmp_path), filename_base="g-1.py311", source_stamp="s")
    fresh.save("key", "code")
    assert fresh.load("key") == "code" and fresh.load("other") is None
