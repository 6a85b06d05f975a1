"""haps_model.jsonio, the one JSON encoder: NaN and +-inf become null, numpy values and paths plain JSON,
and what it writes loads with a parser that refuses NaN and Infinity."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
from haps_model.jsonio import dumps, read_json, to_jsonable, write_json


def strict_load(path: Path):
    """json.loads with NaN, Infinity and -Infinity refused."""

    def refuse(name: str):
        raise ValueError(f"non-finite constant {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


ROOT = Path(__file__).resolve().parent.parent
WRITERS = {"dump", "JSONEncoder"}  # json.dumps stays allowed for log lines and printed digests


def json_writers(source: str) -> list[int]:
    """Lines of every json.dump / json.JSONEncoder use (attribute or imported name) in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        attribute = isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "json"
        if attribute and node.attr in WRITERS:
            found.append(node.lineno)
        elif isinstance(node, ast.ImportFrom) and node.module == "json":
            found += [node.lineno for a in node.names if a.name in WRITERS]
    return found


NON_FINITE = [math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("inf"), np.float64("-inf")]


@pytest.mark.parametrize("value", NON_FINITE, ids=repr)
def test_non_finite_floats_become_null(value):
    assert to_jsonable(value) is None
    assert to_jsonable({"x": [value, (value,)], "a": np.array([1.0, value])}) == {
        "x": [None, [None]],
        "a": [1.0, None],
    }


def test_numpy_values_tuples_and_paths_become_plain_json():
    doc = to_jsonable(
        {
            1: np.int64(3),
            "f": np.float32(0.5),
            "b": np.bool_(True),
            "t": (1, 2),
            "p": Path("/tmp/x.png"),
            "m": np.arange(4).reshape(2, 2),
            "s": "text",
            "n": None,
        }
    )
    assert doc == {
        "1": 3,
        "f": 0.5,
        "b": True,
        "t": [1, 2],
        "p": "/tmp/x.png",
        "m": [[0, 1], [2, 3]],
        "s": "text",
        "n": None,
    }
    assert type(doc["1"]) is int and type(doc["f"]) is float and type(doc["b"]) is bool


def test_write_json_writes_null_for_nan_and_inf(tmp_path):
    path = tmp_path / "out.json"
    write_json(path, {"width_m": math.nan, "margin": np.float64(np.inf), "row": np.array([-np.inf, 2.0])})
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
    assert strict_load(path) == read_json(path) == {"width_m": None, "margin": None, "row": [None, 2.0]}


def test_unknown_values_are_refused_and_no_file_is_written(tmp_path):
    with pytest.raises(TypeError):
        write_json(tmp_path / "bad.json", {"x": object()})
    assert not (tmp_path / "bad.json").exists()
    with pytest.raises(TypeError):
        dumps({1, 2})


def test_read_json_refuses_nan_and_infinity(tmp_path):
    for text in ('{"x": NaN}', "[Infinity]", "[-Infinity]"):
        (tmp_path / "f.json").write_text(text)
        with pytest.raises(ValueError):
            read_json(tmp_path / "f.json")


def test_quality_json_with_an_unmeasurable_width_is_strict_and_summarised(tmp_path):
    """The station's writer (NaN width -> null) and the summary that reads the file back (multiprocess runs)."""
    from haps_bringup.report import image_summary

    target = {
        "index": 0,
        "true_east_m": 0.0,
        "true_north_m": 0.0,
        "error_range_cells": 0.0,
        "error_cross_cells": 0.0,
        "width_range_m": math.nan,
        "width_cross_m": 0.5,
        "pslr_range_db": -13.0,
        "pslr_cross_db": -13.0,
        "islr_range_db": -10.0,
        "islr_cross_db": -10.0,
        "checks": {"width_range": False},
    }
    quality = {"imaging": {"subapertures_formed": 1, "subapertures": [{"targets": [target]}]}}
    write_json(tmp_path / "quality.json", quality, indent=2)
    written = strict_load(tmp_path / "quality.json")
    assert written["imaging"]["subapertures"][0]["targets"][0]["width_range_m"] is None
    summary = image_summary(written)["targets"][0]
    assert math.isnan(summary["width_range_m_mean"]) and summary["width_cross_m_mean"] == 0.5
    write_json(tmp_path / "summary.json", {"image": image_summary(written)})
    assert strict_load(tmp_path / "summary.json")["image"]["targets"][0]["width_range_m_mean"] is None


def test_jsonio_is_the_one_json_writer():
    """No package, benchmark or script writes JSON files past jsonio (json.dump) or defines an encoder of its
    own: a second encoder would let NaN through again or stumble on numpy values."""
    probe = "import json\nfrom json import JSONEncoder\njson.dump({}, open('x', 'w'))\nprint(json.dumps({}))\n"
    assert json_writers(probe) == [2, 3]
    sources = [*ROOT.glob("ros_ws/src/*/*/*.py"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("scripts/*.py")]
    assert len(sources) > 50
    offenders = [
        f"{path.relative_to(ROOT)}:{line}"
        for path in sorted(sources)
        if path.name != "jsonio.py"
        for line in json_writers(path.read_text())
    ]
    assert not offenders, f"JSON written past haps_model.jsonio.write_json: {offenders}"
