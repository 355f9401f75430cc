"""Finding a camera's frames, clean plate and masks in a source folder, and bringing them into
a scene directory (copied, converted, decoded or symbolically linked).

Modes (docs/import.md):

- ``link``: every file is a symbolic link to the source, under the scene layout's name
  (``videos/<cam>.mp4`` may link an ``.avi``: our readers open videos by content, not suffix).
- copy with ``video="frames"`` (default): videos that are not ``.mp4`` are decoded losslessly to
  ``images/<cam>/NNNNNN.png``; a background video becomes ``background/<cam>.png``, the
  per-pixel median of its frames. ``.mp4`` videos are copied byte for byte.
- copy with ``video="mp4"``: non-mp4 videos are re-encoded (MPEG-4 part 2, lossy) to
  ``videos/<cam>.mp4`` and background videos to ``background/<cam>.mp4``.

A video whose header announces frames that do not decode is linked or copied all the same
(scene readers count its decodable frames), with a warning in the provenance.

Images that are PNG are copied byte for byte, others converted to PNG. Masks are read
(> 0 = foreground), checked against the camera's image size and written as 0/255 PNG.
"""

from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.fileio import atomic_path, read_mask, write_png
from mvtrack.recon.importers.base import (
    IMAGE_EXTS,
    VIDEO_EXTS,
    CameraRecord,
    MediaSource,
    list_images,
    natural_key,
    trailing_number,
)
from mvtrack.recon.layout import SceneLayout

__all__ = [
    "find_rig_media",
    "find_masks",
    "media_size",
    "count_frames",
    "bring_frames",
    "bring_background",
    "bring_masks",
]

Progress = Callable[..., Iterable]
_MEDIAN_MAX_FRAMES = 60  # frames sampled for a median clean plate (memory: 60 x H x W x 3 bytes)


def _identity(iterable: Iterable, **_: Any) -> Iterable:
    return iterable


# ---------------------------------------------------------------------------------- finding
def _first_file(candidates: Iterable[Path]) -> Path | None:
    for path in candidates:
        if path.is_file():
            return path
    return None


def _by_number(folder: Path, number: int | None, *, dirs: bool) -> Path | None:
    """The one entry of ``folder`` whose name ends with ``number`` (``Image3`` for ``Camera3``)."""
    if number is None or not folder.is_dir():
        return None
    hits = [
        p
        for p in folder.iterdir()
        if p.is_dir() == dirs and trailing_number(p.stem if not dirs else p.name) == number
    ]
    if not dirs:
        hits = [p for p in hits if p.suffix.lower() in VIDEO_EXTS]
    return hits[0] if len(hits) == 1 else None


def find_rig_media(
    root: Path, names: tuple[str, ...]
) -> tuple[MediaSource | None, MediaSource | None]:
    """Look for a rig camera's video or image sequence and clean plate under ``root``.

    Tried in order, for each name ``n`` in ``names``: ``videos/<n>/video.*``,
    ``videos/<n>.*``, ``<n>/video.*``, ``images/<n>/*``, ``<n>/*`` (images), then the entry of
    ``videos/`` or ``images/`` whose name ends with the same number as ``n``. Clean plates:
    ``videos/<n>/background.*``, ``<n>/background.*``, ``background/<n>.*``.

    Returns
    -------
    media, background : MediaSource or None
    """
    media = background = None
    for n in names:
        video = _first_file(
            [root / "videos" / n / f"video{e}" for e in VIDEO_EXTS]
            + [root / "videos" / f"{n}{e}" for e in VIDEO_EXTS]
            + [root / n / f"video{e}" for e in VIDEO_EXTS]
        )
        if video is not None:
            media = MediaSource("video", (video,))
            break
        for folder in (root / "images" / n, root / n):
            imgs = [p for p in list_images(folder) if not p.stem.lower().startswith("background")]
            if imgs:
                media = MediaSource("images", tuple(imgs))
                break
        if media is not None:
            break
    if media is None:
        for n in names:
            number = trailing_number(n)
            video = _by_number(root / "videos", number, dirs=False)
            if video is not None:
                media = MediaSource("video", (video,))
                break
            folder = _by_number(root / "images", number, dirs=True)
            if folder is not None and list_images(folder):
                media = MediaSource("images", tuple(list_images(folder)))
                break
    for n in names:
        exts = VIDEO_EXTS + IMAGE_EXTS
        plate = _first_file(
            [root / "videos" / n / f"background{e}" for e in exts]
            + [root / n / f"background{e}" for e in exts]
            + [root / "background" / f"{n}{e}" for e in exts]
        )
        if plate is not None:
            kind = "video" if plate.suffix.lower() in VIDEO_EXTS else "images"
            background = MediaSource(kind, (plate,))
            break
    return media, background


def find_masks(masks_dir: Path, record: CameraRecord) -> list[Path]:
    """The mask files of one camera under ``masks_dir``, frame 0 first.

    Looked up by the camera's name and aliases: a folder ``<masks_dir>/<name>/`` of images
    (natural order = frame order), else a single file ``<masks_dir>/<name>.<ext>`` (one-frame
    cameras), else the folder whose name ends with the camera's number.

    Raises
    ------
    InputError
        Naming the camera and the places looked at when nothing is found.
    """
    names = (record.name,) + tuple(a for a in record.aliases if a != record.name)
    for n in names:
        files = list_images(masks_dir / n)
        if files:
            return files
    for n in names:
        stem = str(Path(n).with_suffix("")) if Path(n).suffix.lower() in IMAGE_EXTS else n
        hit = _first_file([masks_dir / f"{stem}{e}" for e in IMAGE_EXTS] + [masks_dir / n])
        if hit is not None:
            return [hit]
    for n in names:
        folder = _by_number(masks_dir, trailing_number(n), dirs=True)
        if folder is not None and list_images(folder):
            return list_images(folder)
    raise InputError(
        f"{masks_dir}: no masks for camera {record.name!r} (looked for a folder or image named "
        f"{', '.join(repr(n) for n in names)})"
    )


# ---------------------------------------------------------------------------------- probing
def _png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG header without decoding, or None if not a PNG."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


def _image_size(path: Path) -> tuple[int, int]:
    size = _png_size(path)
    if size is not None:
        return size
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    return img.shape[1], img.shape[0]


def _open_video(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: cannot open video")
    return cap


def media_size(media: MediaSource) -> tuple[int, int]:
    """(width, height) of the first frame."""
    if media.kind == "images":
        return _image_size(media.paths[0])
    cap = _open_video(media.paths[0])
    try:
        ok, frame = cap.read()
    finally:
        cap.release()
    if not ok:
        raise InputError(f"{media.paths[0]}: video has no decodable frame")
    return frame.shape[1], frame.shape[0]


def count_frames(media: MediaSource) -> int:
    """Number of frames that decode (video headers often count a few more)."""
    if media.kind == "images":
        return len(media.paths)
    cap = _open_video(media.paths[0])
    n = 0
    try:
        while cap.grab():
            n += 1
    finally:
        cap.release()
    return n


def _header_note(path: Path, decoded: int) -> str | None:
    """The warning to record when a video's header frame count differs from what decodes.

    Scene readers count the decodable frames of such a file themselves (``recon.scene``), so
    it is linked or copied all the same; the note tells the user why the counts differ.
    """
    cap = _open_video(path)
    header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    if header == decoded:
        return None
    return (f"{path}: the header announces {header} frames but {decoded} decode; scene "
            f"readers use {decoded}")


def video_fps(path: Path) -> float | None:
    cap = _open_video(path)
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return float(fps) if fps and np.isfinite(fps) and fps > 0 else None


def _video_frames(path: Path) -> Iterable[np.ndarray]:
    cap = _open_video(path)
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                return
            yield frame
    finally:
        cap.release()


# ---------------------------------------------------------------------------------- writing
def _link(target: Path, path: Path) -> None:
    """Symlink ``path`` -> absolute ``target``, atomically (temp link + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmplink")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    os.symlink(target.resolve(), tmp)
    os.replace(tmp, path)


def _copy(src: Path, path: Path) -> None:
    with atomic_path(path) as tmp:
        shutil.copyfile(src, tmp)


def _imwrite_bgr(path: Path, image: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"{path}: cv2.imwrite failed")


def _check_size(path: Path, size: tuple[int, int], want: tuple[int, int], what: str) -> None:
    if tuple(size) != tuple(want):
        raise InputError(
            f"{path}: {what} is {size[0]}x{size[1]}, the calibration says {want[0]}x{want[1]}"
        )


def _bring_image(src: Path, dst: Path, want: tuple[int, int], *, link: bool) -> str:
    """Copy/link/convert one image to PNG ``dst``; returns how."""
    if src.suffix.lower() == ".png":
        _check_size(src, _image_size(src), want, "image")
        if link:
            _link(src, dst)
            return "linked"
        _copy(src, dst)
        return "copied"
    if link:
        _check_size(src, _image_size(src), want, "image")
        _link(src, dst)
        return "linked"
    img = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{src}: not a readable image")
    _check_size(src, (img.shape[1], img.shape[0]), want, "image")
    _imwrite_bgr(dst, img)
    return "converted to PNG"


def _transcode(src: Path, dst: Path, want: tuple[int, int], progress: Progress, desc: str) -> int:
    fps = video_fps(src) or 25.0
    n = 0
    with atomic_path(dst) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, want)
        if not writer.isOpened():
            raise OSError(f"{dst}: cannot open an mp4 writer")
        try:
            for frame in progress(_video_frames(src), desc=desc):
                _check_size(src, (frame.shape[1], frame.shape[0]), want, "video frame")
                writer.write(frame)
                n += 1
        finally:
            writer.release()
    return n


def bring_frames(
    record: CameraRecord,
    layout: SceneLayout,
    size: tuple[int, int],
    *,
    link: bool,
    video: str,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Bring one camera's frames into the scene; returns its provenance entry.

    Parameters
    ----------
    record : CameraRecord
        With ``media`` set.
    layout : SceneLayout
        The scene being written.
    size : (int, int)
        The camera's (width, height); every frame is checked against it.
    link : bool
        Symlink instead of copying.
    video : {"frames", "mp4"}
        What a non-mp4 video becomes when copying (see module docstring).

    Returns
    -------
    dict
        ``{"source": [...], "how": str, "frames": int, "written": str}``.
    """
    progress = progress or _identity
    media = record.media
    assert media is not None
    cam = record.name
    if media.kind == "images":
        hows = set()
        for i, src in enumerate(progress(media.paths, desc=f"{cam} images")):
            hows.add(_bring_image(src, layout.image(cam, i), size, link=link))
        return {
            "source": _rel_list(media.paths),
            "how": ", ".join(sorted(hows)),
            "frames": len(media.paths),
            "written": f"images/{cam}/",
        }
    src = media.paths[0]
    if link or src.suffix.lower() == ".mp4":
        _check_size(src, media_size(media), size, "video")
        (_link if link else _copy)(src, layout.video(cam))
        n = count_frames(media)
        note = _header_note(src, n)
        return {
            "source": str(src),
            "how": "linked" if link else "copied",
            "frames": n,
            "written": f"videos/{cam}.mp4",
            **({"warning": note} if note else {}),
        }
    if video == "mp4":
        n = _transcode(src, layout.video(cam), size, progress, f"{cam} transcode")
        return {
            "source": str(src),
            "how": "transcoded to mp4v (lossy)",
            "frames": n,
            "written": f"videos/{cam}.mp4",
        }
    n = 0
    for frame in progress(_video_frames(src), desc=f"{cam} decode"):
        _check_size(src, (frame.shape[1], frame.shape[0]), size, "video frame")
        _imwrite_bgr(layout.image(cam, n), frame)
        n += 1
    if n == 0:
        raise InputError(f"{src}: video has no decodable frame")
    return {
        "source": str(src),
        "how": "decoded to PNG (lossless)",
        "frames": n,
        "written": f"images/{cam}/",
    }


def bring_background(
    record: CameraRecord,
    layout: SceneLayout,
    size: tuple[int, int],
    *,
    link: bool,
    video: str,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Bring one camera's clean plate; returns its provenance entry (see ``bring_frames``)."""
    progress = progress or _identity
    plate = record.background
    assert plate is not None
    cam, src = record.name, plate.paths[0]
    if plate.kind == "images":
        how = _bring_image(src, layout.background_image(cam), size, link=link)
        return {"source": str(src), "how": how, "written": f"background/{cam}.png"}
    if link or src.suffix.lower() == ".mp4":
        _check_size(src, media_size(plate), size, "background video")
        (_link if link else _copy)(src, layout.background_video(cam))
        note = _header_note(src, count_frames(plate))
        return {
            "source": str(src),
            "how": "linked" if link else "copied",
            "written": f"background/{cam}.mp4",
            **({"warning": note} if note else {}),
        }
    if video == "mp4":
        _transcode(src, layout.background_video(cam), size, progress, f"{cam} background")
        return {
            "source": str(src),
            "how": "transcoded to mp4v (lossy)",
            "written": f"background/{cam}.mp4",
        }
    n_total = count_frames(plate)
    if n_total == 0:
        raise InputError(f"{src}: background video has no decodable frame")
    keep = set(np.linspace(0, n_total - 1, min(n_total, _MEDIAN_MAX_FRAMES)).round().astype(int))
    frames = [f for i, f in enumerate(_video_frames(src)) if i in keep]
    for f in frames:
        _check_size(src, (f.shape[1], f.shape[0]), size, "background video frame")
    median = np.median(np.stack(frames), axis=0).round().astype(np.uint8)
    _imwrite_bgr(layout.background_image(cam), median)
    return {
        "source": str(src),
        "how": f"per-pixel median of {len(frames)} of {n_total} frames",
        "written": f"background/{cam}.png",
    }


def bring_masks(
    record: CameraRecord,
    files: list[Path],
    layout: SceneLayout,
    size: tuple[int, int],
    n_frames: int,
    *,
    link: bool,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Bring one camera's masks as ``masks/<cam>/NNNNNN.png``; mask ``i`` is frame ``i``.

    Raises
    ------
    InputError
        The mask count differs from the camera's frame count, or a mask's size differs from
        the camera's (naming the folder or file).
    """
    progress = progress or _identity
    if len(files) != n_frames:
        where = files[0].parent if len(files) > 1 else files[0]
        raise InputError(
            f"{where}: {len(files)} mask(s) for camera {record.name!r}, which has "
            f"{n_frames} frame(s)"
        )
    w, h = size
    for i, src in enumerate(progress(files, desc=f"{record.name} masks")):
        dst = layout.mask(record.name, i)
        if link and src.suffix.lower() == ".png":
            _check_size(src, _image_size(src), size, "mask")
            _link(src, dst)
        else:
            write_png(dst, read_mask(src, shape=(h, w)))
    return {
        "source": _rel_list(files),
        "how": "linked" if link else "copied as 0/255 PNG",
        "frames": len(files),
        "written": f"masks/{record.name}/",
    }


def _rel_list(paths: tuple[Path, ...] | list[Path]) -> list[str] | str:
    """A folder and a pattern summary for long lists, the paths themselves for short ones."""
    paths = sorted(paths, key=lambda p: natural_key(str(p)))
    if len(paths) <= 3:
        return [str(p) for p in paths]
    return f"{paths[0].parent}/ ({len(paths)} files, {paths[0].name} .. {paths[-1].name})"
