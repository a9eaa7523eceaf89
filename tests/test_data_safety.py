"""Inputs are read-only, an output dir belongs to one run, and every user error is one line, exit 2."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from tiny import ROOT, run_cli, tiny_spec, write_spec

from dreach.exceptions import DatasetError, WeightsError
from dreach.files.io import sha256_file
from dreach.loop import build
from dreach.runs import experiment
from dreach.spec import ExperimentSpec


def one_line_error(capsys, *args: str, match: str = "") -> str:
    code, _, err = run_cli(capsys, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, err)
    assert match in lines[0], lines[0]
    return lines[0]


def _copy_datasets(tmp_path):
    for name in ("ur5_train", "ur5_test"):
        for ext in (".csv", ".json"):
            shutil.copy(ROOT / "data" / f"{name}{ext}", tmp_path / f"{name}{ext}")
    return tmp_path / "ur5_train.csv", tmp_path / "ur5_test.csv"


# ------------------------------------------------------------------------------ read-only inputs
def test_a_missing_dataset_is_an_error_and_nothing_is_regenerated(tmp_path, capsys):
    train, _ = _copy_datasets(tmp_path)
    before = train.read_bytes()
    data = tiny_spec(dataset={"train": {"n": 100, "seed": 1, "path": str(train)},
                              "test": {"n": 100, "seed": 2, "path": str(tmp_path / "typo.csv")}})
    spec = write_spec(tmp_path / "s.yaml", data)
    line = one_line_error(capsys, "run", str(spec), "--out", str(tmp_path / "o"), "--no-progress",
                          match="typo.csv")
    assert "dataset.test.path" in line and "gen-dataset --spec" in line
    assert train.read_bytes() == before and not (tmp_path / "typo.csv").exists()
    assert not (tmp_path / "o").exists()  # nothing claimed before the inputs are checked


def test_gen_dataset_never_replaces_a_dataset_without_force(tmp_path, capsys):
    out = tmp_path / "c.csv"
    args = ("gen-dataset", "--robot", "chain", "--dof", "2", "--n", "4", "--out", str(out))
    assert run_cli(capsys, *args)[0] == 0
    first = out.read_bytes()
    one_line_error(capsys, *args[:-2], "--seed", "3", "--out", str(out), match="--force")
    assert out.read_bytes() == first
    assert run_cli(capsys, *args[:-2], "--seed", "3", "--out", str(out), "--force")[0] == 0
    assert out.read_bytes() != first


def test_gen_dataset_spec_refuses_existing_splits_and_make_datasets_fills_only_the_missing_one(
        tmp_path, capsys):
    data = tiny_spec(robot={"kind": "chain", "dof": 2},
                     dataset={"train": {"n": 5, "seed": 1, "path": str(tmp_path / "tr.csv")},
                              "test": {"n": 4, "seed": 2, "path": str(tmp_path / "te.csv")}})
    spec_path = write_spec(tmp_path / "s.yaml", data)
    assert run_cli(capsys, "gen-dataset", "--spec", str(spec_path))[0] == 0
    train_bytes = (tmp_path / "tr.csv").read_bytes()
    one_line_error(capsys, "gen-dataset", "--spec", str(spec_path), match="--force")
    (tmp_path / "te.csv").unlink()
    (tmp_path / "te.json").unlink()
    spec = ExperimentSpec.model_validate(data)
    with pytest.raises(DatasetError, match="gen-dataset"):
        build.load_targets(spec, "test")
    targets = build.load_targets(spec, "test", make_datasets=True)
    assert len(targets) == 4 and (tmp_path / "tr.csv").read_bytes() == train_bytes


def test_evaluate_never_modifies_its_weights(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    train_dir = tmp_path / "t"
    assert run_cli(capsys, "train", str(spec), "--out", str(train_dir), "--no-progress")[0] == 0
    weights = train_dir / "weights.npz"
    before = weights.read_bytes()
    one_line_error(capsys, "evaluate", str(spec), "--weights", str(weights), "--out",
                   str(train_dir), "--no-progress", match="is an input of this command")
    one_line_error(capsys, "evaluate", str(spec), "--weights", str(weights), "--out", str(train_dir),
                   "--no-progress", "--overwrite", match="is an input of this command")
    assert run_cli(capsys, "evaluate", str(spec), "--weights", str(weights), "--out",
                   str(tmp_path / "e"), "--no-progress", "--learning", "online")[0] == 0
    assert weights.read_bytes() == before


# ------------------------------------------------------------------------------ owned output dirs
def test_a_rerun_is_refused_and_overwrite_removes_only_what_dreach_wrote(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], output={"plots": True}))
    out = tmp_path / "o"
    assert run_cli(capsys, "run", str(spec), "--out", str(out), "--no-progress")[0] == 0
    (out / "my_notes.txt").write_text("mine")
    written = json.loads((out / "manifest.json").read_text())["files"]
    assert "reached.png" in written and "targets.csv" in written
    line = one_line_error(capsys, "run", str(spec), "--out", str(out), "--no-progress")
    assert "--resume" in line and "--overwrite" in line
    quick = write_spec(tmp_path / "q.yaml", tiny_spec([5], schedule=[{"reward": "towards", "steps": 2}]))
    assert run_cli(capsys, "run", str(quick), "--out", str(out), "--no-progress", "--overwrite")[0] == 0
    assert (out / "my_notes.txt").read_text() == "mine"
    assert not (out / "reached.png").exists()  # the earlier run's plot went with its other outputs
    code, _, err = run_cli(capsys, "run", str(quick), "--out", str(out), "--no-progress", "--resume")
    assert code == 0, err  # resuming a complete run changes nothing


def test_a_dir_with_files_dreach_did_not_write_is_refused(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = tmp_path / "o"
    (out / "targets.csv").mkdir(parents=True)  # the name taken by a directory
    one_line_error(capsys, "run", str(spec), "--out", str(out), "--no-progress", match="targets.csv")
    one_line_error(capsys, "run", str(spec), "--out", str(tmp_path / "new"), "--no-progress",
                   "--resume", match="nothing to resume")


def test_a_full_disk_is_one_line(tmp_path, capsys, monkeypatch):
    import errno

    import dreach.files.io as io

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io.os, "fsync", full)
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    one_line_error(capsys, "run", str(spec), "--out", str(tmp_path / "o"), "--no-progress",
                   match="manifest.json: cannot write (No space left on device)")
    assert not list((tmp_path / "o").glob(".*.tmp"))


# ------------------------------------------------------------------------------ one-line errors
@pytest.mark.parametrize("text,match", [
    (b"", "empty"),
    (b"\x00\x01\x02binary\xff", "not UTF-8"),
    ("name: x\n".encode("utf-16"), "not UTF-8"),
    (b"name: a\nname: b\n", "duplicate key 'name'"),
    (b"network:\n  synapse: {b: .nan}\n", "network.synapse.b"),
    (b"robot: {max_speed_deg_s: .inf}\n", "robot.max_speed_deg_s"),
    (b"schedule:\n  - {reward: towards, targets: 1000000000000000000000000000000}\n", "1000000"),
    (b"runs: {seeds: [1, 1]}\n", "seed 1 appears twice"),
])
def test_bad_spec_files_are_one_line(tmp_path, capsys, text, match):
    path = tmp_path / "bad.yaml"
    path.write_bytes(text)
    one_line_error(capsys, "validate", str(path), match=match)


@pytest.mark.parametrize("args,match", [
    (("gen-dataset", "--seed", "-1", "--out", "x.csv"), "--seed"),
    (("bench-engine", "--cycles", "0"), "bench-realtime --backend numba --breakdown"),
    (("bench-ik", "--timeout-ms", "-1"), "--timeout-ms"),
    (("bench-realtime", "--threads", "99"), "--threads"),
])
def test_bad_options_are_one_line(capsys, args, match):
    one_line_error(capsys, *args, match=match)


def test_evaluation_targets_beyond_the_test_set(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], evaluation={"targets": 101}))
    one_line_error(capsys, "run", str(spec), "--out", str(tmp_path / "o"), "--no-progress",
                   match="evaluation.targets: 101 exceeds the 100 targets")


def _mkdir(path):
    path.mkdir()
    return path


def _rewrite_dataset(tmp_path, edit):
    train, _ = _copy_datasets(tmp_path)
    lines = train.read_text().splitlines(keepends=True)
    train.write_text("".join(edit(lines)))
    side = train.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["sha256"] = sha256_file(train)  # a consistent sidecar: the rows themselves are wrong
    side.write_text(json.dumps(meta))
    return train


def test_datasets_are_checked_for_joint_limits_and_unique_ids(tmp_path):
    from dreach.arms.ik.datafile import load_dataset

    def beyond(lines):
        f = lines[1].split(",")
        f[8] = "400.000000000"  # q1_deg beyond the UR5's +-360
        return [lines[0], ",".join(f), *lines[2:]]

    with pytest.raises(DatasetError, match="q1_deg = 400.0 on line 2 is outside"):
        load_dataset(_rewrite_dataset(_mkdir(tmp_path / "a"), beyond), 6)

    def dup(lines):
        return [lines[0], lines[1], lines[1], *lines[3:]]

    with pytest.raises(DatasetError, match="appears twice"):
        load_dataset(_rewrite_dataset(_mkdir(tmp_path / "b"), dup), 6)


def _checkpoint(tmp_path):
    spec = ExperimentSpec.model_validate(tiny_spec([5], schedule=[{"reward": "towards", "steps": 3}]))
    experiment.train(spec, tmp_path / "t", show_progress=False)
    with np.load(tmp_path / "t/weights.npz") as z:
        return spec, {k: z[k] for k in z.files}


def test_damaged_checkpoints_are_weights_errors(tmp_path):
    spec, good = _checkpoint(tmp_path)
    nets = build.make_networks(spec, [5])
    path = tmp_path / "bad.npz"
    raw = (tmp_path / "t/weights.npz").read_bytes()
    cases = {
        "truncated": lambda: path.write_bytes(raw[: len(raw) // 2]),
        "empty": lambda: np.savez(path),
        "nan": lambda: np.savez(path, **{**good, "w": np.full_like(good["w"], np.nan)}),
        "dtype": lambda: np.savez(path, **{**good, "w": good["w"].astype(np.float32)}),
        "shape": lambda: np.savez(path, **{**good, "w": good["w"][:, :3]}),
        "cycle": lambda: np.savez(path, **{**good, "cycle": np.arange(3)}),
        "directory": lambda: path.mkdir(),
    }
    for name, make in cases.items():
        if path.is_dir():
            path.rmdir()
        path.unlink(missing_ok=True)
        make()
        with pytest.raises(WeightsError, match="bad.npz"):
            build.load_weights(nets, path)
        assert name


def test_bench_realtime_owns_its_output_dir(tmp_path, capsys):
    args = ("bench-realtime", "--dof", "1", "--backend", "numba", "--threads", "1", "--cycles", "1",
            "--warmup", "0", "--loop", "snn", "--out", str(tmp_path / "b"))
    code, _, err = run_cli(capsys, *args)
    assert code == 0, err
    line = one_line_error(capsys, *args)
    assert "--overwrite" in line and "--resume" not in line  # a bench is not resumable
    assert run_cli(capsys, *args, "--overwrite")[0] == 0


def test_evaluate_resume_refuses_other_weights(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], schedule=[{"reward": "towards", "steps": 3}]))
    for name in ("t1", "t2"):
        assert run_cli(capsys, "train", str(spec), "--out", str(tmp_path / name), "--no-progress")[0] == 0
    other = tmp_path / "other.npz"
    z = dict(np.load(tmp_path / "t2/weights.npz"))
    z["w"] = np.clip(z["w"] - 0.5, 10.0, 1000.0)  # another (valid) checkpoint
    np.savez(other, **z)
    args = ("evaluate", str(spec), "--out", str(tmp_path / "e"), "--no-progress")
    assert run_cli(capsys, *args, "--weights", str(tmp_path / "t1/weights.npz"))[0] == 0
    one_line_error(capsys, *args, "--weights", str(other), "--resume", match="sha256 differs")


@pytest.mark.parametrize("over,match", [({"network": {"backend": "nest"}}, "network.backend"),
                                        ({"robot": {"kind": "ur5", "dof": 1, "stepping": "dynamic"}},
                                         "robot.stepping")])
def test_resume_is_refused_where_state_cannot_be_saved(tmp_path, capsys, over, match):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], **over))
    one_line_error(capsys, "run", str(spec), "--out", str(tmp_path / "o"), "--no-progress", "--resume",
                   match=match)
    assert not (tmp_path / "o").exists()


def test_evaluate_resume_refuses_another_learning_mode(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], schedule=[{"reward": "towards", "steps": 3}]))
    assert run_cli(capsys, "train", str(spec), "--out", str(tmp_path / "t"), "--no-progress")[0] == 0
    args = ("evaluate", str(spec), "--weights", str(tmp_path / "t/weights.npz"), "--out",
            str(tmp_path / "e"), "--no-progress")
    assert run_cli(capsys, *args)[0] == 0
    one_line_error(capsys, *args, "--learning", "online", "--resume", match="--learning")


def test_two_processes_never_write_into_one_dir(tmp_path):
    from dreach.exceptions import OutputError
    from dreach.files.outdir import OutputDir

    first = OutputDir.claim(tmp_path / "o", "run", "sha")
    with pytest.raises(OutputError, match="another dreach process"):
        OutputDir.claim(tmp_path / "o", "run", "sha", resume=True)
    first.release()
    OutputDir.claim(tmp_path / "o", "run", "sha", resume=True).release()
