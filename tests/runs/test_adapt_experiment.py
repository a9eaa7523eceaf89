"""experiments/adapt_small.yaml end to end: the committed cut-down adaptation experiment runs,
writes the perturbed rows and adaptation.csv, and its frozen network does not recover."""

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from dreach.loop.adaptation import ADAPTATION_COLUMNS
from dreach.loop.results import ADAPT_COLUMNS, TARGET_COLUMNS

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_adapt_small_runs_end_to_end(tmp_path):
    out = tmp_path / "adapt"
    proc = subprocess.run([sys.executable, "-m", "dreach.cli", "run",
                           str(ROOT / "experiments" / "adapt_small.yaml"), "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    t = pd.read_csv(out / "targets.csv", keep_default_na=False)
    assert list(t.columns) == TARGET_COLUMNS + ADAPT_COLUMNS
    sizes = t.groupby(["controller", "phase"]).size().to_dict()
    for controller in ("snn", "snn_frozen", "ik"):
        assert (sizes[(controller, "learn")], sizes[(controller, "reverse")],
                sizes[(controller, "nominal")]) == (4, 6, 4)
    assert set(t[t.phase == "reverse"]["perturb_joints"].astype(str)) == {"1"}
    a = pd.read_csv(out / "adaptation.csv")
    assert list(a.columns) == ADAPTATION_COLUMNS
    assert len(a) == 3 * 3 * 3  # controllers x schedule phases x (arm + 2 joints)
    arm = a[a.joint == "all"].set_index(["controller", "phase"])
    # the reversed joint drives the arm away: neither the nominal IK model nor the frozen network
    # reaches a target of the reverse phase; 6 targets are fewer than the window, so no recovery
    for controller in ("ik", "snn_frozen"):
        assert arm.loc[(controller, "reverse"), "reached_first"] == 0.0
    assert arm["cycles_to_recover"].loc[(slice(None), "reverse")].isna().all()
    assert (arm.loc[(slice(None), "reverse"), "change"] == "reverse @1").all()


def _perturbed_spec(tmp_path):
    from tiny import tiny_spec, write_spec

    data = tiny_spec(seeds=(0, 1))
    data.update({"robot": {"kind": "ur5", "dof": 2}, "network": {"preset": "graded"},
                 "schedule": [
                     {"name": "learn", "reward": "towards", "targets": 2},
                     {"name": "changed", "reward": "towards", "targets": 3, "perturb": [
                         {"kind": "delay", "joints": [0], "value": 3, "scope": "phase"},
                         {"kind": "noise", "joints": [1], "value": 1, "scope": "phase"}]},
                     {"name": "nominal", "reward": "towards", "targets": 1}],
                 "evaluation": {"targets": 1, "baseline": True},
                 "output": {"steps_csv": False, "plots": False, "checkpoint_s": 0.001}})
    return write_spec(tmp_path / "perturbed.yaml", data)


@pytest.mark.slow
@pytest.mark.parametrize("stage", [0, 3, 4])  # the online network, the frozen one, the IK controller
def test_a_perturbed_run_killed_in_a_stage_resumes_to_the_same_bytes(tmp_path, stage):
    """SIGKILL right after the 2nd checkpoint inside a stage (the delay's commands in flight and
    the noise keyed by cycle are part of what continues), then --resume: the uninterrupted bytes."""
    import signal

    from tiny import dreach

    spec = _perturbed_spec(tmp_path)
    whole = dreach("run", str(spec), "--out", str(tmp_path / "whole"), "--no-progress")
    assert whole.returncode == 0, whole.stderr[-2000:]
    prelude = ("import os, signal\nfrom dreach.runs import stages\norig = stages.checkpoint\n"
               "calls = [0]\ndef patched(*a, **k):\n    orig(*a, **k)\n"
               f"    calls[0] += a[4] == {stage} and a[5] is not None\n"
               "    if calls[0] == 2: os.kill(os.getpid(), signal.SIGKILL)\n"
               "stages.checkpoint = patched\n")
    out = tmp_path / "cut"
    killed = dreach("run", str(spec), "--out", str(out), "--no-progress", prelude=prelude)
    assert killed.returncode == -signal.SIGKILL, (killed.returncode, killed.stderr[-2000:])
    resumed = dreach("run", str(spec), "--out", str(out), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    for name in ("targets.csv", "adaptation.csv", "weights.npz"):
        assert (out / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name
