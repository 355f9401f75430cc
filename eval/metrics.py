"""The evaluation's results as types, and their one JSON writer (``metrics.json``).

Per frame: a ``FrameSeries`` is one ground-truth measure over the evaluated frames (a value per
frame, or per frame and vertex); ``SilhouetteTable`` (``eval.silhouette``) holds the per
(frame, camera) scores. Per sequence: ``GroundTruthMetrics`` and ``SequenceMetrics``. Their
JSON form (docs/formats.md) is derived here from the fields, so a new per-frame measure is its
computation (one more ``FrameSeries``) and its plot; nothing else names it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mvtrack.eval.geometry import Jitter
from mvtrack.eval.silhouette import SilhouetteTable
from mvtrack.eval.stats import summary
from mvtrack.recon.fileio import write_json

__all__ = ["FrameSeries", "GroundTruthMetrics", "SequenceMetrics", "write_metrics"]


@dataclass(frozen=True)
class FrameSeries:
    """One measure against the ground truth, per evaluated frame.

    Its JSON entries in ``ground_truth`` (metres): ``<name>_m`` (summary over every value),
    ``<name>_frac_height`` (the same over the values divided by the subject's height, when
    ``relative``), ``per_frame_<name>_m`` (``per_frame_mean_<name>_m`` for per-vertex values:
    the mean over vertices, when ``per_frame``) and ``worst_<worst>_frame`` (the frame of the
    largest per-frame value, when ``worst`` names it).

    Attributes
    ----------
    name : str
        ``vertex_error``, ``surface_distance``, ``hausdorff``, ...
    values : (T,) or (T, V) float64
        Metres; NaN where undefined.
    relative : bool
    per_frame : bool
    worst : str, optional
    """

    name: str
    values: np.ndarray
    relative: bool = True
    per_frame: bool = True
    worst: str | None = None

    @property
    def frame_values(self) -> np.ndarray:
        """(T,) float64: the values, or their mean over vertices."""
        v = np.asarray(self.values, dtype=np.float64)
        return v.mean(axis=1) if v.ndim == 2 else v

    def to_json(self, frames: list[int], height: float, percentile: float) -> dict[str, Any]:
        v = np.asarray(self.values, dtype=np.float64)
        out: dict[str, Any] = {f"{self.name}_m": summary(v, percentile=percentile)}
        if self.relative:
            out[f"{self.name}_frac_height"] = summary(v / height, percentile=percentile)
        per = self.frame_values
        if self.per_frame:
            out[f"per_frame_{'mean_' if v.ndim == 2 else ''}{self.name}_m"] = per.tolist()
        if self.worst:
            t = int(np.argmax(per))
            out[f"worst_{self.worst}_frame"] = {"frame": frames[t], "mean_m": float(per[t])}
        return out


@dataclass(frozen=True)
class GroundTruthMetrics:
    """Every measure of a mesh sequence against the scene's ground truth.

    Attributes
    ----------
    subject_height_m : float
        The truth's frame-0 vertical extent (relative errors divide by it).
    correspondence : str
        How tracked vertices map to truth vertices, or why they do not (topology changes).
    series : tuple of FrameSeries
        In report order.
    jitter : Jitter, optional
        With a vertex correspondence over three or more consecutive frames.
    """

    subject_height_m: float
    correspondence: str
    series: tuple[FrameSeries, ...] = ()
    jitter: Jitter | None = None

    def get(self, name: str) -> FrameSeries | None:
        return next((s for s in self.series if s.name == name), None)

    def to_json(self, frames: list[int], percentile: float) -> dict[str, Any]:
        out: dict[str, Any] = {"subject_height_m": self.subject_height_m, "correspondence": self.correspondence}
        for s in self.series:
            out.update(s.to_json(frames, self.subject_height_m, percentile))
        if self.get("vertex_error") is not None:  # jitter is defined per corresponding vertex
            j = self.jitter
            out["jitter"] = None if j is None else {
                "unit": "m per frame^2",
                "tracked_mean": float(j.tracked.mean()),
                "truth_mean": float(j.truth.mean()),
                "excess_mean": float(j.excess.mean()),
                "per_frame_tracked": j.tracked.tolist(),
                "per_frame_truth": j.truth.tolist(),
                "per_frame_excess": j.excess.tolist(),
            }
        return out


@dataclass
class SequenceMetrics:
    """What ``mvtrack eval`` measured on one mesh sequence of a run (``metrics.json``).

    Attributes
    ----------
    what : str
        Which meshes (``track``, ``track_em``, ``recon``, ``gt``).
    run, scene, mesh_dir, mask_source : str
    frames : list of int
        The evaluated frames.
    config : dict
        The ``EvalConfig`` as JSON.
    silhouette : SilhouetteTable
    ground_truth : GroundTruthMetrics, optional
    flagged_frames : list of dict
        ``eval.io.flagged_frames``.
    outputs : dict
        The files written, relative to the output folder.
    seconds : float
    """

    what: str
    run: str
    scene: str
    mesh_dir: str
    mask_source: str
    frames: list[int]
    config: dict[str, Any]
    silhouette: SilhouetteTable
    ground_truth: GroundTruthMetrics | None = None
    flagged_frames: list[dict] = field(default_factory=list)
    outputs: dict[str, Any] = field(default_factory=dict)
    seconds: float | None = None

    @property
    def percentile(self) -> float:
        return float(self.config["percentile"])

    def silhouette_summary(self) -> dict[str, Any]:
        sil = self.silhouette.summary(percentile=self.percentile)
        sil["fp_px"] = summary(self.silhouette.fp_px, percentile=self.percentile)
        sil["fn_px"] = summary(self.silhouette.fn_px, percentile=self.percentile)
        return sil

    def to_json(self) -> dict[str, Any]:
        """The content of ``metrics.json`` (docs/formats.md)."""
        gt = self.ground_truth
        out = {
            "what": self.what,
            "run": self.run,
            "scene": self.scene,
            "mesh_dir": self.mesh_dir,
            "mask_source": self.mask_source,
            "n_frames": len(self.frames),
            "frames": [self.frames[0], self.frames[-1]],
            "cameras": list(self.silhouette.cameras),
            "config": self.config,
            "silhouette": self.silhouette_summary(),
            "ground_truth": None if gt is None else gt.to_json(self.frames, self.percentile),
            "flagged_frames": self.flagged_frames,
            "outputs": self.outputs,
        }
        if self.seconds is not None:
            out["seconds"] = self.seconds
        return out


def write_metrics(path: str | Path, metrics: SequenceMetrics) -> dict[str, Any]:
    """Write ``metrics.json`` atomically; returns what was written."""
    data = metrics.to_json()
    write_json(path, data)
    return data
