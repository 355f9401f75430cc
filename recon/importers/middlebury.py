"""Middlebury multi-view stereo ``*_par.txt`` cameras (Seitz et al. 2006).

The first line is the number of images; then one line per image
``name k11 k12 k13 k21 k22 k23 k31 k32 k33 r11 r12 r13 r21 r22 r23 r31 r32 r33 t1 t2 t3``
with ``P = K [R | t]``, metres, image origin top-left; taken with integer pixel centres (no
shift). Each image is one camera of one frame, named by the image's stem
(``dinoSR0001.png`` -> ``dinoSR0001``); the image is looked for beside the file, then in
``images/``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.importers.base import (
    CameraRecord,
    MediaSource,
    ParsedSource,
    as_rotation,
    parse_floats,
    sanitize_name,
)

__all__ = ["DESCRIPTION", "read_middlebury"]

DESCRIPTION = (
    "Middlebury multi-view stereo *_par.txt (count, then 'name K(9) R(9) t(3)' per "
    "image, P = K[R|t], metres) with its images"
)


def _par_file(src: Path) -> Path:
    if src.is_file():
        return src
    if not src.is_dir():
        raise InputError(f"{src}: no such file or folder")
    found = sorted(src.glob("*_par.txt"))
    if len(found) != 1:
        what = (
            "no *_par.txt file"
            if not found
            else f"several *_par.txt files {[p.name for p in found]}"
        )
        raise InputError(f"{src}: {what}; give the one to import as SRC")
    return found[0]


def read_middlebury(src: str | Path) -> ParsedSource:
    """Read a Middlebury ``*_par.txt`` (SRC = the file, or the folder holding exactly one).

    Raises
    ------
    InputError
        Naming the file and line: bad count, wrong number of values, non-numbers, a matrix
        that is not a rotation.
    """
    path = _par_file(Path(src))
    root = path.parent
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    body = [(i, ln.split()) for i, ln in enumerate(lines, 1) if ln.strip()]
    if not body:
        raise InputError(f"{path}: empty file")
    first_no, first = body[0]
    if len(first) != 1 or not first[0].isdigit():
        raise InputError(
            f"{path}: line {first_no}: expected the number of images, got {' '.join(first)!r}"
        )
    count = int(first[0])
    rows = body[1:]
    if len(rows) != count:
        raise InputError(
            f"{path}: line {first_no} announces {count} images, the file has {len(rows)}"
        )
    records = []
    for lineno, tokens in rows:
        where = f"{path}: line {lineno}"
        if len(tokens) != 22:
            raise InputError(
                f"{where}: expected 'name' and 21 numbers (K, R, t), got {len(tokens)} fields"
            )
        image = tokens[0]
        vals = parse_floats(tokens[1:], where)
        K = vals[:9].reshape(3, 3)
        if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise InputError(
                f"{where}: K (fields k11..k33) is not [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
            )
        R = as_rotation(vals[9:18].reshape(3, 3), f"{where}: R (fields r11..r33)")
        img = next((p for p in (root / image, root / "images" / image) if p.is_file()), None)
        name = sanitize_name(Path(image).stem)
        records.append(
            CameraRecord(
                name=name,
                K=K,
                dist=np.zeros(5),
                R=R,
                t=vals[18:21],
                source=where,
                media=MediaSource("images", (img,)) if img is not None else None,
                aliases=tuple(dict.fromkeys((image, Path(image).stem))),
            )
        )
    notes = [
        "P = K [R | t] as given, metres, integer pixel centres (no shift)",
        "one camera per image, named by the image stem; one frame each",
    ]
    return ParsedSource(
        format="middlebury", root=root, cameras=records, units=None, default_units="m", notes=notes
    )
