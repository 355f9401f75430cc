"""NeRF / Blender / instant-ngp / nerfstudio ``transforms.json``.

- Intrinsics from ``fl_x`` [``fl_y``] ``cx cy w h`` or from ``camera_angle_x``
  [``camera_angle_y``] (``fl_x = w / 2 / tan(camera_angle_x / 2)``); each frame may override
  them (nerfstudio). ``w, h`` default to the image's size, ``cx, cy`` to ``w/2, h/2``.
  Distortion ``k1 k2 k3 p1 p2`` (OpenCV model; ``k4`` must be zero).
- Pixels: these tools cast rays through ``pixel index + 0.5`` (Blender renders pixel centres
  there), i.e. the image's corner is (0, 0): ``cx, cy`` are shifted by -0.5 to our integer
  centres.
- ``transform_matrix`` is ``world_from_camera`` with OpenGL camera axes (x right, y up,
  z backward). Ours are x right, y down, z forward: flip the camera's y and z axes, then invert:
  ``R = diag(1, -1, -1) R_gl^T``, ``t = -R C``.

Each frame is one camera of one frame, named by ``file_path`` without a leading ``./`` and the
suffix (``/`` -> ``_``: ``./train/r_0`` -> ``train_r_0``). SRC is the ``transforms.json`` file
or the folder holding it (or, lacking it, ``transforms_train.json``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.fileio import read_json
from mvtrack.recon.importers.base import (
    IMAGE_EXTS,
    CameraRecord,
    MediaSource,
    ParsedSource,
    as_rotation,
    sanitize_name,
)
from mvtrack.recon.importers.media import media_size

__all__ = ["DESCRIPTION", "read_nerf", "OPENGL_TO_OPENCV"]

DESCRIPTION = (
    "NeRF/Blender/instant-ngp transforms.json (camera_angle_x or fl_x/fl_y/cx/cy; "
    "world_from_camera in OpenGL axes, flipped to ours; half-pixel shift)"
)

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
"""Camera axes: OpenGL (x right, y up, z backward) to ours (x right, y down, z forward)."""

_INTRINSIC_KEYS = (
    "camera_angle_x",
    "camera_angle_y",
    "fl_x",
    "fl_y",
    "cx",
    "cy",
    "w",
    "h",
    "k1",
    "k2",
    "k3",
    "k4",
    "p1",
    "p2",
)


def _json_file(src: Path) -> Path:
    if src.is_file():
        return src
    for name in ("transforms.json", "transforms_train.json"):
        if (src / name).is_file():
            return src / name
    raise InputError(f"{src}: no transforms.json or transforms_train.json")


def _number(d: dict, key: str, where: str) -> float | None:
    if key not in d:
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{where}: field '{key}' must be a finite number, got {v!r}")
    return float(v)


def _image_path(root: Path, file_path: str) -> Path | None:
    p = root / file_path
    if p.is_file():
        return p
    for ext in IMAGE_EXTS:
        q = p.with_name(p.name + ext)
        if q.is_file():
            return q
    return None


def _intrinsics(
    fields: dict[str, float | None], size: tuple[int, int] | None, where: str
) -> tuple[np.ndarray, np.ndarray, int, int]:
    w, h = fields["w"], fields["h"]
    if w is None or h is None:
        if size is None:
            raise InputError(f"{where}: no 'w'/'h' and the image was not found")
        w = w if w is not None else size[0]
        h = h if h is not None else size[1]
    if w != int(w) or h != int(h) or w <= 0 or h <= 0:
        raise InputError(f"{where}: fields 'w', 'h' must be positive integers, got {w}, {h}")
    fx, fy = fields["fl_x"], fields["fl_y"]
    if fx is None:
        ax = fields["camera_angle_x"]
        if ax is None:
            raise InputError(f"{where}: no focal length ('fl_x' or 'camera_angle_x')")
        if not 0 < ax < math.pi:
            raise InputError(f"{where}: field 'camera_angle_x' must be in (0, pi), got {ax}")
        fx = 0.5 * w / math.tan(0.5 * ax)
    if fy is None:
        ay = fields["camera_angle_y"]
        fy = 0.5 * h / math.tan(0.5 * ay) if ay is not None else fx
    cx = fields["cx"] if fields["cx"] is not None else 0.5 * w
    cy = fields["cy"] if fields["cy"] is not None else 0.5 * h
    if fields["k4"]:
        raise InputError(f"{where}: field 'k4' (fisheye/4-term radial) is not supported")
    dist = np.array([fields[k] or 0.0 for k in ("k1", "k2", "p1", "p2", "k3")])
    K = np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])
    return K, dist, int(w), int(h)


def _pose(frame: dict[str, Any], where: str) -> tuple[np.ndarray, np.ndarray]:
    if "transform_matrix" not in frame:
        raise InputError(f"{where}: missing field 'transform_matrix'")
    try:
        m = np.asarray(frame["transform_matrix"], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{where}: field 'transform_matrix' is not a numeric matrix") from None
    if m.shape not in ((4, 4), (3, 4)) or not np.all(np.isfinite(m)):
        raise InputError(
            f"{where}: field 'transform_matrix' must be a finite 4x4, got shape {m.shape}"
        )
    rot_gl = as_rotation(m[:3, :3], f"{where}: field 'transform_matrix' (rotation part)")
    R = OPENGL_TO_OPENCV @ rot_gl.T
    return R, -R @ m[:3, 3]


def read_nerf(src: str | Path) -> ParsedSource:
    """Read a ``transforms.json`` (SRC = the file or its folder).

    Raises
    ------
    InputError
        Naming the file, frame and field.
    """
    path = _json_file(Path(src))
    root = path.parent
    data = read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list) or not data["frames"]:
        raise InputError(f"{path}: expected an object with a non-empty 'frames' list")
    top = {k: _number(data, k, str(path)) for k in _INTRINSIC_KEYS}
    records = []
    for i, frame in enumerate(data["frames"]):
        where = f"{path}: frames[{i}]"
        if not isinstance(frame, dict):
            raise InputError(f"{where}: not an object")
        fp = frame.get("file_path")
        if not isinstance(fp, str) or not fp:
            raise InputError(f"{where}: missing field 'file_path'")
        img = _image_path(root, fp)
        fields = {k: (_number(frame, k, where) if k in frame else top[k]) for k in _INTRINSIC_KEYS}
        size = media_size(MediaSource("images", (img,))) if img is not None else None
        K, dist, w, h = _intrinsics(fields, size, where)
        R, t = _pose(frame, where)
        stem = fp[2:] if fp.startswith("./") else fp
        stem = str(Path(stem).with_suffix("")) if Path(stem).suffix.lower() in IMAGE_EXTS else stem
        records.append(
            CameraRecord(
                name=sanitize_name(stem),
                K=K,
                dist=dist,
                R=R,
                t=t,
                source=where,
                width=w,
                height=h,
                media=MediaSource("images", (img,)) if img is not None else None,
                aliases=tuple(dict.fromkeys((fp, stem, Path(stem).name))),
            )
        )
    notes = [
        "transform_matrix is world_from_camera in OpenGL camera axes; y and z flipped, inverted",
        "cx, cy shifted by -0.5 (rays through pixel index + 0.5); default cx, cy = w/2, h/2",
        "one camera per frame, named by file_path without './' and suffix ('/' -> '_')",
        "scale is the file's: metres unless --units says otherwise",
    ]
    return ParsedSource(
        format="nerf", root=root, cameras=records, units=None, default_units="m", notes=notes
    )
