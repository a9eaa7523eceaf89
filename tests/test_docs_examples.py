"""The Python examples of docs/api.md run as they stand, in order, in one namespace."""

from __future__ import annotations

import os
import re

import pytest
from tiny import ROOT


def _blocks(path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


@pytest.mark.slow
def test_api_doc_examples_run(capsys):
    blocks = _blocks(ROOT / "docs/api.md")
    assert len(blocks) >= 5
    namespace: dict = {}
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        for k, code in enumerate(blocks):
            try:
                exec(compile(code, f"docs/api.md block {k + 1}", "exec"), namespace)  # noqa: S102
            except Exception as exc:  # name the block that failed
                pytest.fail(f"docs/api.md block {k + 1}: {type(exc).__name__}: {exc}")
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "mean joint distance [deg]" in out and " mm" in out


@pytest.mark.slow
def test_readme_python_example_runs(capsys):
    (code,) = _blocks(ROOT / "README.md")
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(code, "README.md", "exec"), {})  # noqa: S102
    finally:
        os.chdir(cwd)
    delta = capsys.readouterr().out
    assert delta.startswith("[") and len(delta.split()) >= 6
