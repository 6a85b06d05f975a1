"""Every test the documentation cites exists: ``tests/test_x.py``, ``test_x.py::test_y`` and a bare
``test_y`` named in README.md, CONTRIBUTING.md or docs/*.md (a doc that cites a test nobody can run is
stale). And no tracked file holds a leftover merge-conflict marker or cites what a reader of the repository
cannot open: the design notes kept outside it, or an absolute path of the machine it was written on."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TESTS = ROOT / "tests"
DOCS = sorted([ROOT / "README.md", ROOT / "CONTRIBUTING.md", *(ROOT / "docs").glob("*.md")])
# a test file with an optional ::function (``name...`` abbreviates: a prefix), or a bare test name (a file
# without .py, or a function)
CITATION = re.compile(r"\b(test_\w+)(\.py)?(?:::(\w+)(\.\.\.)?)?")
# the lines git writes around a conflict (<<<<<<< ours, ||||||| base, =======, >>>>>>> theirs); a lone
# ======= is also a Markdown heading underline, so it counts only in a file with an opening marker too
CONFLICT_OPEN = re.compile(r"^(<{7}|\|{7})( |$)", re.MULTILINE)
CONFLICT_CLOSE = re.compile(r"^>{7}( |$)", re.MULTILINE)
# the design notes (ARCHITECTURE, MODEL_NOTES, SAR_NOTES, ROS_NOTES) live outside the repository; cite
# docs/*.md (docs/model.md's deviation numbers) instead. Absolute paths of the author's machine likewise.
OUTSIDE = re.compile(r"\bARCHITECTURE\.md\b|\b(MODEL|SAR|ROS)_NOTES\b|/work/|/tmp/notes")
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


def _tracked_texts() -> dict[str, str]:
    """Path -> text of every tracked file that reads as UTF-8 text (binaries, figures and bags skipped)."""
    names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    texts = {}
    for name in names.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            texts[name] = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
    return texts


def test_the_tracked_files_are_read():
    texts = _tracked_texts()
    assert "README.md" in texts and "ros_ws/src/haps_model/haps_model/schema.py" in texts
    assert CONFLICT_OPEN.search("a\n<<<<<<< HEAD\nb\n") and CONFLICT_CLOSE.search("=======\n>>>>>>> main\n")
    assert OUTSIDE.search("see SAR_NOTES section 3") and OUTSIDE.search("[MODEL_NOTES.md]")
    assert not OUTSIDE.search("docs/model.md deviation 4")


def test_no_tracked_file_holds_a_merge_conflict_marker():
    marked = [
        name for name, text in _tracked_texts().items() if CONFLICT_OPEN.search(text) or CONFLICT_CLOSE.search(text)
    ]
    assert not marked, f"leftover merge-conflict markers in {marked}"


def test_no_tracked_file_cites_what_is_outside_the_repository():
    this = Path(__file__).resolve().relative_to(ROOT).as_posix()
    cited = [
        f"{name}:{text.count(chr(10), 0, match.start()) + 1}: {match.group(0)}"
        for name, text in _tracked_texts().items()
        if name != this
        for match in OUTSIDE.finditer(text)
    ]
    assert not cited, f"citations of files outside the repository (cite docs/*.md instead): {cited}"
