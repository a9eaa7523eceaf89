"""``dreach bench-realtime`` options refused in one line through the CLI."""

from __future__ import annotations

import pytest

from .fakes import run_cli


@pytest.mark.parametrize(("args", "line"), [
    (("--backend", "numba,brian"), "bench-realtime: --backend: unknown ['brian']; allowed: numba, nest"),
    (("--preset", "paper,fast"),
     "bench-realtime: --preset: unknown ['fast']; allowed: paper, dreach, graded, graded_fine, graded_precise"),
    (("--dof", "1,1"), "bench-realtime: --dof: a value appears twice in [1, 1]"),
    (("--dof", "1,x"), "bench-realtime: --dof: expected a comma list of int, got '1,x'"),
    (("--replot", "no/such/bench.json"), "no/such/bench.json: --replot bench.json file not found")])
def test_cli_bad_option_is_one_line(tmp_path, args, line):
    proc = run_cli("bench-realtime", *args, "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: {line}"]


def test_replot_refuses_to_write_over_its_source(tmp_path):
    src = tmp_path / "run" / "bench.json"
    src.parent.mkdir()
    src.write_text("{}")
    proc = run_cli("bench-realtime", "--replot", str(src), "--out", str(src.parent))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"error: bench-realtime: --out {src.parent}: holds the replotted file {src}; give another "
        "directory"]
    assert src.read_text() == "{}"


def test_bench_engine_names_its_replacement():
    proc = run_cli("bench-engine", "--dofs", "1,6")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: bench-engine: folded into bench-realtime; use `dreach bench-realtime --backend "
        "numba --breakdown` (options: docs/benchmarks.md)"]
