"""gen-dataset / bench-ik / check-dataset: bad input gives one line on stderr, exit 2, no file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from dreach.arms.ik.datafile import sidecar_path
from dreach.arms.ik.dataset import generate_dataset
from dreach.cli import main
from dreach.files.io import sha256_file
from dreach.spec import DatasetSpec


def _run(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """Run ``dreach ARGS`` in-process through the real entry point (exit code, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["dreach", *args])
    with pytest.raises(SystemExit) as stop:
        main()
    out = capsys.readouterr()
    code = stop.value.code
    return (0 if code is None else int(code)), out.out, out.err


def _assert_one_line_error(code: int, err: str, *words: str) -> None:
    assert code == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--robot", "ur11"], ["unknown robot", "ur5, ur3, ur10, panda", "chain"]),
        (["--robot", "chain", "--dof", "5000"], ["dof 5000", "1-4096"]),
        (["--robot", "chain", "--dof", "0"], ["dof 0", "1-4096"]),
        (["--robot", "chain"], ["--dof", "required", "1-4096"]),
        (["--robot", "ur5", "--dof", "7"], ["dof 7", "1-6"]),
        (["--n", "0"], ["--n", "positive"]),
        (["--n", "-3"], ["--n", "positive"]),
    ],
)
def test_gen_dataset_bad_arguments(monkeypatch, capsys, tmp_path, args, words) -> None:
    """Unknown robot, DoF out of range, n <= 0: one-line error, exit 2, nothing written."""
    out = tmp_path / "x.csv"
    code, _, err = _run(monkeypatch, capsys, "gen-dataset", *args, "--out", str(out))
    _assert_one_line_error(code, err, *words)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("where", ["under_a_file", "a_directory"])
def test_gen_dataset_unwritable_output(monkeypatch, capsys, tmp_path, where) -> None:
    """An output whose parent is a regular file, or that is a directory, is refused up front."""
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker / "x.csv" if where == "under_a_file" else tmp_path
    code, _, err = _run(monkeypatch, capsys, "gen-dataset", "--n", "2", "--out", str(out))
    _assert_one_line_error(code, err, str(blocker) if where == "under_a_file" else str(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


def test_bench_ik_bad_arguments(monkeypatch, capsys) -> None:
    """bench-ik refuses n <= 0 and other robots."""
    code, _, err = _run(monkeypatch, capsys, "bench-ik", "--n", "0")
    _assert_one_line_error(code, err, "--n")
    code, _, err = _run(monkeypatch, capsys, "bench-ik", "--robot", "chain")
    _assert_one_line_error(code, err, "unknown robot")


def test_gen_dataset_and_check_ok(monkeypatch, capsys, tmp_path) -> None:
    """The good path prints exactly one summary line (no pybullet chatter) and checks clean."""
    out = tmp_path / "ok.csv"
    code, stdout, err = _run(monkeypatch, capsys, "gen-dataset", "--n", "3", "--seed", "5",
                             "--out", str(out))  # fmt: skip
    assert code == 0, err
    assert stdout.count("\n") == 1 and "kept 3 of" in stdout
    code, stdout, err = _run(monkeypatch, capsys, "check-dataset", str(out))
    assert code == 0 and "3 rows OK" in stdout, err


@pytest.fixture(scope="module")
def good_set(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "good.csv"
    generate_dataset("ur5", None, 6, 21, out, DatasetSpec())
    return out


def _write(src: Path, dst: Path, text: str, resign: bool = True) -> Path:
    dst.write_text(text)
    meta = json.loads(sidecar_path(src).read_text())
    if resign:
        meta["sha256"] = sha256_file(dst)
    sidecar_path(dst).write_text(json.dumps(meta))
    return dst


def _nan_row(text: str) -> str:
    lines = text.split("\n")
    fields = lines[2].split(",")
    fields[3] = "nan"
    lines[2] = ",".join(fields)
    return "\n".join(lines)


DAMAGE = {
    "missing column": (lambda t: t.replace("quat_w,", "quat_v,", 1), True, "missing column"),
    "nan": (_nan_row, True, "NaN"),
    "wrong joint count": (lambda t: t.replace(",q6_deg", ",q6_deg,q7_deg", 1), True, "7 joint"),
    "truncated": (lambda t: t[:-25], True, "truncated"),
    "checksum": (lambda t: t[:-2] + ("5" if t[-2] != "5" else "6") + "\n", False, "sha256"),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_check_dataset_damaged(monkeypatch, capsys, tmp_path, good_set, case) -> None:
    """A damaged dataset: one-line error naming the file and the problem, exit 2."""
    edit, resign, words = DAMAGE[case]
    bad = _write(good_set, tmp_path / "bad.csv", edit(good_set.read_text()), resign)
    code, stdout, err = _run(monkeypatch, capsys, "check-dataset", str(bad))
    _assert_one_line_error(code, err, str(bad), words)
    assert stdout == ""
