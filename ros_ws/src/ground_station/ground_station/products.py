"""Complex image products on disk: NumPy .npy (complex64) with a JSON sidecar of the grid geometry (ROS-free).

``name.npy`` holds the array (``numpy.load`` reads it, any language with an .npy reader too); ``name.json``
beside it states what the array is: shape, dtype, pixel spacing, the map-grid convention (rows north to
south, columns west to east, centred on the map origin), units and, for sub-aperture images, the carrier
to apply before summing. ``read_complex`` checks that the two agree.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.jsonio import write_json
from numpy.typing import NDArray

FORMAT = "haps-sar complex image v1: .npy complex64 + JSON sidecar"


def write_complex(path: str | Path, image: NDArray, geometry: dict[str, Any]) -> tuple[str, str]:
    """Write ``path`` (.npy) and its sidecar (.json); returns both paths."""
    path = Path(path)
    if path.suffix != ".npy":
        raise ValueError(f"complex product path must end in .npy, got {str(path)!r}")
    array = np.ascontiguousarray(image, dtype=np.complex64)
    if array.ndim != 2:
        raise ValueError(f"complex product must be a 2-D image, got shape {array.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, array)
    sidecar = path.with_suffix(".json")
    write_json(sidecar, {"format": FORMAT, "shape": list(array.shape), "dtype": "complex64", **geometry}, indent=2)
    return str(path), str(sidecar)


def read_complex(path: str | Path) -> tuple[NDArray, dict[str, Any]]:
    """The array and its sidecar; ValueError when they disagree on shape or dtype."""
    path = Path(path)
    array = np.load(path)
    geometry = json.loads(path.with_suffix(".json").read_text())
    if list(array.shape) != geometry.get("shape") or str(array.dtype) != geometry.get("dtype"):
        raise ValueError(
            f"{path}: array {array.shape} {array.dtype} disagrees with its sidecar "
            f"{geometry.get('shape')} {geometry.get('dtype')}"
        )
    return array, geometry
