"""Resume after a SIGKILL at any moment gives the bytes of an uninterrupted run; SIGTERM and SIGHUP
stop like SIGINT; a run's rows do not depend on its batch-mates (train, evaluate, a sweep cell)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from tiny import ROOT, dreach, tiny_spec, write_spec

from dreach.runs import experiment
from dreach.spec import ExperimentSpec

OUTPUTS = ("targets.csv", "steps.csv", "target_poses.csv", "weights.npz")

# Each prelude SIGKILLs the process at one moment: (function patched, the nth of its calls that
# match the condition on its arguments ``a`` kills, after or inside the call).
KILL_AT = {
    "training, after the 2nd checkpoint": ("checkpoint", 2, "after", "True"),
    "training, halfway through writing a checkpoint": ("journal.write_npz_atomic build.write_npz_atomic",
                                                        3, "inside", "True"),
    "evaluation, rows journaled but not checkpointed": ("Journal.append", 2, "after", "a[1] == 1"),
    "IK baseline, after its 1st checkpoint": ("checkpoint", 1, "after", "a[4] == 2 and a[5] is not None"),
    "final writes, between targets.csv and steps.csv": ("Journal.write_table", 1, "after", "True"),
    "final writes, between steps.csv and target_poses.csv": ("Journal.write_table", 2, "after", "True"),
}


def _prelude(func: str, nth: int, where: str, when: str = "True") -> str:
    """``func``: a name in dreach.runs.experiment (``Class.method`` too), or ``module.name`` of
    dreach.runs.journal / dreach.loop.build; several, space-separated, share one call count."""
    if " " in func:  # one patched function in each place, one count
        heads = [_prelude(f, nth, where, when) for f in func.split()]
        return heads[0] + "".join(h.split("calls = [0]\n", 1)[1] for h in heads[1:])
    owner, _, name = func.rpartition(".")
    target = owner if owner in ("journal", "build") else (
        f"experiment.{owner}" if owner else "stages" if name == "checkpoint" else "experiment")
    tag = f"{owner}_{name}".replace(".", "_")
    body = {
        "after": "res = orig(*a, **k)\n        if calls[0] == NTH and " + when + ":\n"
                 "            os.kill(os.getpid(), signal.SIGKILL)\n"
                 "        return res",
        # kill while the temporary file is half-written: the partial temp file stays behind
        "inside": f"if calls[0] == NTH and {when}:\n"
                  "            p = a[0]; tmp = p.parent / ('.' + p.name + '.killed.tmp')\n"
                  "            tmp.write_bytes(b'PK partial'); os.kill(os.getpid(), signal.SIGKILL)\n"
                  "        return orig(*a, **k)",
    }[where]
    return ("import os, signal\nfrom dreach.loop import build\nfrom dreach.runs import experiment, journal, stages\n"
            f"NTH = {nth}\ncalls = [0]\n"
            f"orig_{tag} = {target}.{name}\n"
            f"def patched_{tag}(*a, **k):\n        orig = orig_{tag}\n        calls[0] += bool({when})\n"
            f"        {body}\n"
            f"setattr({target}, '{name}', patched_{tag})\n")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of the tiny spec."""
    tmp = tmp_path_factory.mktemp("ref")
    spec = write_spec(tmp / "tiny.yaml", tiny_spec())
    out = dreach("run", str(spec), "--out", str(tmp / "ref"), "--no-progress")
    assert out.returncode == 0, out.stderr
    return spec, {n: (tmp / "ref" / n).read_bytes() for n in OUTPUTS}


def _no_leftovers(out_dir):
    left = [p.name for p in out_dir.rglob("*") if p.name.endswith(".tmp") or p.name == ".resume"]
    assert left == [], left


@pytest.mark.parametrize("moment", list(KILL_AT))
def test_sigkill_then_resume_gives_the_uninterrupted_bytes(reference, tmp_path, moment):
    spec, ref = reference
    out_dir = tmp_path / "out"
    killed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress",
                    prelude=_prelude(*KILL_AT[moment]))
    assert killed.returncode == -signal.SIGKILL, (killed.returncode, killed.stderr[-2000:])
    again = dreach("run", str(spec), "--out", str(out_dir), "--no-progress")
    assert again.returncode == 2 and "--resume" in again.stderr and "--overwrite" in again.stderr
    resumed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in OUTPUTS:
        assert (out_dir / name).read_bytes() == ref[name], name
    _no_leftovers(out_dir)


def test_sigkill_at_a_wall_clock_moment_then_resume(reference, tmp_path):
    """A kill from outside, at whatever the run is doing 0.1 s after its first checkpoint (on an
    idle machine that may already be the final clean-up, which a resume must also survive)."""
    spec, ref = reference
    out_dir = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "dreach.cli", "run", str(spec), "--out",
                             str(out_dir), "--no-progress"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    deadline = time.monotonic() + 120
    while not (out_dir / ".resume/state.npz").exists() and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait(60)
    # killed before it ended: the kill's exit status (the resume state may be left, or be in the
    # middle of its removal)
    assert proc.returncode == -signal.SIGKILL, ("the run ended before the kill", proc.returncode)
    resumed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in OUTPUTS:
        assert (out_dir / name).read_bytes() == ref[name], name


def test_sigkill_while_the_journals_are_removed_then_resume(reference, tmp_path):
    """A kill after the run is complete, between removing its first and second journal file (the
    manifest still listing both): the resume takes the gone one as dreach's own removal, finishes
    the clean-up, and the outputs are the uninterrupted run's."""
    spec, ref = reference
    out_dir = tmp_path / "out"
    prelude = ("import os, signal\nfrom dreach.files.outdir import OutputDir\norig = OutputDir.discard\n"
               "calls = [0]\ndef patched(self, name):\n    orig(self, name)\n    calls[0] += 1\n"
               "    if calls[0] == 1: os.kill(os.getpid(), signal.SIGKILL)\n"
               "OutputDir.discard = patched\n")
    killed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", prelude=prelude)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    left = sorted(p.name for p in (out_dir / ".resume").iterdir())
    assert left, "the kill came before any journal was left"
    resumed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert not (out_dir / ".resume").exists()
    for name in OUTPUTS:
        assert (out_dir / name).read_bytes() == ref[name], name


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_signal_stops_with_one_line_and_resumes(reference, tmp_path, sig):
    spec, ref = reference
    out_dir = tmp_path / "out"
    # the signal arrives while the loop runs (from inside, at the 3rd checkpoint: deterministic)
    prelude = ("import os, signal\nfrom dreach.runs import stages\norig = stages.checkpoint\n"
               "calls = [0]\ndef patched(*a, **k):\n    calls[0] += 1\n    orig(*a, **k)\n"
               f"    if calls[0] == 3: os.kill(os.getpid(), {int(sig)})\n"
               "stages.checkpoint = patched\n")
    stopped = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", prelude=prelude)
    assert stopped.returncode == 128 + sig, stopped.stderr
    lines = stopped.stderr.strip().splitlines()
    assert len(lines) == 1 and sig.name in lines[0] and "--resume" in lines[0], stopped.stderr
    assert "Traceback" not in stopped.stderr
    partial = pd.read_csv(out_dir / "targets.csv")
    assert 0 < len(partial) < len(pd.read_csv(pd.io.common.BytesIO(ref["targets.csv"])))
    assert not list(out_dir.rglob("*.tmp"))
    resumed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in OUTPUTS:
        assert (out_dir / name).read_bytes() == ref[name], name
    # every stage's costs; the training's of its part after the checkpoint it resumed from
    costs = {c["stage"]: c for c in json.loads((out_dir / "manifest.json").read_text())["stage_costs"]}
    assert list(costs) == ["train", "test", "ik"]
    assert costs["train"].get("resumed") is True
    assert not any("resumed" in costs[name] for name in ("test", "ik"))


def test_resume_refuses_another_spec(reference, tmp_path):
    spec, _ = reference
    out_dir = tmp_path / "out"
    prelude = _prelude("checkpoint", 2, "after")
    assert dreach("run", str(spec), "--out", str(out_dir), "--no-progress", prelude=prelude).returncode < 0
    other = write_spec(tmp_path / "other.yaml", tiny_spec(metrics={"timeout_steps": 41}))
    out = dreach("run", str(other), "--out", str(out_dir), "--no-progress", "--resume")
    assert out.returncode == 2 and "sha256" in out.stderr and len(out.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------- batch-mates
def _spec(tmp_path, seeds, **over) -> ExperimentSpec:
    return ExperimentSpec.model_validate(tiny_spec(seeds, **over))


def _rows(path, seed) -> pd.DataFrame:
    frame = pd.read_csv(path, dtype=str)
    return frame[frame["seed"] == str(seed)].reset_index(drop=True)


def test_a_run_alone_equals_the_same_run_among_batch_mates(tmp_path):
    """Seed 6 alone, and at position 1 of [7, 6, 5]: the same targets.csv and steps.csv rows (train),
    and, from each one's checkpoint, the same evaluation rows."""
    alone, batch = _spec(tmp_path, [6]), _spec(tmp_path, [7, 6, 5])
    experiment.train(alone, tmp_path / "a", show_progress=False)
    experiment.train(batch, tmp_path / "b", show_progress=False)
    steps_b = pd.read_csv(tmp_path / "b/steps.csv")
    counts = steps_b.groupby("seed").size()
    assert counts.nunique() > 1, "the runs must finish at different steps for the test to bite"
    for name in ("targets.csv", "steps.csv"):
        pd.testing.assert_frame_equal(_rows(tmp_path / "a" / name, 6), _rows(tmp_path / "b" / name, 6))
    experiment.evaluate(alone, tmp_path / "a/weights.npz", tmp_path / "ea", show_progress=False)
    experiment.evaluate(batch, tmp_path / "b/weights.npz", tmp_path / "eb", show_progress=False)
    for name in ("targets.csv", "steps.csv"):
        pd.testing.assert_frame_equal(_rows(tmp_path / "ea" / name, 6), _rows(tmp_path / "eb" / name, 6))


def test_run_equals_train_then_evaluate(tmp_path):
    spec = _spec(tmp_path, [5, 6])
    experiment.run(spec, tmp_path / "r", show_progress=False)
    experiment.train(spec, tmp_path / "t", show_progress=False)
    experiment.evaluate(spec, tmp_path / "t/weights.npz", tmp_path / "e", show_progress=False)
    run_rows = pd.read_csv(tmp_path / "r/targets.csv", dtype=str)
    pd.testing.assert_frame_equal(run_rows[run_rows["phase"] == "test"].reset_index(drop=True),
                                  pd.read_csv(tmp_path / "e/targets.csv", dtype=str))


def test_a_sweep_cell_does_not_depend_on_its_batch_mates(tmp_path):
    from dreach.sweep import run_sweep

    sweep = {"dof": [1], "train_targets": [2], "workers": 1}
    for name, seeds in (("alone", [6]), ("batch", [5, 6, 7])):
        spec = _spec(tmp_path, seeds, sweep=sweep, output={"dir": str(tmp_path / name)})
        run_sweep(spec, tmp_path / name, show_progress=False)
    pd.testing.assert_frame_equal(_rows(tmp_path / "alone/targets.csv", 6),
                                  _rows(tmp_path / "batch/targets.csv", 6))


def test_a_run_is_the_same_at_one_and_two_threads(tmp_path):
    """16 joints: the engine takes its parallel kernel at two threads; the bytes do not change."""
    import os

    from dreach.arms.ik.dataset import generate_spec_datasets

    data = tiny_spec([5, 6], robot={"kind": "chain", "dof": 16},
                     dataset={"train": {"n": 3, "seed": 1, "path": str(tmp_path / "tr.csv")},
                              "test": {"n": 2, "seed": 2, "path": str(tmp_path / "te.csv")}},
                     metrics={"timeout_steps": 15}, evaluation={"targets": 2})
    generate_spec_datasets(ExperimentSpec.model_validate(data))
    spec = write_spec(tmp_path / "s.yaml", data)
    outs = []
    for threads in ("1", "2"):
        out = tmp_path / f"t{threads}"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": threads}
        proc = subprocess.run([sys.executable, "-m", "dreach.cli", "run", str(spec), "--out", str(out),
                               "--no-progress"], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append({n: (out / n).read_bytes() for n in OUTPUTS})
    assert outs[0] == outs[1]


@pytest.mark.parametrize("where", ["command_targets", "Journal.write_table"])
def test_sigterm_during_start_up_or_final_writes(reference, tmp_path, where):
    """Outside the loop a signal stops at once: one line, exit 143, no temporary file left."""
    spec, ref = reference
    out_dir = tmp_path / "out"
    owner, _, name = where.rpartition(".")
    target = f"experiment.{owner}" if owner else "experiment"
    prelude = (f"import os, signal\nfrom dreach.runs import experiment\norig = {target}.{name}\n"
               "def patched(*a, **k):\n    os.kill(os.getpid(), signal.SIGTERM)\n"
               "    return orig(*a, **k)\n"
               f"setattr({target}, '{name}', patched)\n")
    stopped = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", prelude=prelude)
    assert stopped.returncode == 143, stopped.stderr
    lines = stopped.stderr.strip().splitlines()
    assert len(lines) == 1 and "SIGTERM" in lines[0] and "Traceback" not in stopped.stderr
    assert not list(tmp_path.rglob("*.tmp"))
    if where == "command_targets":
        assert not out_dir.exists()  # stopped before the output dir was claimed
        return
    resumed = dreach("run", str(spec), "--out", str(out_dir), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in OUTPUTS:
        assert (out_dir / name).read_bytes() == ref[name], name


def test_combined_checkpoints_split_back_bit_for_bit():
    """Per-run engine states -> one checkpoint -> per-run states: every array equal, including
    values that differ between runs without a network axis (each run's cycle counter)."""
    from dreach.snn.batch import combine_states, split_state
    from dreach.snn.network import JointNetworks

    spec = ExperimentSpec.model_validate(tiny_spec([3, 4, 9], robot={"kind": "ur5", "dof": 2}))
    engines = [JointNetworks(spec.network, 1, 2, [s]) for s in (3, 4, 9)]
    z = np.zeros((1, 2))
    for active in ([1, 1, 1], [1, 0, 1], [0, 0, 1]):  # the runs end up at cycles 2, 1 and 3
        for eng, on in zip(engines, active, strict=True):
            if on:
                eng.step(z, z + 10.0, z, z, np.ones(1, dtype=bool))
    states = [e.state_dict() for e in engines]
    combined = combine_states(states, 2)
    assert combined["run_cycles"].tolist() == [2, 1, 3] and combined["w"].shape[0] == 6
    for orig, back in zip(states, split_state(combined, 3, 2), strict=True):
        assert set(orig) == set(back)
        for key in orig:
            assert np.array_equal(np.asarray(orig[key]), np.asarray(back[key])), key


def test_a_sweep_owns_its_dir_and_resumes(tmp_path):
    from dreach.exceptions import OutputError
    from dreach.sweep import run_sweep

    sweep = {"dof": [1], "train_targets": [1, 2], "workers": 1}
    spec = _spec(tmp_path, [5], sweep=sweep, output={"dir": str(tmp_path / "s")})
    run_sweep(spec, tmp_path / "s", show_progress=False)
    first = (tmp_path / "s/targets.csv").read_bytes()
    with pytest.raises(OutputError, match="--resume"):
        run_sweep(spec, tmp_path / "s", show_progress=False)
    # a task's result lost (as if killed before it finished): resume reruns it, nothing else changes
    (tmp_path / "s/.tasks/dof1_k2_seed5.json").unlink()
    run_sweep(spec, tmp_path / "s", show_progress=False, resume=True)
    assert (tmp_path / "s/targets.csv").read_bytes() == first
    run_sweep(spec, tmp_path / "s", show_progress=False, overwrite=True)
    assert (tmp_path / "s/targets.csv").read_bytes() == first


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_train_and_evaluate_resume_after_sigkill(tmp_path, command):
    spec = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    extra = []
    if command == "evaluate":
        assert dreach("train", str(spec), "--out", str(tmp_path / "t"), "--no-progress").returncode == 0
        extra = ["--weights", str(tmp_path / "t/weights.npz")]
    ref = dreach(command, str(spec), *extra, "--out", str(tmp_path / "ref"), "--no-progress")
    assert ref.returncode == 0, ref.stderr
    out = ["--out", str(tmp_path / "k"), "--no-progress"]
    killed = dreach(command, str(spec), *extra, *out, prelude=_prelude("checkpoint", 2, "after"))
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    resumed = dreach(command, str(spec), *extra, *out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in OUTPUTS:
        assert (tmp_path / "k" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
