"""Silhouette reprojection error: a mesh rendered through the input cameras vs the input masks.

The measure of the paper's Fig. 7 and 8, per camera and frame::

    error = |rendered XOR input| / |input|      (a fraction; the plots show it in %)

with the false positives (rendered, not in the input) and false negatives (input, not rendered)
counted separately, and IoU = |rendered AND input| / |rendered OR input|. Rendering is
``recon.raster`` (pixel centres inside projected triangles, distortion included), so the same
mesh and camera always give the same pixels as the masks data_synth renders.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array
from mvtrack.eval.stats import summary
from mvtrack.recon.camera import Camera
from mvtrack.recon.raster import silhouette

__all__ = ["MaskScore", "SilhouetteTable", "compare_masks", "frame_scores"]


@dataclass(frozen=True)
class MaskScore:
    """Agreement of one rendered silhouette with one input silhouette.

    Attributes
    ----------
    error : float
        ``(fp_px + fn_px) / input_px``; NaN when the input silhouette is empty (undefined).
    fp_px : int
        Pixels rendered but not in the input (false positives).
    fn_px : int
        Pixels in the input but not rendered (false negatives).
    iou : float
        Intersection over union; 1.0 when both silhouettes are empty.
    input_px : int
        Pixels of the input silhouette.
    rendered_px : int
        Pixels of the rendered silhouette.
    """

    error: float
    fp_px: int
    fn_px: int
    iou: float
    input_px: int
    rendered_px: int


def compare_masks(rendered: np.ndarray, observed: np.ndarray, *, where: str = "mask") -> MaskScore:
    """Score a rendered silhouette against an input silhouette.

    Parameters
    ----------
    rendered : (H, W) bool
        The mesh's silhouette.
    observed : (H, W) bool
        The input silhouette (what the camera saw).
    where : str
        Names the camera/frame in error messages.

    Returns
    -------
    MaskScore
    """
    r = check_array(rendered, f"{where}: rendered", shape=(None, None), dtype=bool)
    o = check_array(observed, f"{where}: input mask", shape=r.shape, dtype=bool)
    inter = int(np.count_nonzero(r & o))
    n_r = int(np.count_nonzero(r))
    n_o = int(np.count_nonzero(o))
    fp, fn = n_r - inter, n_o - inter
    union = n_r + n_o - inter
    return MaskScore(
        error=(fp + fn) / n_o if n_o else float("nan"),
        fp_px=fp,
        fn_px=fn,
        iou=inter / union if union else 1.0,
        input_px=n_o,
        rendered_px=n_r,
    )


def frame_scores(
    cameras: Sequence[Camera],
    vertices: np.ndarray,
    faces: np.ndarray,
    masks: Sequence[np.ndarray],
    *,
    frame: int | None = None,
) -> list[MaskScore]:
    """Score one frame's mesh against the input silhouettes of every camera.

    Parameters
    ----------
    cameras : sequence of C Camera
    vertices : (V, 3) float64
        Mesh vertices in world metres.
    faces : (F, 3) int64
    masks : sequence of C (H, W) bool
        Input silhouettes, ``masks[c]`` of ``cameras[c]``'s image size.
    frame : int, optional
        Only for error messages.

    Returns
    -------
    list of C MaskScore
    """
    if len(masks) != len(cameras):
        raise ValueError(f"masks: expected {len(cameras)} (one per camera), got {len(masks)}")
    tag = "" if frame is None else f"frame {frame}, "
    out = []
    for cam, mask in zip(cameras, masks, strict=True):
        m = np.asarray(mask)
        if m.shape != (cam.height, cam.width):
            raise ValueError(
                f"{tag}camera {cam.name!r}: input mask is {m.shape[1]}x{m.shape[0]}, "
                f"camera image is {cam.width}x{cam.height}"
            )
        out.append(compare_masks(silhouette(cam, vertices, faces), m, where=f"{tag}camera {cam.name!r}"))
    return out


@dataclass(frozen=True)
class SilhouetteTable:
    """Scores of a sequence: T frames by C cameras.

    Attributes
    ----------
    frames : (T,) int64
        Frame numbers.
    cameras : tuple of C str
        Camera names.
    error, iou : (T, C) float64
        As ``MaskScore`` (error NaN where the input silhouette is empty).
    fp_px, fn_px, input_px : (T, C) int64
    """

    frames: np.ndarray
    cameras: tuple[str, ...]
    error: np.ndarray
    iou: np.ndarray
    fp_px: np.ndarray
    fn_px: np.ndarray
    input_px: np.ndarray

    @classmethod
    def from_scores(
        cls, frames: Sequence[int], cameras: Sequence[str], scores: Sequence[Sequence[MaskScore]]
    ) -> SilhouetteTable:
        """Build from ``scores[t][c]`` (T lists of C scores)."""
        frames = check_array(list(frames), "frames", shape=(None,), dtype=np.int64)
        if len(scores) != frames.size or any(len(row) != len(cameras) for row in scores):
            raise ValueError(f"scores: expected {frames.size} rows of {len(cameras)} cameras")
        if frames.size == 0:
            raise ValueError("scores: no frames to tabulate")

        def col(attr, dtype):
            return np.array([[getattr(s, attr) for s in row] for row in scores], dtype=dtype)

        return cls(
            frames,
            tuple(cameras),
            col("error", np.float64),
            col("iou", np.float64),
            col("fp_px", np.int64),
            col("fn_px", np.int64),
            col("input_px", np.int64),
        )

    def rows(self):
        """Yield ``(frame, camera, error, fp_px, fn_px, iou)`` in frame-major order."""
        for t, frame in enumerate(self.frames):
            for c, name in enumerate(self.cameras):
                yield (
                    int(frame),
                    name,
                    float(self.error[t, c]),
                    int(self.fp_px[t, c]),
                    int(self.fn_px[t, c]),
                    float(self.iou[t, c]),
                )

    def _camera_summary(self, c: int, percentile: float) -> dict:
        col = self.error[:, c]
        out = summary(col, percentile=percentile)
        out["worst_frame"] = int(self.frames[np.nanargmax(col)]) if np.any(np.isfinite(col)) else None
        return out

    def summary(self, *, percentile: float = 95.0) -> dict:
        """Statistics over all (frame, camera) pairs, per camera, and the worst pair.

        Returns
        -------
        dict
            ``error`` and ``iou``: ``eval.stats.summary`` over every pair; ``per_camera``:
            the error summary of each camera with its ``worst_frame``; ``per_frame_mean``:
            the mean error over cameras of each frame (a list, T); ``worst``:
            ``{"frame", "camera", "error"}`` of the largest error; ``undefined``: the
            (frame, camera) pairs whose input silhouette is empty.
        """
        err = self.error
        out = {
            "error": summary(err, percentile=percentile),
            "iou": summary(self.iou, percentile=percentile),
            "per_camera": {name: self._camera_summary(c, percentile) for c, name in enumerate(self.cameras)},
            "undefined": [
                {"frame": int(self.frames[t]), "camera": self.cameras[c]}
                for t, c in zip(*np.nonzero(~np.isfinite(err)), strict=True)
            ],
        }
        with np.errstate(invalid="ignore"):
            out["per_frame_mean"] = [None if not np.any(np.isfinite(r)) else float(np.nanmean(r)) for r in err]
        if np.any(np.isfinite(err)):
            t, c = np.unravel_index(np.nanargmax(err), err.shape)
            out["worst"] = {
                "frame": int(self.frames[t]),
                "camera": self.cameras[c],
                "error": float(err[t, c]),
            }
        else:
            out["worst"] = None
        return out
