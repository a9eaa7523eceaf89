"""``--resume`` trusts nothing in the output dir: every file it reads or extends must hold the bytes
the manifest records (no symlink, nothing dreach did not write), or it refuses in one line with
nothing changed; a run whose own files vanish while it runs stops with one line."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from tiny import run_cli, tiny_spec, write_spec

import dreach as dr
from dreach.exceptions import OutputError
from dreach.runs import journal, stages


def interrupted_run(tmp_path: Path, monkeypatch, after: int = 2) -> tuple[Path, Path]:
    """An output dir of `run` stopped (SIGINT to itself) after its ``after``-th checkpoint, with
    journals and a checkpoint under .resume/ (spec path, out dir)."""
    spec_path = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    out = tmp_path / "out"
    calls = [0]
    orig = journal.checkpoint

    def stop_after(*a, **k):
        orig(*a, **k)
        calls[0] += 1
        if calls[0] == after:
            os.kill(os.getpid(), signal.SIGINT)

    with monkeypatch.context() as m:
        m.setattr(stages, "checkpoint", stop_after)
        res = dr.run(dr.load_spec(spec_path), out)
    assert res.interrupted
    assert list((out / ".resume").glob("*.targets.csv")), "no journal to resume from"
    return spec_path, out


def resume(capsys, spec_path: Path, out: Path) -> tuple[int, str]:
    code, _, err = run_cli(capsys, "run", str(spec_path), "--out", str(out), "--resume", "--no-progress")
    return code, err


def refused(code: int, err: str, *words: str) -> None:
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err


def first_journal(out: Path) -> Path:
    return max((out / ".resume").glob("*.targets.csv"), key=lambda p: p.stat().st_size)


def test_an_untouched_interrupted_run_still_resumes(tmp_path, monkeypatch, capsys):
    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    code, err = resume(capsys, spec_path, out)
    assert code == 0, err
    assert not (out / ".resume").exists()


def test_a_journal_replaced_by_a_symlink_to_a_users_file_is_refused_and_the_file_untouched(
        tmp_path, monkeypatch, capsys):
    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    mine = tmp_path / "thesis.txt"
    mine.write_bytes(b"my words\n" * 4300)  # 38.7 KB
    before = (mine.read_bytes(), mine.stat().st_mtime_ns)
    victim = first_journal(out)
    victim.unlink()
    victim.symlink_to(mine)
    code, err = resume(capsys, spec_path, out)
    refused(code, err, f"{victim}: is a symlink, not a file dreach wrote; --resume refused")
    assert (mine.read_bytes(), mine.stat().st_mtime_ns) == before
    assert victim.is_symlink()


def test_a_resume_dir_replaced_by_a_symlink_to_a_users_dir_is_refused(tmp_path, monkeypatch, capsys):
    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    theirs = tmp_path / "theirs"
    (out / ".resume").rename(theirs)
    (out / ".resume").symlink_to(theirs)
    before = {p.name: p.read_bytes() for p in theirs.iterdir()}
    code, err = resume(capsys, spec_path, out)
    refused(code, err, "is reached through a symlink, not a file dreach wrote; --resume refused")
    assert {p.name: p.read_bytes() for p in theirs.iterdir()} == before


def change_one_digit(path: Path) -> None:
    text = path.read_text()
    lines = text.split("\n")
    row = 1 if lines[0].startswith(("target_id", "controller")) else 0
    i = next(i for i, c in enumerate(lines[row]) if c.isdigit())
    lines[row] = lines[row][:i] + str((int(lines[row][i]) + 1) % 10) + lines[row][i + 1:]
    path.write_text("\n".join(lines))


def test_one_changed_digit_in_a_journal_is_refused(tmp_path, monkeypatch, capsys):
    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    victim = first_journal(out)
    change_one_digit(victim)
    changed = victim.read_bytes()
    code, err = resume(capsys, spec_path, out)
    refused(code, err, f"{victim}: changed since dreach wrote it", "--resume refused, nothing changed")
    assert victim.read_bytes() == changed


def test_a_journal_removed_behind_the_checkpoint_is_refused(tmp_path, monkeypatch, capsys):
    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    victim = first_journal(out)
    victim.unlink()
    code, err = resume(capsys, spec_path, out)
    refused(code, err, f"{victim}: ", "--resume refused")
    assert "gone: the manifest lists it with" in err or "shorter than the" in err


def test_one_changed_digit_in_a_finished_runs_targets_csv_is_refused(tmp_path, capsys):
    spec_path = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    out = tmp_path / "out"
    dr.run(dr.load_spec(spec_path), out)
    change_one_digit(out / "targets.csv")
    code, err = resume(capsys, spec_path, out)
    refused(code, err, f"{out / 'targets.csv'}: changed since dreach wrote it")
    (out / "targets.csv").unlink()
    code, err = resume(capsys, spec_path, out)
    refused(code, err, f"{out / 'targets.csv'}: gone")


def test_one_changed_digit_in_an_rl_compare_cell_is_refused(tmp_path, capsys):
    data = tiny_spec(seeds=[0])
    data["comparison"] = {"dof": [1], "snn_train_targets": [1], "workers": 1, "agents": []}
    spec_path = write_spec(tmp_path / "c.yaml", data)
    out = tmp_path / "cmp"
    code, _, err = run_cli(capsys, "rl-compare", str(spec_path), "--out", str(out))
    assert code == 0, err
    cell = sorted((out / "cells").glob("*.csv"))[0]
    change_one_digit(cell)
    code, _, err = run_cli(capsys, "rl-compare", str(spec_path), "--out", str(out), "--resume")
    refused(code, err, f"{cell}: changed since dreach wrote it")


def test_a_run_whose_files_vanish_midway_stops_with_one_line(tmp_path, monkeypatch, capsys):
    spec_path = write_spec(tmp_path / "tiny.yaml", tiny_spec())
    out = tmp_path / "out"
    calls = [0]
    orig = journal.checkpoint

    def then_remove_everything(*a, **k):
        orig(*a, **k)
        calls[0] += 1
        if calls[0] == 2:  # every file under --out removed, the folders left
            for p in sorted(out.rglob("*"), reverse=True):
                if p.is_file():
                    p.unlink()

    monkeypatch.setattr(stages, "checkpoint", then_remove_everything)
    code, _, err = run_cli(capsys, "run", str(spec_path), "--out", str(out), "--no-progress")
    refused(code, err, "gone or changed while this run was writing it; the run stops")
    assert not (out / "targets.csv").exists()
    import json

    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"


def test_appending_never_follows_a_symlink(tmp_path):
    from dreach.files.outdir import OutputDir

    out = OutputDir.claim(tmp_path / "o", "run", "0" * 64)
    try:
        out.append(".resume/0.1.targets.csv", b"a,b\n")
        mine = tmp_path / "mine.txt"
        mine.write_bytes(b"mine")
        p = out.root / ".resume/0.1.targets.csv"
        p.unlink()
        p.symlink_to(mine)
        with pytest.raises(OutputError, match=r"reached through a symlink; dreach writes only inside"):
            out.append(".resume/0.1.targets.csv", b"c,d\n")
        assert mine.read_bytes() == b"mine"
    finally:
        out.release()


def test_a_journal_or_checkpoint_holding_a_payload_is_refused_and_nothing_runs(tmp_path, monkeypatch, capsys):
    """The journal input kind of tests/test_no_code_from_inputs.py: a pickle planted in a journal or
    the checkpoint is refused by its digest before anything reads it."""
    import pickle

    from test_no_code_from_inputs import Payload

    spec_path, out = interrupted_run(tmp_path, monkeypatch)
    marker = tmp_path / "ran"
    for victim in (first_journal(out), out / ".resume" / "state.npz"):
        saved = victim.read_bytes()
        victim.write_bytes(pickle.dumps(Payload(marker)))
        code, err = resume(capsys, spec_path, out)
        refused(code, err, f"{victim}: changed since dreach wrote it")
        victim.write_bytes(saved)
    assert not marker.exists()


def test_a_changed_sweep_task_result_is_computed_again_never_read(tmp_path):
    """A sweep's task results are a cache the sweep can compute again: one changed digit in a
    stored row (its key intact) must not reach targets.csv; the task runs again."""
    import json

    from dreach.sweep import run_sweep

    data = tiny_spec(seeds=[5])
    data["sweep"] = {"dof": [1], "train_targets": [1, 2], "workers": 1}
    data["output"] = {**data["output"], "dir": str(tmp_path / "s")}
    spec = dr.load_spec(data)
    run_sweep(spec, tmp_path / "s", show_progress=False)
    first = (tmp_path / "s/targets.csv").read_bytes()
    task = tmp_path / "s/.tasks/dof1_k2_seed5.json"
    stored = json.loads(task.read_text())
    rows = stored["rows"]["test"]
    i = next(i for i, c in enumerate(rows) if c.isdigit())
    stored["rows"]["test"] = rows[:i] + str((int(rows[i]) + 1) % 10) + rows[i + 1:]
    task.write_text(json.dumps(stored))
    run_sweep(spec, tmp_path / "s", show_progress=False, resume=True)
    assert (tmp_path / "s/targets.csv").read_bytes() == first
    assert json.loads(task.read_text())["rows"]["test"] == rows


def test_a_kill_between_the_manifest_and_the_rename_is_completed_on_resume(tmp_path):
    """The manifest records a file's digest just before its temporary is renamed over it: a kill
    in between leaves the digest and the temporary, not the file. Resume renames it into place
    (its bytes are the recorded ones) rather than call the file gone."""
    from dreach.files.outdir import OutputDir

    out = OutputDir.claim(tmp_path / "o", "run", "0" * 64)
    out.path("targets.csv")
    tmp = out.root / ".targets.csv.dreach-abc123.tmp"
    tmp.write_text("target_id\n1\n")
    out.will_replace("targets.csv", tmp)  # the manifest has the digest; the rename never came
    out.release()
    assert not (out.root / "targets.csv").exists()
    again = OutputDir.claim(tmp_path / "o", "run", "0" * 64, resume=True)
    again.release()
    assert (out.root / "targets.csv").read_text() == "target_id\n1\n" and not tmp.exists()
    # a temporary with other bytes is not taken for it: the file is gone, resume refuses
    (out.root / "targets.csv").unlink()
    tmp.write_text("target_id\n2\n")
    with pytest.raises(OutputError, match=r"targets.csv: gone: the manifest lists it with 12 bytes"):
        OutputDir.claim(tmp_path / "o", "run", "0" * 64, resume=True)
