"""Every test the documentation cites exists: ``tests/test_x.py``, ``test_x.py::test_y`` and a bare
``test_y`` named in README.md, CONTRIBUTING.md or docs/*.md (a doc that cites a test nobody can run is
stale)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TESTS = ROOT / "tests"
DOCS = sorted([ROOT / "README.md", ROOT / "CONTRIBUTING.md", *(ROOT / "docs").glob("*.md")])
# a test file with an optional ::function (``name...`` abbreviates: a prefix), or a bare test name (a file
# without .py, or a function)
CITATION = re.compile(r"\b(test_\w+)(\.py)?(?:::(\w+)(\.\.\.)?)?")
DEFINITION = re.compile(r"^\s*(?:async\s+)?(?:def|class)\s+(test_\w+|Test\w+)", re.MULTILINE)


def _defined() -> dict[str, set[str]]:
    """Test file name -> names of the tests (functions and classes) it defines."""
    return {path.name: set(DEFINITION.findall(path.read_text())) for path in TESTS.glob("test_*.py")}


def _citations() -> list[tuple[str, str, str | None, str | None, bool]]:
    """(doc, name, '.py' or None, function or None, function is a prefix) of every citation."""
    found = []
    for doc in DOCS:
        for match in CITATION.finditer(doc.read_text()):
            found.append((doc.name, match.group(1), match.group(2), match.group(3), match.group(4) is not None))
    return found


def test_docs_cite_tests():
    """The scan sees the citations it is meant to check (a broken pattern would pass everything)."""
    cited = {(name, py, function) for _, name, py, function, _ in _citations()}
    assert ("test_mcap_ros", ".py", "test_sigkill_keeps_every_complete_chunk") in cited
    assert len(cited) > 20


@pytest.mark.parametrize("doc", [d.name for d in DOCS])
def test_every_cited_test_exists(doc):
    defined = _defined()
    every_test = set().union(*defined.values())
    missing = []
    for where, name, py, function, prefix in _citations():
        if where != doc:
            continue
        file_name = f"{name}.py"
        if py or function:  # a file, maybe with a test in it
            if file_name not in defined:
                missing.append(f"{file_name} (no such test file)")
            elif function and not any(
                test == function or (prefix and test.startswith(function)) for test in defined[file_name]
            ):
                missing.append(f"{file_name}::{function}{'...' if prefix else ''}")
        elif file_name not in defined and name not in every_test:
            missing.append(f"{name} (neither a test file nor a test)")
    assert not missing, f"{doc} cites tests that do not exist: {sorted(set(missing))}"
