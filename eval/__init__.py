"""Silhouette reprojection error, ground-truth metrics, plots and the report.

On arrays: ``frame_scores`` (one frame's mesh against every camera's input silhouette),
``SilhouetteTable``, and against a ground truth ``vertex_correspondence``, ``vertex_errors``,
``surface_distance``, ``jitter``. On a run directory: ``evaluate_run`` writes every output and
returns ``metrics.json``'s content (``SequenceMetrics.to_json``).
"""

from mvtrack.eval.config import EvalConfig
from mvtrack.eval.evaluate import evaluate_run
from mvtrack.eval.geometry import (
    Jitter,
    SurfaceDistance,
    jitter,
    subject_height,
    surface_distance,
    vertex_correspondence,
    vertex_errors,
)
from mvtrack.eval.metrics import FrameSeries, GroundTruthMetrics, SequenceMetrics
from mvtrack.eval.silhouette import MaskScore, SilhouetteTable, compare_masks, frame_scores

__all__ = [
    "EvalConfig",
    "evaluate_run",
    "MaskScore",
    "SilhouetteTable",
    "compare_masks",
    "frame_scores",
    "subject_height",
    "vertex_correspondence",
    "vertex_errors",
    "SurfaceDistance",
    "surface_distance",
    "Jitter",
    "jitter",
    "FrameSeries",
    "GroundTruthMetrics",
    "SequenceMetrics",
]
