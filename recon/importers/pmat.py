"""3x4 projection matrices ``P ~ K [R | t]``, decomposed into K, R, t.

Two layouts (docs/import.md):

- the MIT / MultiCamSelfCal ``*.Pmat.cal`` layout: one file per camera holding 3 rows of 4
  numbers, in ``SRC/`` or ``SRC/calibration/``; camera name = file name without
  ``.Pmat.cal`` (``camera1.Pmat.cal`` -> ``camera1``);
- a plain text list: one camera per line of 12 numbers (row-major) or per 3 lines of 4, ``#``
  comments and blank lines ignored; a line may start with the camera's name (or a line holding
  only a name precedes the matrix); unnamed cameras are ``cam00``, ``cam01``, ...

P is taken with integer pixel centres and no distortion; its overall scale and sign are free.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.linalg
from mvtrack.checks import InputError, check_array
from mvtrack.recon.importers.base import (
    CameraRecord,
    ParsedSource,
    is_float,
    natural_key,
    parse_floats,
)
from mvtrack.recon.importers.media import find_rig_media

__all__ = ["DESCRIPTION", "decompose_projection", "read_pmat"]

DESCRIPTION = (
    "3x4 projection matrices: MIT/MultiCamSelfCal *.Pmat.cal files (one per camera) or "
    "a text list (12 numbers per line or 3 lines of 4), decomposed into K, R, t"
)

_SUFFIX = ".Pmat.cal"


def decompose_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split a projection matrix into intrinsics and pose: ``P ~ K [R | t]``.

    RQ decomposition of the left 3x3 block, with signs fixed so that ``fx, fy > 0``,
    ``det R = +1`` (P's sign is chosen so that points in front have positive depth) and
    ``K[2, 2] = 1``.

    Parameters
    ----------
    P : (3, 4) float64
        Projection matrix (any non-zero scale, either sign), pixels from world units.

    Returns
    -------
    K : (3, 3) float64
        Upper triangular intrinsics, ``K[2, 2] = 1`` (skew kept).
    R : (3, 3) float64
        Rotation of ``cam_from_world``.
    t : (3,) float64
        Translation of ``cam_from_world`` in P's world units.

    Raises
    ------
    ValueError
        ``P`` has the wrong shape, non-finite values, or a singular left 3x3 block.
    """
    P = check_array(P, "P", shape=(3, 4), copy=True)
    M = P[:, :3]
    scale = np.abs(M).max()
    if scale == 0 or abs(np.linalg.det(M / scale)) < 1e-12:
        raise ValueError("P: the left 3x3 block is singular (not a finite camera)")
    if np.linalg.det(M) < 0:
        P = -P
        M = P[:, :3]
    K, R = scipy.linalg.rq(M)
    signs = np.sign(np.diag(K))
    K = K * signs  # scales columns
    R = signs[:, None] * R  # scales rows: K R unchanged
    t = np.linalg.solve(K, P[:, 3])
    K = K / K[2, 2]
    K[1, 0] = K[2, 0] = K[2, 1] = 0.0
    K[2, 2] = 1.0
    return K, R, t


def _record(P: np.ndarray, name: str, source: str) -> CameraRecord:
    try:
        K, R, t = decompose_projection(P)
    except ValueError as exc:
        raise InputError(f"{source}: {exc}") from None
    return CameraRecord(name=name, K=K, dist=np.zeros(5), R=R, t=t, source=source)


def _read_pmat_cal(path: Path) -> CameraRecord:
    try:
        tokens = path.read_text(encoding="utf-8", errors="strict").split()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    vals = parse_floats(tokens, f"{path}")
    if vals.size != 12:
        raise InputError(f"{path}: a .Pmat.cal file holds 12 numbers (3x4), got {vals.size}")
    name = path.name[: -len(_SUFFIX)] if path.name.endswith(_SUFFIX) else path.stem
    return _record(vals.reshape(3, 4), name, str(path))


def _read_list(path: Path) -> list[CameraRecord]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    records: list[CameraRecord] = []
    pending_name: str | None = None
    rows: list[np.ndarray] = []
    start = 0
    for lineno, line in enumerate(lines, 1):
        tokens = line.split("#", 1)[0].split()
        if not tokens:
            continue
        where = f"{path}: line {lineno}"
        name = None
        if not is_float(tokens[0]):
            name, tokens = tokens[0], tokens[1:]
        if name is not None and not tokens:
            if rows:
                raise InputError(f"{where}: camera name {name!r} inside a 3-line matrix")
            pending_name = name
            continue
        vals = parse_floats(tokens, where)
        if vals.size == 12 and not rows:
            cam = name or pending_name or f"cam{len(records):02d}"
            records.append(_record(vals.reshape(3, 4), cam, where))
            pending_name = None
        elif vals.size == 4:
            if not rows:
                start = lineno
                pending_name = name or pending_name
            rows.append(vals)
            if len(rows) == 3:
                cam = pending_name or f"cam{len(records):02d}"
                records.append(_record(np.stack(rows), cam, f"{path}: lines {start}-{lineno}"))
                rows, pending_name = [], None
        else:
            raise InputError(
                f"{where}: expected 12 numbers (one 3x4 matrix) or 4 (one row), got {vals.size}"
            )
    if rows:
        raise InputError(f"{path}: ends inside a matrix ({len(rows)} of 3 rows from line {start})")
    if not records:
        raise InputError(f"{path}: no projection matrix found")
    return records


def read_pmat(src: str | Path) -> ParsedSource:
    """Read projection matrices from a folder of ``*.Pmat.cal`` files or one text file.

    Frames are looked for under the data set folder by ``media.find_rig_media`` (by name,
    then by the number the camera name ends with: ``camera1`` finds ``images/Image1/``).

    Raises
    ------
    InputError
        Nothing found, a malformed file (naming file and line), or a singular matrix.
    """
    src = Path(src)
    if src.is_dir():
        root = src.parent if src.name.lower() == "calibration" else src
        folder = src / "calibration" if (src / "calibration").is_dir() else src
        files = sorted(folder.glob(f"*{_SUFFIX}"), key=lambda p: natural_key(p.name))
        if not files:
            raise InputError(
                f"{folder}: no *{_SUFFIX} files (give a text list file as SRC instead)"
            )
        records = [_read_pmat_cal(p) for p in files]
    elif src.is_file():
        root = src.parent.parent if src.parent.name.lower() == "calibration" else src.parent
        records = [_read_pmat_cal(src)] if src.name.endswith(_SUFFIX) else _read_list(src)
    else:
        raise InputError(f"{src}: no such file or folder")
    for rec in records:
        rec.media, rec.background = find_rig_media(root, (rec.name,))
    notes = [
        "P = K [R | t] decomposed by RQ with fx, fy > 0, det R = +1, K[2,2] = 1; "
        "no distortion; integer pixel centres (no shift)"
    ]
    return ParsedSource(
        format="pmat", root=root, cameras=records, units=None, default_units="m", notes=notes
    )
