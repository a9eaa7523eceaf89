"""Usage errors, empty paths, a display that cannot open and warnings: one line each on stderr."""

from __future__ import annotations

import json
import warnings

import pytest
from tiny import refused, tiny_spec, write_spec


@pytest.mark.parametrize("args,option", [
    (("train",), "spec"),
    (("train", "x.yaml", "--bogus"), "--bogus"),
    (("gen-dataset", "--n", "abc"), "--n"),
    (("bench-ik", "--clock"), "--clock"),
    (("render",), "run_dir"),
])
def test_a_usage_error_is_one_line_naming_the_option(capsys, args, option):
    line = refused(capsys, *args, match=option)
    assert line.startswith("error: dreach") and "--help" in line and "│" not in line


@pytest.mark.parametrize("flag", [["--out", ""], ["--out="], ["--out", " "]])
def test_an_empty_out_is_refused_and_nothing_is_written_here(tmp_path, capsys, monkeypatch, flag):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    refused(capsys, "train", str(spec), *flag, "--no-progress", match="--out: an empty path")
    assert not list(work.iterdir())


def test_resume_of_a_dir_that_does_not_exist_does_not_create_it(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    refused(capsys, "train", str(spec), "--out", str(tmp_path / "nope"), "--no-progress",
            "--resume", match="nothing to resume")
    assert not (tmp_path / "nope").exists()


def test_a_gui_without_a_reachable_display_is_one_line_and_the_run_failed(tmp_path, capsys,
                                                                        monkeypatch):
    monkeypatch.setenv("DISPLAY", ":97")  # no X server answers there
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    refused(capsys, "run", str(spec), "--gui", "--out", str(tmp_path / "o"), "--no-progress",
            match="cannot open display ':97'")
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["status"] == "failed"


def test_a_warning_is_one_line_without_source(capsys):
    from dreach.cli import _warning_line

    with warnings.catch_warnings():
        warnings.showwarning = _warning_line
        warnings.warn("overflow encountered\nin multiply", RuntimeWarning, stacklevel=1)
    err = capsys.readouterr().err
    assert err == "warning: RuntimeWarning: overflow encountered in multiply\n"


def test_an_error_never_echoes_megabytes(capsys):
    line = refused(capsys, "bench-ik", "--robot", "x" * 1_000_000, match="--robot")
    assert len(line) < 1100 and "characters cut" in line
