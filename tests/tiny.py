"""A tiny spec (1 DoF, 3 targets per stage, 40-step timeout) and the CLI run in this process for end-to-end tests."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from dreach.arms.ik.targets import TargetSet

ROOT = Path(__file__).resolve().parents[1]


def tiny_spec(seeds=(5, 6, 7), **over) -> dict:
    """Runs finish their targets at different steps (reach 20 deg, hold 3), so some runs wait."""
    data = {
        "name": "tiny",
        "robot": {"kind": "ur5", "dof": 1},
        "dataset": {"train": {"n": 100, "seed": 1, "path": str(ROOT / "data/ur5_train.csv")},
                    "test": {"n": 100, "seed": 2, "path": str(ROOT / "data/ur5_test.csv")}},
        "network": {"preset": "dreach"},
        "schedule": [{"reward": "towards", "targets": 3}],
        "metrics": {"reach_deg": 20.0, "hold_steps": 3, "miss_reset_steps": 2, "timeout_steps": 40},
        "evaluation": {"targets": 3},
        "runs": {"seeds": list(seeds)},
        "output": {"plots": False, "checkpoint_s": 0},
    }
    for key, value in over.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) and key in data else value
    return data


def write_spec(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def dreach(*args: str, prelude: str = "", timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the CLI in a fresh interpreter; ``prelude`` is Python run first (to patch a function)."""
    code = f"import sys\n{prelude}\nfrom dreach.cli import main\nsys.argv = ['dreach', *sys.argv[1:]]\nmain()\n"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=timeout)


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    """``dreach ARGS`` in this process, through the real entry point: (exit code, stdout,
    stderr). The signal handlers the CLI installs are put back afterwards."""
    from dreach import cli

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    argv, sys.argv = sys.argv, ["dreach", *args]
    try:
        cli.main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
        for sig, handler in saved.items():
            signal.signal(sig, handler)
    out = capsys.readouterr()
    return code, out.out, out.err


def cli_lines(capsys, *args: str) -> tuple[int, list[str], list[str]]:
    """``dreach ARGS`` in this process: (exit code, stdout lines, stderr lines)."""
    code, out, err = run_cli(capsys, *args)
    return code, out.splitlines(), err.strip().splitlines()


def refused(capsys, *args: str, match: str) -> str:
    code, _, err = cli_lines(capsys, *args)
    assert code == 2 and len(err) == 1 and match in err[0], (code, err)
    return err[0]


def joint_targets(q_rows):
    """A TargetSet of joint targets (degrees, rows shorter than 6 joints padded with 0), ids from
    10, no poses: for loop tests that score joint distances only."""
    q = np.zeros((len(q_rows), 6))
    for i, row in enumerate(q_rows):
        q[i, : len(row)] = row
    n = len(q_rows)
    return TargetSet(np.arange(10, 10 + n), q, np.zeros((n, 3)), np.tile([0, 0, 0, 1.0], (n, 1)))
