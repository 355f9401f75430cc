"""Atomic file writes and the image/array readers the stages share.

Every output goes through ``atomic_path``: written to a temporary file in the same directory,
flushed, then renamed over the target, so a killed run never leaves a half-written file that a
rerun would read back.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mvtrack.checks import InputError

__all__ = ["atomic_path", "write_json", "read_json", "write_png", "read_png", "read_mask",
           "save_npz", "load_npz"]


_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it onto ``path``.

    The temporary name keeps the suffix, so writers that infer the format from it work.
    On an exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs get the usual mode
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def read_json(path: str | Path) -> Any:
    """Parse a JSON file; errors name the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Write an image atomically. ``(H, W)`` bool/uint8 or ``(H, W, 3)`` uint8 **RGB**.

    Bool masks are stored as 0/255.
    """
    img = np.asarray(image)
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ValueError(f"write_png {path}: expected (H, W) or (H, W, 3) uint8/bool, got {img.shape} {img.dtype}")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise OSError(f"{path}: cv2.imwrite failed")


def read_png(path: str | Path, *, gray: bool = False) -> np.ndarray:
    """Read an image as ``(H, W, 3)`` uint8 RGB (or ``(H, W)`` uint8 with ``gray``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: image not found")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image (truncated or wrong format?)")
    return img if gray else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


MAX_GREY_FRACTION = 0.02  # anti-aliased mask edges are fine; a grey-level photo is not a mask


def read_mask(path: str | Path, *, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a silhouette PNG as ``(H, W)`` bool (0 = background, > 0 = foreground).

    ``shape = (H, W)`` is checked when given; a mismatch names the file. A mask must be binary:
    at most 2% of its pixels may lie strictly between 0 and its maximum (anti-aliased edges),
    otherwise it is probably an image given as a mask and is refused.
    """
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: mask not found or not a readable image")
    if img.ndim == 3:
        img = img.max(axis=2)
    if shape is not None and img.shape != tuple(shape):
        raise InputError(f"{path}: mask has size {img.shape[1]}x{img.shape[0]}, expected {shape[1]}x{shape[0]}")
    top = img.max(initial=0)
    grey = np.count_nonzero((img > 0) & (img < top)) / max(img.size, 1)
    if grey > MAX_GREY_FRACTION:
        raise InputError(f"{path}: not a binary mask ({100 * grey:.1f}% of pixels are neither 0 nor {top}); "
                         "masks are 0 = background, > 0 = foreground")
    return img > 0


def save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    """Write arrays as a compressed ``.npz``, atomically and byte-for-byte reproducibly.

    ``np.savez_compressed`` stamps the current time into the zip; we write fixed timestamps so
    that a resumed run produces files identical to an uninterrupted one. Object arrays are
    refused: we never pickle.
    """
    for k, v in arrays.items():
        if np.asarray(v).dtype == object:
            raise ValueError(f"save_npz {path}: array {k!r} has dtype object")
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for key, value in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asarray(value, order="C"), allow_pickle=False)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` (never with pickles); errors name the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: not a readable .npz ({exc})") from None
