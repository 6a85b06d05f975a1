"""The project's one JSON encoder (ROS-free): numpy values, tuples and paths as plain JSON, and NaN or
+-inf as null, so every file written is strict JSON (``json.dumps`` would write NaN, which is not)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np


def to_jsonable(value: Any) -> Any:
    """``value`` with mappings (keys as str), lists, tuples, numpy scalars and arrays, and paths made plain
    JSON types; non-finite floats become None. Anything else is returned as it is."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, PurePath):
        return str(value)
    return value


def dumps(obj: Any, indent: int | None = 1) -> str:
    """Strict JSON text of ``obj`` (see ``to_jsonable``); TypeError for a value JSON cannot hold."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike[str], obj: Any, indent: int | None = 1) -> None:
    """Write ``obj`` to ``path`` as strict JSON (nothing is written if it cannot be encoded)."""
    text = dumps(obj, indent) + "\n"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def _no_constant(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


def read_json(path: str | os.PathLike[str]) -> Any:
    """Load a JSON file, refusing NaN, Infinity and -Infinity (ValueError)."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh, parse_constant=_no_constant)
