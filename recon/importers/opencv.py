"""OpenCV FileStorage (XML or YAML) calibration, one file per camera.

Tags read (first one present wins; docs/import.md):

- intrinsics ``CameraMatrix`` / ``camera_matrix`` / ``cameraMatrix`` / ``K``
- distortion ``DistortionCoeffs`` / ``distortion_coefficients`` / ``distCoeffs`` / ``D`` /
  ``dist`` (4, 5, or 8/12/14 with the extra rational terms zero)
- rotation, Rodrigues vector (3 values) or matrix (9 values): ``RotationValues`` / ``rvec`` /
  ``R`` / ``RotationMatrix`` / ``rotation_matrix`` / ``Rotation``
- translation ``TranslationValues`` / ``T`` / ``tvec`` / ``t`` / ``translation``
- image size ``image_width`` + ``image_height`` or ``image_size`` / ``imageSize`` ``[w, h]``
- optional length unit ``units`` / ``Units`` (``mm``, ``cm``, ``m``, ``millimeters``...)

``rvec``/``tvec`` are ``cam_from_world`` as ``cv2.projectPoints`` and ``cv2.solvePnP`` use
them; pixel centres at integers (OpenCV's own convention), so nothing is shifted.

Camera names: the file stem without a trailing ``_config`` / ``_calib`` / ``_calibration`` /
``_params`` (``cam1_config.xml`` -> ``cam1``). Files with no camera-matrix tag (a
``checkerboard.xml``) are skipped.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.importers.base import CameraRecord, ParsedSource, as_rotation, natural_key
from mvtrack.recon.importers.media import find_rig_media

__all__ = ["DESCRIPTION", "read_opencv", "read_opencv_file"]

DESCRIPTION = (
    "OpenCV FileStorage XML/YAML, one file per camera (CameraMatrix, DistortionCoeffs, "
    "Rodrigues or matrix rotation, translation), with videos/<cam>/video.avi"
)

_K_TAGS = ("CameraMatrix", "camera_matrix", "cameraMatrix", "K", "intrinsic_matrix", "Intrinsics")
_D_TAGS = (
    "DistortionCoeffs",
    "distortion_coefficients",
    "distCoeffs",
    "dist_coeffs",
    "D",
    "dist",
    "Distortion",
)
_R_TAGS = (
    "RotationValues",
    "rvec",
    "R",
    "RotationMatrix",
    "rotation_matrix",
    "Rotation",
    "rotation",
)
_T_TAGS = ("TranslationValues", "T", "tvec", "t", "translation", "Translation")
_W_TAGS = ("image_width", "ImageWidth", "imageWidth", "width")
_H_TAGS = ("image_height", "ImageHeight", "imageHeight", "height")
_SIZE_TAGS = ("image_size", "imageSize", "ImageSize", "resolution")
_UNIT_TAGS = ("units", "Units", "unit")
_UNIT_WORDS = {
    "m": "m",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "cm": "cm",
    "centimeter": "cm",
    "centimeters": "cm",
    "centimetre": "cm",
    "centimetres": "cm",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
}
_SUFFIX = re.compile(r"[_\-.](config|calib|calibration|params|parameters|camera)$", re.IGNORECASE)
_EXTS = (".xml", ".yml", ".yaml")


def _values(node: cv2.FileNode) -> np.ndarray | None:
    """All numbers of a node (matrix, sequence, nested sequence or scalar), or None."""
    if node is None or node.empty() or node.isNone():
        return None
    if node.isSeq():
        parts = [_values(node.at(i)) for i in range(node.size())]
        if any(p is None for p in parts):
            return None
        return np.concatenate([p.ravel() for p in parts]) if parts else np.zeros(0)
    if node.isMap():
        if "data" not in node.keys():
            return None
        mat = node.mat()
        return None if mat is None else np.asarray(mat, dtype=np.float64).ravel()
    if node.isReal() or node.isInt():
        return np.array([node.real()])
    return None


def _find(fs: cv2.FileStorage, tags: tuple[str, ...], path: Path) -> tuple[str, np.ndarray] | None:
    root = fs.root()
    keys = set(root.keys()) if root.isMap() else set()
    for tag in tags:
        if tag in keys:
            vals = _values(fs.getNode(tag))
            if vals is None:
                raise InputError(f"{path}: field '{tag}' is not numeric")
            if not np.all(np.isfinite(vals)):
                raise InputError(f"{path}: field '{tag}' contains NaN or inf")
            return tag, vals
    return None


def _open(path: Path) -> cv2.FileStorage:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"{path}: not a readable OpenCV FileStorage file ({first[:120]})"
        ) from None
    if not fs.isOpened():
        raise InputError(f"{path}: cannot open as OpenCV FileStorage")
    return fs


def camera_name_from_file(path: Path) -> str:
    """``cam1_config.xml`` -> ``cam1`` (the stem when stripping would leave nothing)."""
    stem = path.stem
    stripped = _SUFFIX.sub("", stem)
    return stripped or stem


def read_opencv_file(
    path: str | Path, *, name: str | None = None
) -> tuple[CameraRecord, str | None] | None:
    """One camera from one FileStorage file, or None when it holds no camera matrix.

    Returns
    -------
    record : CameraRecord
        Translation in the file's length unit.
    units : str or None
        The unit the file states (``units`` tag), if any.

    Raises
    ------
    InputError
        Naming the file and the field: unreadable file, wrong number of values, missing
        rotation or translation, unsupported distortion terms.
    """
    path = Path(path)
    fs = _open(path)
    try:
        found_k = _find(fs, _K_TAGS, path)
        if found_k is None:
            return None
        tag, k = found_k
        if k.size != 9:
            raise InputError(f"{path}: field '{tag}' must hold 9 values (3x3), got {k.size}")
        K = k.reshape(3, 3)
        dist = np.zeros(5)
        found = _find(fs, _D_TAGS, path)
        if found is not None:
            tag, d = found
            if d.size in (4, 5):
                dist[: d.size] = d
            elif d.size in (8, 12, 14) and not np.any(d[5:]):
                dist[:] = d[:5]
            else:
                raise InputError(
                    f"{path}: field '{tag}': {d.size} distortion values; supported are "
                    "k1 k2 p1 p2 [k3] (rational/thin-prism terms must be zero)"
                )
        found = _find(fs, _R_TAGS, path)
        if found is None:
            raise InputError(f"{path}: no rotation (one of {', '.join(_R_TAGS)})")
        tag, r = found
        if r.size == 3:
            R = cv2.Rodrigues(r.reshape(3, 1))[0]
        elif r.size == 9:
            R = as_rotation(r.reshape(3, 3), f"{path}: field '{tag}'")
        else:
            raise InputError(
                f"{path}: field '{tag}' must hold 3 (Rodrigues) or 9 (matrix) values, got {r.size}"
            )
        found = _find(fs, _T_TAGS, path)
        if found is None:
            raise InputError(f"{path}: no translation (one of {', '.join(_T_TAGS)})")
        tag, t = found
        if t.size != 3:
            raise InputError(f"{path}: field '{tag}' must hold 3 values, got {t.size}")
        width = height = None
        fw, fh = _find(fs, _W_TAGS, path), _find(fs, _H_TAGS, path)
        fsz = _find(fs, _SIZE_TAGS, path)
        if fw is not None and fh is not None:
            width, height = fw[1][0], fh[1][0]
        elif fsz is not None:
            if fsz[1].size != 2:
                raise InputError(f"{path}: field '{fsz[0]}' must hold [width, height]")
            width, height = fsz[1]
        if width is not None:
            if width != int(width) or height != int(height) or width <= 0 or height <= 0:
                raise InputError(
                    f"{path}: image size must be positive integers, got {width}x{height}"
                )
            width, height = int(width), int(height)
        units = None
        root = fs.root()
        for ut in _UNIT_TAGS:
            if root.isMap() and ut in root.keys() and fs.getNode(ut).isString():
                word = fs.getNode(ut).string().strip().lower()
                if word not in _UNIT_WORDS:
                    raise InputError(f"{path}: field '{ut}': unknown unit {word!r} (mm, cm or m)")
                units = _UNIT_WORDS[word]
                break
    finally:
        fs.release()
    cam = name or camera_name_from_file(path)
    rec = CameraRecord(
        name=cam,
        K=K,
        dist=dist,
        R=np.asarray(R, dtype=np.float64),
        t=t.astype(np.float64),
        source=str(path),
        width=width,
        height=height,
        aliases=(path.stem,) if path.stem != cam else (),
    )
    return rec, units


def read_opencv(src: str | Path) -> ParsedSource:
    """Read a folder of per-camera FileStorage files (or a single file).

    ``src`` may be the data set folder (files in ``src/calibration/`` or ``src/``) or one
    file. Frames and clean plates are looked for under the data set folder (the parent of a
    ``calibration/`` folder) by ``media.find_rig_media``.

    Raises
    ------
    InputError
        No calibration file found, files disagree on units, or a file is malformed.
    """
    src = Path(src)
    if src.is_file():
        files = [src]
        root = src.parent.parent if src.parent.name.lower() == "calibration" else src.parent
    elif src.is_dir():
        root = src.parent if src.name.lower() == "calibration" else src
        folder = src / "calibration" if (src / "calibration").is_dir() else src
        files = sorted(
            (p for p in folder.iterdir() if p.suffix.lower() in _EXTS and p.is_file()),
            key=lambda p: natural_key(p.name),
        )
    else:
        raise InputError(f"{src}: no such file or folder")
    records, skipped, stated = [], [], set()
    for path in files:
        got = read_opencv_file(path)
        if got is None:
            skipped.append(path.name)
            continue
        records.append(got[0])
        if got[1] is not None:
            stated.add(got[1])
    if not records:
        raise InputError(
            f"{src}: no OpenCV FileStorage file with a camera matrix "
            f"(looked at {len(files)} file(s) with suffix {', '.join(_EXTS)})"
        )
    if len(stated) > 1:
        raise InputError(f"{src}: calibration files state different units {sorted(stated)}")
    for rec in records:
        rec.media, rec.background = find_rig_media(root, (rec.name,) + rec.aliases)
    notes = [
        "OpenCV pinhole + (k1, k2, p1, p2, k3); rvec/tvec are cam_from_world; integer pixel "
        "centres (no shift)",
        "camera name = file stem without _config/_calib suffix",
    ]
    if skipped:
        notes.append(f"skipped files without a camera matrix: {', '.join(skipped)}")
    return ParsedSource(
        format="opencv",
        root=root,
        cameras=records,
        units=stated.pop() if stated else None,
        default_units="m",
        notes=notes,
    )
