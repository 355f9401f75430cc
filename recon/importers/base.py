"""What every format reader hands to the scene writer, and the helpers the readers share.

A reader parses a data set as distributed into a :class:`ParsedSource`: one
:class:`CameraRecord` per camera in the *source* units and pixel convention already converted
to ours (integer pixel centres, ``x_cam = R x_world + t``, camera axes x right, y down,
z forward), plus where its frames, background and masks may be found. The writer
(``recon.importers.writer``) converts units, fills missing image sizes from the frames, builds
:class:`recon.camera.Camera` objects and writes the scene directory.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mvtrack.checks import InputError
from mvtrack.geometry import nearest_rotation

__all__ = [
    "UNITS",
    "VIDEO_EXTS",
    "IMAGE_EXTS",
    "MediaSource",
    "CameraRecord",
    "ParsedSource",
    "natural_key",
    "sanitize_name",
    "trailing_number",
    "as_rotation",
    "parse_floats",
    "is_float",
    "list_images",
]

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
"""Length units accepted on import and their size in metres."""

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".webm")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".exr")

_ROTATION_SNAP_TOL = 1e-3  # rotations printed with few digits are re-orthonormalised below this


@dataclass(frozen=True)
class MediaSource:
    """Frames of one camera as found in the source.

    Parameters
    ----------
    kind : {"video", "images"}
        One video file, or image files in frame order.
    paths : tuple of Path
        The video (one path) or the images (frame 0 first).
    """

    kind: str
    paths: tuple[Path, ...]

    def __post_init__(self) -> None:
        if self.kind not in ("video", "images"):
            raise ValueError(f"MediaSource.kind must be 'video' or 'images', got {self.kind!r}")
        if not self.paths:
            raise ValueError("MediaSource.paths is empty")
        if self.kind == "video" and len(self.paths) != 1:
            raise ValueError(f"a video MediaSource holds one path, got {len(self.paths)}")


@dataclass
class CameraRecord:
    """One camera as read from the source, before unit conversion.

    Parameters
    ----------
    name : str
        Our camera name (no ``/``); see each format's name mapping in docs/import.md.
    K : (3, 3) float64
        Intrinsics in pixels, integer pixel centres.
    dist : (5,) float64
        OpenCV ``(k1, k2, p1, p2, k3)``.
    R : (3, 3) float64
        Rotation of ``cam_from_world``.
    t : (3,) float64
        Translation of ``cam_from_world`` in the source's length unit.
    source : str
        The file (and line or entry) the camera came from, for error messages and provenance.
    width, height : int or None
        Image size if the calibration states it; else taken from the frames.
    media, background : MediaSource or None
        The camera's frames and its clean plate, if found.
    aliases : tuple of str
        Other names to look the camera's masks up by (source name, image stem, image name).
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    source: str
    width: int | None = None
    height: int | None = None
    media: MediaSource | None = None
    background: MediaSource | None = None
    aliases: tuple[str, ...] = ()


@dataclass
class ParsedSource:
    """A data set as read by one format reader.

    Parameters
    ----------
    format : str
        The format's registry name.
    root : Path
        The data set's folder (SRC, or the folder of the SRC file).
    cameras : list of CameraRecord
    units : str or None
        Length unit the files declare, if any (a key of ``UNITS``).
    default_units : str
        Unit assumed when neither the files nor ``--units`` say.
    fps : float or None
        Frame rate if the format states it (videos are probed separately).
    notes : list of str
        Conventions applied, recorded in ``scene.json`` provenance.
    """

    format: str
    root: Path
    cameras: list[CameraRecord]
    units: str | None = None
    default_units: str = "m"
    fps: float | None = None
    notes: list[str] = field(default_factory=list)


def natural_key(text: str) -> list:
    """Sort key ordering ``img2`` before ``img10``."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", text)]


def sanitize_name(text: str) -> str:
    """A camera name from a source name: path separators and spaces become ``_``."""
    name = re.sub(r"[\\/\s]+", "_", text.strip()).strip("._")
    if not name:
        raise InputError(f"cannot make a camera name from {text!r}")
    return name


def trailing_number(text: str) -> int | None:
    """The integer a name ends with (``Camera03`` -> 3), or None."""
    m = re.search(r"(\d+)$", text)
    return int(m.group(1)) if m else None


def as_rotation(R: np.ndarray, where: str) -> np.ndarray:
    """Check a 3x3 rotation read from a file; re-orthonormalise one printed with few digits.

    Raises
    ------
    InputError
        Naming ``where`` when ``R`` is farther than 1e-3 from a rotation or a reflection.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"{where}: rotation must be a finite 3x3 matrix, got shape {R.shape}")
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > _ROTATION_SNAP_TOL or np.linalg.det(R) <= 0:
        det = np.linalg.det(R)
        raise InputError(
            f"{where}: not a rotation matrix (|R R^T - I| = {err:.2e}, det = {det:.4f})"
        )
    if err > 1e-12:
        R = nearest_rotation(R)
    return R


def parse_floats(tokens: list[str], where: str) -> np.ndarray:
    """(N,) float64 from text tokens; a non-number names ``where`` and the token."""
    try:
        out = np.array([float(tok) for tok in tokens], dtype=np.float64)
    except ValueError:
        bad = next(tok for tok in tokens if not is_float(tok))
        raise InputError(f"{where}: expected a number, got {bad!r}") from None
    if not np.all(np.isfinite(out)):
        raise InputError(f"{where}: contains NaN or inf")
    return out


def is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder`` in natural order (hidden files skipped)."""
    if not folder.is_dir():
        return []
    files = [
        p
        for p in folder.iterdir()
        if p.is_file() and p.suffix.lower() in IMAGE_EXTS and not p.name.startswith(".")
    ]
    return sorted(files, key=lambda p: natural_key(p.name))
