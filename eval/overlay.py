"""Overlay images and videos: the evaluated mesh drawn over the input frames.

Each overlay shows the input frame, pixels where the rendered silhouette and the input disagree
tinted (false positive: rendered but not seen, red; false negative: seen but not rendered,
cyan), the rendered silhouette's outline (yellow) and, optionally, the edges of the mesh's
visible triangles (the wireframe, green). A contact sheet tiles thumbnails of a few frames of
every camera.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.eval.silhouette import MaskScore, compare_masks
from mvtrack.geometry import mesh_edges
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import atomic_path
from mvtrack.recon.raster import rasterize

__all__ = [
    "crop_box",
    "FP_RGB",
    "FN_RGB",
    "OUTLINE_RGB",
    "WIRE_RGB",
    "overlay_frame",
    "draw_caption",
    "OverlayVideo",
    "contact_sheet",
]

FP_RGB = (235, 50, 50)  # rendered, not in the input
FN_RGB = (0, 225, 255)  # in the input, not rendered (cyan: stands out on dark and blue clothes)
OUTLINE_RGB = (255, 220, 0)
WIRE_RGB = (60, 230, 90)
_TINT = 0.8
_WIRE_ALPHA = 0.45
_SHIFT = 4  # sub-pixel bits for cv2 line drawing

_FOURCC = {"mp4": "mp4v", "webm": "VP80"}


def _label(img: np.ndarray, text: str, org: tuple[int, int], scale: float) -> None:
    thick = max(1, int(round(2 * scale)))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)


def overlay_frame(
    camera: Camera,
    vertices: np.ndarray,
    faces: np.ndarray,
    observed: np.ndarray,
    *,
    image: np.ndarray | None = None,
    wireframe: bool = True,
) -> tuple[np.ndarray, MaskScore, np.ndarray]:
    """Draw one frame's overlay for one camera and score its silhouette.

    Parameters
    ----------
    camera : Camera
    vertices : (V, 3) float64
        The evaluated mesh (world metres).
    faces : (F, 3) int64
    observed : (H, W) bool
        The input silhouette.
    image : (H, W, 3) uint8, optional
        The input colour frame (RGB); without it the input silhouette is drawn in grey.
    wireframe : bool
        Draw the edges of the visible triangles.

    Returns
    -------
    overlay : (H, W, 3) uint8
        RGB.
    score : MaskScore
        The same numbers ``eval.silhouette.compare_masks`` gives.
    rendered : (H, W) bool
        The mesh's silhouette.
    """
    H, W = camera.height, camera.width
    obs = check_array(observed, f"camera {camera.name!r}: input mask", shape=(H, W), dtype=bool)
    if image is None:
        out = np.where(obs[..., None], 110, 35).astype(np.uint8).repeat(3, axis=2)
    else:
        out = check_array(image, f"camera {camera.name!r}: image", shape=(H, W, 3), dtype=np.uint8, copy=True)
    frags = rasterize(camera, vertices, faces)
    rendered = frags.mask
    score = compare_masks(rendered, obs, where=f"camera {camera.name!r}")
    if wireframe:
        visible = np.unique(frags.face[frags.face >= 0])
        if visible.size:
            f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
            edges = mesh_edges(f[visible])
            uv = camera.project(check_array(vertices, "vertices", shape=(None, 3)))
            seg = uv[edges]  # (E, 2, 2)
            pts = np.rint(seg * (1 << _SHIFT)).astype(np.int32)
            ok = np.all(np.abs(pts) < (1 << 30 - _SHIFT), axis=(1, 2))
            # edges a few pixels long would paint the mesh solid: fade the wireframe there
            median_px = float(np.median(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)))
            alpha = _WIRE_ALPHA * float(np.clip((median_px - 2.0) / 8.0, 0.15, 1.0))
            layer = out.copy()
            cv2.polylines(layer, list(pts[ok].reshape(-1, 2, 1, 2)), False, WIRE_RGB, 1, cv2.LINE_AA, _SHIFT)
            cv2.addWeighted(layer, alpha, out, 1 - alpha, 0, dst=out)
    contours, _ = cv2.findContours(rendered.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, OUTLINE_RGB, max(1, W // 640), cv2.LINE_AA)
    # disagreements last: they are thin bands along the outline and must stay visible
    for sel, rgb in ((rendered & ~obs, FP_RGB), (obs & ~rendered, FN_RGB)):
        out[sel] = (_TINT * np.array(rgb) + (1 - _TINT) * out[sel]).astype(np.uint8)
    return out, score, rendered


def crop_box(masks: Sequence[np.ndarray], *, margin: float = 0.15) -> tuple[int, int, int, int]:
    """A square-ish box ``(u0, v0, u1, v1)`` (exclusive ends, pixels) around the union of masks.

    Parameters
    ----------
    masks : sequence of (H, W) bool
        E.g. the rendered and the input silhouettes of the contact-sheet frames of one camera.
    margin : float
        Added on each side, as a fraction of the box's larger side.

    Returns
    -------
    tuple of 4 int
        Grown to a square where the image allows; the whole image when every mask is empty.
    """
    union = np.logical_or.reduce([np.asarray(m, dtype=bool) for m in masks])
    H, W = union.shape
    rows, cols = np.nonzero(union.any(axis=1))[0], np.nonzero(union.any(axis=0))[0]
    if rows.size == 0:
        return 0, 0, W, H
    cu, cv = (cols[0] + cols[-1] + 1) / 2, (rows[0] + rows[-1] + 1) / 2
    side = max(cols[-1] + 1 - cols[0], rows[-1] + 1 - rows[0]) * (1 + 2 * margin)
    side = min(side, W, H)
    u0 = int(np.clip(round(cu - side / 2), 0, W - side))
    v0 = int(np.clip(round(cv - side / 2), 0, H - side))
    return u0, v0, int(u0 + side), int(v0 + side)


def draw_caption(image: np.ndarray, text: str) -> np.ndarray:
    """A copy of ``image`` ((H, W, 3) uint8) with ``text`` top left, sized to the image."""
    out = image.copy()
    scale = float(np.clip(out.shape[1] / 1280, 0.3, 1.5))
    _label(out, text, (6, int(6 + 22 * scale / 0.5)), scale)
    return out


@contextlib.contextmanager
def _quiet_stderr():
    """Silence the C-level stderr (file descriptor 2) for a moment."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


class OverlayVideo:
    """Writes RGB frames to a video file atomically (temporary file, renamed on ``close``).

    Parameters
    ----------
    path : str or Path
        Target; the container is given by ``fmt``.
    fps : float
    size : (int, int)
        ``(width, height)`` of every frame.
    fmt : {"mp4", "webm"}

    Use as a context manager; an exception inside leaves no file behind.
    """

    def __init__(self, path: str | Path, *, fps: float, size: tuple[int, int], fmt: str):
        if fmt not in _FOURCC:
            raise ValueError(f"fmt: expected one of {sorted(_FOURCC)}, got {fmt!r}")
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self._ctx = atomic_path(self.path)
        tmp = self._ctx.__enter__()
        with _quiet_stderr():  # FFmpeg complains about the VP80 tag in webm, then uses it fine
            self._writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*_FOURCC[fmt]), float(fps), self.size)
        if not self._writer.isOpened():
            self._ctx.__exit__(RuntimeError, RuntimeError(), None)
            raise RuntimeError(f"{self.path}: OpenCV cannot open a {fmt} video writer")

    def write(self, rgb: np.ndarray) -> None:
        """Append one ``(H, W, 3) uint8`` RGB frame."""
        if rgb.shape != (self.size[1], self.size[0], 3):
            raise ValueError(f"{self.path}: frame is {rgb.shape}, video is {self.size[0]}x{self.size[1]}")
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self, exc: BaseException | None = None) -> None:
        self._writer.release()
        if exc is None:
            self._ctx.__exit__(None, None, None)
        else:
            self._ctx.__exit__(type(exc), exc, exc.__traceback__)

    def __enter__(self) -> OverlayVideo:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(exc)


def contact_sheet(
    tiles: dict[tuple[str, int], np.ndarray],
    cameras: Sequence[str],
    frames: Sequence[int],
    *,
    width: int = 240,
    notes: dict[tuple[str, int], str] | None = None,
    headers: dict[int, str] | None = None,
    crops: dict[str, tuple[int, int, int, int]] | None = None,
) -> np.ndarray:
    """Tile thumbnails: one row per camera, one column per frame.

    Parameters
    ----------
    tiles : dict
        ``(camera, frame) -> (H, W, 3) uint8`` RGB overlays; missing pairs stay dark.
    cameras : sequence of str
        Row order.
    frames : sequence of int
        Column order.
    width : int
        Thumbnail width in pixels (height keeps each image's aspect ratio; rows use the tallest).
    notes : dict, optional
        ``(camera, frame) -> text`` written in each thumbnail's bottom-left corner.
    headers : dict, optional
        ``frame -> text`` column titles (default ``"frame N"``).
    crops : dict, optional
        ``camera -> (u0, v0, u1, v1)`` region of its images to show (see ``crop_box``).

    Returns
    -------
    (H', W', 3) uint8
        RGB sheet with camera names on the left and frame numbers on top.
    """
    if not tiles:
        raise ValueError("tiles: no overlay images for the contact sheet")

    def thumb(cam: str, img: np.ndarray) -> np.ndarray:
        if crops and cam in crops:
            u0, v0, u1, v1 = crops[cam]
            img = img[v0:v1, u0:u1]
        size = (width, max(1, round(img.shape[0] * width / img.shape[1])))
        shrink = img.shape[1] > width
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    thumbs = {k: thumb(k[0], v) for k, v in tiles.items()}
    th = max(t.shape[0] for t in thumbs.values())
    left, top, gap = 90, 28, 4
    sheet = np.full((top + len(cameras) * (th + gap), left + len(frames) * (width + gap), 3), 24, np.uint8)
    for j, frame in enumerate(frames):
        _label(
            sheet,
            (headers or {}).get(frame, f"frame {frame}"),
            (left + j * (width + gap) + 6, 20),
            0.5,
        )
    for i, cam in enumerate(cameras):
        y = top + i * (th + gap)
        _label(sheet, cam, (6, y + th // 2), 0.5)
        for j, frame in enumerate(frames):
            t = thumbs.get((cam, frame))
            if t is None:
                continue
            x = left + j * (width + gap)
            sheet[y : y + t.shape[0], x : x + width] = t
            if notes and (cam, frame) in notes:
                _label(sheet, notes[(cam, frame)], (x + 4, y + t.shape[0] - 8), 0.45)
    return sheet
