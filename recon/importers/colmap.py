"""COLMAP text model: ``cameras.txt`` + ``images.txt``.

- ``images.txt``: per image a line ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (the
  quaternion and translation are ``cam_from_world``, Hamilton convention, w first) followed by
  its 2D-points line (possibly empty), which is ignored.
- ``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` for the models SIMPLE_PINHOLE
  (f cx cy), PINHOLE (fx fy cx cy), SIMPLE_RADIAL (f cx cy k), RADIAL (f cx cy k1 k2), OPENCV
  (fx fy cx cy k1 k2 p1 p2) and FULL_OPENCV with k4 = k5 = k6 = 0. COLMAP's distortion on
  normalised coordinates equals OpenCV's.
- Pixels: COLMAP puts the top-left *corner* of the image at (0, 0), so pixel centres sit at
  +0.5; we put centres at integers, hence ``cx, cy`` are shifted by -0.5.

Each image is one camera of one frame, named by its path without suffix (``/`` -> ``_``:
``cam1/000.jpg`` -> ``cam1_000``). Images are looked for in ``images/`` beside the model
folder (``SRC/images``) and then in SRC. Binary models: convert first with
``colmap model_converter --input_path sparse/0 --output_path sparse/0 --output_type TXT``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.importers.base import (
    CameraRecord,
    MediaSource,
    ParsedSource,
    parse_floats,
    sanitize_name,
)

__all__ = ["DESCRIPTION", "read_colmap", "quaternion_to_rotation"]

DESCRIPTION = (
    "COLMAP text model (cameras.txt + images.txt; PINHOLE/SIMPLE_RADIAL/RADIAL/OPENCV; "
    "half-pixel shift to integer pixel centres)"
)

_N_PARAMS = {
    "SIMPLE_PINHOLE": 3,
    "PINHOLE": 4,
    "SIMPLE_RADIAL": 4,
    "RADIAL": 5,
    "OPENCV": 8,
    "FULL_OPENCV": 12,
}


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _intrinsics(model: str, p: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """K (integer pixel centres) and OpenCV dist of one COLMAP camera."""
    dist = np.zeros(5)
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        dist[: len(p) - 3] = p[3:]  # k (SIMPLE_RADIAL) or k1 k2 (RADIAL)
    else:
        fx, fy, cx, cy = p[:4]
        if model == "OPENCV":
            dist[:4] = p[4:8]
        elif model == "FULL_OPENCV":
            if np.any(p[9:12]):
                raise InputError(f"{where}: FULL_OPENCV with non-zero k4, k5, k6 is not supported")
            dist[:4] = p[4:8]
            dist[4] = p[8]
    K = np.array([[fx, 0.0, cx - 0.5], [0.0, fy, cy - 0.5], [0.0, 0.0, 1.0]])
    return K, dist


def _model_dir(src: Path) -> Path:
    for d in (src, src / "sparse" / "0", src / "sparse", src / "0"):
        if (d / "cameras.txt").is_file() and (d / "images.txt").is_file():
            return d
    if (src / "cameras.bin").is_file() or (src / "sparse" / "0" / "cameras.bin").is_file():
        raise InputError(
            f"{src}: only a binary COLMAP model (cameras.bin); convert it with "
            "'colmap model_converter --output_type TXT'"
        )
    raise InputError(f"{src}: no cameras.txt + images.txt (looked in ., sparse/0, sparse)")


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    return [(i, ln) for i, ln in enumerate(text.splitlines(), 1) if not ln.lstrip().startswith("#")]


def _read_cameras(path: Path) -> dict[int, tuple[np.ndarray, np.ndarray, int, int, str]]:
    cams = {}
    for lineno, line in _data_lines(path):
        tokens = line.split()
        if not tokens:
            continue
        where = f"{path}: line {lineno}"
        if len(tokens) < 4 or not tokens[0].isdigit():
            raise InputError(f"{where}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...'")
        cid, model = int(tokens[0]), tokens[1]
        if model not in _N_PARAMS:
            raise InputError(
                f"{where}: camera model {model!r} not supported (supported: {', '.join(_N_PARAMS)})"
            )
        if (
            not (tokens[2].isdigit() and tokens[3].isdigit())
            or int(tokens[2]) <= 0
            or int(tokens[3]) <= 0
        ):
            raise InputError(f"{where}: WIDTH and HEIGHT must be positive integers")
        params = parse_floats(tokens[4:], f"{where}: PARAMS")
        if params.size != _N_PARAMS[model]:
            raise InputError(
                f"{where}: model {model} takes {_N_PARAMS[model]} PARAMS, got {params.size}"
            )
        K, dist = _intrinsics(model, params, where)
        cams[cid] = (K, dist, int(tokens[2]), int(tokens[3]), where)
    if not cams:
        raise InputError(f"{path}: no camera")
    return cams


def read_colmap(src: str | Path) -> ParsedSource:
    """Read a COLMAP text model (SRC = the project folder or the model folder).

    Raises
    ------
    InputError
        Naming the file and line: unknown camera id or model, wrong parameter count,
        non-numbers, zero quaternion.
    """
    src = Path(src)
    if not src.is_dir():
        raise InputError(f"{src}: not a folder")
    model = _model_dir(src)
    cams = _read_cameras(model / "cameras.txt")
    image_dirs = [
        d
        for d in (src / "images", model.parent / "images", model.parent.parent / "images", src)
        if d.is_dir()
    ]
    images_path = model / "images.txt"
    lines = _data_lines(images_path)
    records = []
    i = 0
    while i < len(lines):
        lineno, line = lines[i]
        tokens = line.split()
        if not tokens:
            i += 1
            continue
        where = f"{images_path}: line {lineno}"
        if len(tokens) < 10:
            raise InputError(f"{where}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'")
        vals = parse_floats(tokens[1:8], where)
        if not tokens[8].isdigit() or int(tokens[8]) not in cams:
            raise InputError(f"{where}: CAMERA_ID {tokens[8]!r} is not in cameras.txt")
        q = vals[:4]
        if np.linalg.norm(q) < 1e-12:
            raise InputError(f"{where}: quaternion QW QX QY QZ is zero")
        K, dist, width, height, cam_where = cams[int(tokens[8])]
        image = " ".join(tokens[9:])
        img = next((d / image for d in image_dirs if (d / image).is_file()), None)
        stem = str(Path(image).with_suffix(""))
        records.append(
            CameraRecord(
                name=sanitize_name(stem),
                K=K.copy(),
                dist=dist.copy(),
                R=quaternion_to_rotation(q),
                t=vals[4:7],
                source=f"{where} (intrinsics {cam_where.split(': ')[-1]} of cameras.txt)",
                width=width,
                height=height,
                media=MediaSource("images", (img,)) if img is not None else None,
                aliases=tuple(dict.fromkeys((image, stem, Path(image).stem))),
            )
        )
        i += 2  # the 2D-points line follows each image line (possibly empty)
    if not records:
        raise InputError(f"{images_path}: no image")
    notes = [
        "COLMAP quaternion (qw qx qy qz) and t are cam_from_world",
        "cx, cy shifted by -0.5: COLMAP pixel centres at +0.5, ours at integers",
        "one camera per image, named by the image path without suffix ('/' -> '_')",
        "SfM scale is arbitrary: metres unless --units says otherwise",
    ]
    return ParsedSource(
        format="colmap", root=src, cameras=records, units=None, default_units="m", notes=notes
    )
