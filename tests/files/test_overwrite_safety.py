"""A directory is dreach's only when its manifest proves it, and ``--overwrite`` never removes a
byte dreach did not write (user files, foreign manifests, symlinks, edited outputs)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tiny import cli_lines, refused, tiny_spec, write_spec

from dreach.exceptions import OutputError
from dreach.files.io import write_text_atomic
from dreach.files.outdir import MANIFEST, MANIFEST_FORMAT, OutputDir


def foreign_dir(path: Path) -> Path:
    """A dir another program made: a user's notes and a manifest (no dreach tag) listing them."""
    path.mkdir(parents=True)
    (path / "notes.txt").write_text("my notes")
    (path / MANIFEST).write_text(json.dumps({"command": "run", "files": ["notes.txt"]}))
    return path


# ------------------------------------------------------------------------ the filed cases
@pytest.mark.parametrize("command", ["train", "run", "evaluate"])
def test_a_foreign_manifest_is_refused_and_its_files_kept(tmp_path, capsys, command):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = foreign_dir(tmp_path / "o")
    extra = ["--weights", str(tmp_path / "w.npz")] if command == "evaluate" else []
    if extra:  # evaluate needs a checkpoint first
        assert cli_lines(capsys, "train", str(spec), "--out", str(tmp_path / "t"), "--no-progress")[0] == 0
        extra = ["--weights", str(tmp_path / "t" / "weights.npz")]
    for flags in ([], ["--overwrite"], ["--resume"]):
        line = refused(capsys, command, str(spec), *extra, "--out", str(out), "--no-progress", *flags,
                       match="not a dreach manifest")
        assert "another program's" in line and "None" not in line
    assert (out / "notes.txt").read_text() == "my notes"
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST, "notes.txt"]


def test_bench_realtime_overwrite_refuses_a_foreign_manifest(tmp_path, capsys):
    out = foreign_dir(tmp_path / "o")
    refused(capsys, "bench-realtime", "--dof", "1", "--backend", "numba", "--threads", "1",
            "--cycles", "1", "--warmup", "0", "--no-floor", "--out", str(out), "--overwrite",
            match="not a dreach manifest")
    assert (out / "notes.txt").read_text() == "my notes"


def test_overwrite_refuses_an_edited_output_and_removes_nothing(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = tmp_path / "o"
    args = ("train", str(spec), "--out", str(out), "--no-progress")
    assert cli_lines(capsys, *args)[0] == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["format"] == MANIFEST_FORMAT and len(manifest["run_id"]) == 32
    listed = [n for n in manifest["files"] if n != MANIFEST]
    assert listed and all(n in manifest["digests"] for n in listed)  # size and sha256 of each
    with open(out / "targets.csv", "a") as fh:
        fh.write("# my remark\n")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    line = refused(capsys, *args, "--overwrite", match="targets.csv")
    assert "nothing removed" in line
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    (out / "targets.csv").write_bytes(before["targets.csv"][: -len("# my remark\n")])  # undone
    assert cli_lines(capsys, *args, "--overwrite")[0] == 0


def test_overwrite_refuses_a_listed_output_replaced_by_a_symlink(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = tmp_path / "o"
    args = ("train", str(spec), "--out", str(out), "--no-progress")
    assert cli_lines(capsys, *args)[0] == 0
    mine = tmp_path / "mine.csv"
    mine.write_bytes((out / "targets.csv").read_bytes())  # the same bytes, but the user's file
    (out / "targets.csv").unlink()
    (out / "targets.csv").symlink_to(mine)
    refused(capsys, *args, "--overwrite", match="targets.csv")
    assert (out / "targets.csv").is_symlink() and mine.read_bytes()


def test_an_older_dreach_manifest_is_refused_with_how_to_proceed(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = tmp_path / "o"
    out.mkdir()
    (out / "targets.csv").write_text("id\n1\n")
    (out / MANIFEST).write_text(json.dumps({"format": MANIFEST_FORMAT, "command": "train",
                                            "spec_sha256": "0" * 64, "status": "complete",
                                            "files": ["targets.csv", MANIFEST]}))
    line = refused(capsys, "train", str(spec), "--out", str(out), "--no-progress", "--overwrite",
                   match="older dreach")
    assert "remove the directory" in line and (out / "targets.csv").read_text() == "id\n1\n"


def test_a_user_file_with_an_output_name_in_a_dreach_dir_is_not_replaced(tmp_path):
    owned = OutputDir.claim(tmp_path / "o", "run", "sha")
    (tmp_path / "o" / "extra.csv").write_text("mine")
    with pytest.raises(OutputError, match="not written by dreach"):
        owned.path("extra.csv")
    owned.release()
    assert (tmp_path / "o" / "extra.csv").read_text() == "mine"


def test_rerun_with_overwrite_keeps_working(tmp_path, capsys):
    """What ``make run`` does: a fresh dir, then the same command again with --overwrite."""
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    args = ("run", str(spec), "--out", str(tmp_path / "o"), "--no-progress", "--overwrite")
    assert cli_lines(capsys, *args)[0] == 0
    (tmp_path / "o" / "notes.txt").write_text("mine")
    code, _, err = cli_lines(capsys, *args)
    assert code == 0, err
    assert (tmp_path / "o" / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------- the property: no byte lost
NAMES = st.sampled_from(["targets.csv", "steps.csv", "weights.npz", "sub/a.json", "sub/b.json",
                         "plot.png", "notes.txt"])
ACTIONS = st.lists(st.tuples(st.sampled_from(["user", "edit", "symlink", "delete", "foreign",
                                              "append", "manifest_list"]), NAMES,
                             st.binary(max_size=20)), max_size=6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(written=st.lists(NAMES, unique=True, max_size=5), actions=ACTIONS)
def test_overwrite_never_removes_a_byte_dreach_did_not_write(tmp_path_factory, written, actions):
    base = tmp_path_factory.mktemp("prop")
    root = base / "o"
    outside = base / "outside.txt"
    outside.write_bytes(b"outside")
    owned = OutputDir.claim(root, "run", "sha")
    for name in written:
        write_text_atomic(owned.path(name), f"dreach wrote {name}")
    owned.update(status="complete")
    owned.release()
    dreach_bytes = {name: f"dreach wrote {name}".encode() for name in written}
    for kind, name, data in actions:
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if kind == "user" and not p.exists() and not p.is_symlink():
            p.write_bytes(b"user:" + data)
        elif kind == "edit" and p.is_file() and not p.is_symlink():
            p.write_bytes(p.read_bytes() + b"edit:" + data)
        elif kind == "append" and p.is_file() and not p.is_symlink():
            with open(p, "ab") as fh:
                fh.write(b"+" + data)
        elif kind == "symlink":
            if p.exists() or p.is_symlink():
                p.unlink()
            p.symlink_to(outside)
        elif kind == "delete" and (p.is_file() or p.is_symlink()):
            p.unlink()
        elif kind == "foreign":
            (root / MANIFEST).write_text(json.dumps({"command": "run", "files": [name]}))
        elif kind == "manifest_list":  # a hand edit listing the user's file in dreach's manifest
            man = json.loads((root / MANIFEST).read_text())
            man["files"] = sorted({*man.get("files", []), name})
            (root / MANIFEST).write_text(json.dumps(man))
    # every file that is not byte-for-byte what dreach wrote there: the user's, must survive
    theirs = {}
    for p in [*root.rglob("*"), outside]:
        if p.is_symlink() or (p.is_file() and p.name != MANIFEST):
            rel = str(p.relative_to(root)) if p != outside else None
            if p.is_symlink() or rel not in dreach_bytes or p.read_bytes() != dreach_bytes[rel]:
                theirs[p] = (os.readlink(p) if p.is_symlink() else p.read_bytes())
    try:
        OutputDir.claim(root, "run", "sha2", overwrite=True).release()
        ok = True
    except OutputError as exc:
        assert len(str(exc).splitlines()) == 1
        ok = False
    for p, content in theirs.items():
        assert p.is_symlink() or p.is_file(), f"{p} removed"
        assert (os.readlink(p) if p.is_symlink() else p.read_bytes()) == content, f"{p} changed"
    if ok:  # and what was dreach's is gone (the overwrite did its job)
        for name, content in dreach_bytes.items():
            p = root / name
            assert not (p.is_file() and not p.is_symlink() and p.read_bytes() == content), name


def test_a_run_never_replaces_its_own_output_once_the_user_edited_it(tmp_path):
    owned = OutputDir.claim(tmp_path / "o", "run", "sha")
    target = owned.path("targets.csv")
    write_text_atomic(target, "first\n")
    write_text_atomic(target, "second\n")  # dreach replacing its own file: fine
    os.utime(target, ns=(1, 1))  # touched, same bytes: still dreach's (hashed, not trusted)
    write_text_atomic(target, "third\n")
    target.write_text("the user's edit\n")
    with pytest.raises(OutputError, match="changed since dreach wrote it"):
        write_text_atomic(target, "fourth\n")
    owned.release()
    assert target.read_text() == "the user's edit\n"
    assert not [p for p in target.parent.iterdir() if p.name.endswith(".tmp")]


def test_appended_files_stay_provably_dreachs(tmp_path):
    owned = OutputDir.claim(tmp_path / "o", "run", "sha")
    journal = owned.path("j.csv")
    for chunk in (b"a,b\n", b"1,2\n", b"3,4\n"):
        owned.will_append("j.csv", chunk)
        with open(journal, "ab") as fh:
            fh.write(chunk)
    owned.will_append("j.csv", b"5,6\n")  # killed before this append reached the file
    owned.release()
    OutputDir.claim(tmp_path / "o", "run", "sha2", overwrite=True).release()
    assert not journal.exists()
