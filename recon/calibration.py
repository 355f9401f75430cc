"""Read and write ``calibration.json`` (DESIGN.md §3, docs/formats.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import write_json

__all__ = ["read_calibration", "write_calibration", "cameras_to_dict", "cameras_from_dict"]

_FIELDS = {"K": (3, 3), "dist": (5,), "R": (3, 3), "t": (3,)}


def cameras_to_dict(cameras: list[Camera], *, units: str = "m") -> dict[str, Any]:
    """The JSON object of ``calibration.json`` for ``cameras`` (full float precision)."""
    return {
        "cameras": [
            {"name": c.name, "width": c.width, "height": c.height, "K": c.K.tolist(),
             "dist": c.dist.tolist(), "R": c.R.tolist(), "t": c.t.tolist()}
            for c in cameras
        ],
        "units": units,
    }


def _field(entry: dict, key: str, where: str) -> np.ndarray:
    if key not in entry:
        raise InputError(f"{where}: missing field '{key}'")
    try:
        arr = np.asarray(entry[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: field '{key}' is not a numeric array: {entry[key]!r}") from None
    want = _FIELDS[key]
    if key == "dist" and arr.shape in ((4,), (5,)):
        return arr
    if arr.shape != want:
        raise InputError(f"{where}: field '{key}' must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: field '{key}' contains NaN or inf")
    return arr


def cameras_from_dict(data: Any, *, source: str = "calibration") -> list[Camera]:
    """Validate a parsed ``calibration.json`` object and build its cameras.

    Raises
    ------
    InputError
        Naming ``source``, the camera (by name or index) and the field.
    """
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list):
        raise InputError(f"{source}: expected an object with a 'cameras' list")
    units = data.get("units", "m")
    if units != "m":
        raise InputError(f"{source}: units must be 'm' (metres), got {units!r}; convert on import")
    if not data["cameras"]:
        raise InputError(f"{source}: 'cameras' is empty")
    cameras, names = [], set()
    for i, entry in enumerate(data["cameras"]):
        if not isinstance(entry, dict):
            raise InputError(f"{source}: camera #{i} is not an object")
        name = entry.get("name")
        where = f"{source}: camera #{i}" + (f" ({name!r})" if isinstance(name, str) else "")
        if not isinstance(name, str) or not name:
            raise InputError(f"{where}: missing or empty field 'name'")
        if name in names:
            raise InputError(f"{where}: duplicate camera name {name!r}")
        names.add(name)
        size = {}
        for key in ("width", "height"):
            v = entry.get(key)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise InputError(f"{where}: field '{key}' must be a positive integer, got {v!r}")
            size[key] = v
        arrays = {key: _field(entry, key, where) for key in _FIELDS}
        try:
            cameras.append(Camera(name=name, **size, **arrays))
        except ValueError as exc:
            raise InputError(f"{source}: {exc}") from None
    return cameras


def read_calibration(path: str | Path) -> list[Camera]:
    """Read the cameras of a ``calibration.json`` file.

    Raises
    ------
    InputError
        The file is missing, not JSON, or a camera field is malformed (message names the file,
        camera and field).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: calibration file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read calibration ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    return cameras_from_dict(data, source=str(path))


def write_calibration(path: str | Path, cameras: list[Camera], *, units: str = "m") -> None:
    """Write ``cameras`` to ``path`` atomically (round trip with ``read_calibration`` is exact)."""
    write_json(path, cameras_to_dict(cameras, units=units))
