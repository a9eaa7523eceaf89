"""README.md and docs/ are read by users who never see the project's issues or its machine: they
name no path outside the repository, no issue number, and every relative link lands inside the
repository on a file that exists."""

from __future__ import annotations

import re

import pytest
from tiny import ROOT

DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
# a path of the machine the project is built on, or of files kept beside the repository
OUTSIDE = re.compile(r"(?<![\w.])/work\b|\.\./shared\b|\bshared/\w+\.md")
ISSUE = re.compile(r"(?<![\w(\]/&])#\d+\b|\bissues?\s*#?\d+\b|\bissues show\b", re.I)
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _lines(path):
    return list(enumerate(path.read_text(encoding="utf-8").splitlines(), 1))


def test_the_docs_are_found():
    assert ROOT / "README.md" in DOCS and len(DOCS) >= 10


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_no_path_outside_the_repository_nor_issue_number(path):
    bad = [f"{path.name}:{n}: {m.group(0)!r}" for n, line in _lines(path)
           for pattern in (OUTSIDE, ISSUE) for m in pattern.finditer(line)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_relative_links_land_inside_the_repository(path):
    bad = []
    for n, line in _lines(path):
        for m in LINK.finditer(line):
            target = m.group(1).split("#", 1)[0]
            if not target or re.match(r"[a-z][a-z0-9+.-]*:", target):  # an anchor, a URL
                continue
            where = (path.parent / target).resolve()
            if not where.is_relative_to(ROOT.resolve()) or not where.exists():
                bad.append(f"{path.name}:{n}: {m.group(1)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("text", ["see /work/shared/paper.md", "as in ../shared/design.md",
                                  "fixed in #12", "(issue 7)", "run `issues show 3`"])
def test_the_patterns_catch_what_they_are_for(text):
    assert OUTSIDE.search(text) or ISSUE.search(text)


@pytest.mark.parametrize("text", ["[below](#left-out)", "`--out /tmp/p.csv`", "`../data/ur5.csv`", "`~/.cache`",
                                  "C# 4", "a&#8203;b"])
def test_the_patterns_leave_ordinary_text(text):
    assert not OUTSIDE.search(text) and not ISSUE.search(text)
