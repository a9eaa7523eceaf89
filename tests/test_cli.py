"""The CLI turns user errors into one line on stderr and exit code 2."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _dreach(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dreach.cli", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_validate_prints_resolved_spec():
    out = _dreach("validate", "experiments/quickstart.yaml")
    assert out.returncode == 0, out.stderr
    assert "tau_c_ms: 150.0" in out.stdout and "reach_deg: 5.0" in out.stdout


def test_bad_spec_exit_2_one_line_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schedule:\n  - {reward: toward, targets: 1}\n")
    out = _dreach("validate", str(bad))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "schedule[0].reward" in lines[0], out.stderr


def test_unknown_command_is_usage_error():
    out = _dreach("no-such-command")
    assert out.returncode == 2 and "Traceback" not in out.stderr
