"""Shared fixtures, and the two test lanes.

``make test`` runs every test (what CI runs). ``make test-fast`` runs ``pytest -m "not slow"``:
everything but the tests marked ``slow``. A test is slow if it is marked so itself, if it needs
NEST (marked ``nest``), or if its file is named in SLOW_FILES (a file opts in by its name there
or by ``pytestmark = pytest.mark.slow``).
"""

from __future__ import annotations

import signal
import sys

import pytest

# Files whose tests are slow as a whole: resume by killed subprocesses, the Dask cluster, the
# renderer, the property tests (hypothesis), bench-realtime runs of the real CLI.
SLOW_FILES = frozenset({
    "test_resume.py", "test_sweep_cluster.py", "test_render.py", "test_garbage.py",
    "test_overwrite_safety.py", "test_nest_bench.py", "test_cli_smoke.py",
})


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        if item.path.name in SLOW_FILES or item.get_closest_marker("nest") is not None:
            item.add_marker(slow)


@pytest.fixture
def cli(capsys):
    """``cli(*args)`` runs ``dreach ARGS`` in this process: (exit code, stdout, stderr). The
    signal handlers the CLI installs are put back afterwards."""
    from dreach import cli as cli_module

    def run(*args: str) -> tuple[int, str, str]:
        saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        argv, sys.argv = sys.argv, ["dreach", *args]
        try:
            cli_module.main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        finally:
            sys.argv = argv
            for s, h in saved.items():
                signal.signal(s, h)
        out, err = capsys.readouterr()
        return code, out, err

    return run
