"""Carving the reference by a first tracking pass (shape from silhouette across time).

Frame 0's visual hull carries phantom volume: concavities no camera sees into and webbing
between limbs close to the body. Once the limbs have moved, other frames' hulls carve that
volume away. A first pass tracks the hull reference through the sequence (the EM alone, at most
``FIRST_PASS_MAX_ITERS`` iterations: no surface detail, no refinement, no smoothing); every
tracked vertex that lies outside a frame's hull is in space that frame's cameras saw empty.
``track.reference.carve_reference`` turns those distances, relative to their patch's (a lagging
limb leaves the hull as a whole), into an inward move of the reference (per vertex the 75th
percentile over the frames, smoothed over the mesh), and the sequence is tracked again from the
carved reference (Cheung, Baker, Kanade 2003 align the hulls of a rigid or articulated body over
time; here the tracker is the alignment). Measured in docs/tracking.md ("Carving the
reference by a first pass").

``ReferenceCarver`` is the first pass, one frame at a time like ``SequenceTracker`` (its
``state`` can be saved and restored, so the track stage resumes it), and ``carved`` the result.
Pure arrays.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from mvtrack.track.config import TrackConfig
from mvtrack.track.detail import DetailConfig
from mvtrack.track.mesh import Reference
from mvtrack.track.reference import carve_reference, outside_distances
from mvtrack.track.refine import RefineConfig

__all__ = ["CARVE_QUANTILE", "FIRST_PASS_MAX_ITERS", "ReferenceCarver"]

CARVE_QUANTILE = 75.0  # percentile of a vertex's (patch-relative) outside distances over the
# frames; docs/tracking.md, "Carving the reference by a first pass"
FIRST_PASS_MAX_ITERS = 10  # the first pass's EM iterations per attempt at most (the sequence's
# max_iters when lower): the carving needs each vertex's distances, not the last millimetre of
# the fit: crane 175 tracked from its carving 2.050% of height against 2.053 at 30, first pass
# 0.41 CPU s/frame against 0.71 (docs/tracking.md, same section)


class ReferenceCarver:
    """The first pass over a sequence and the carved reference it gives.

    Parameters
    ----------
    reference : Reference
        The uncarved reference (frame ``start``'s hull, decimated).
    frames : sequence of int
        Every frame of the sequence, ascending.
    start : int
        The reference frame.
    track : TrackConfig, optional
        The sequence's EM; the first pass runs at most ``FIRST_PASS_MAX_ITERS`` iterations.
    sequence : SequenceConfig, optional
        Its hard-frame policy applies to the first pass too (temporal smoothing does not: the
        first pass's own per-frame results are used).
    bounds : ((3,), (3,)) float64, optional
        The scene's box (``Tracker``).

    Attributes
    ----------
    tracker : SequenceTracker
        The first pass (its ``state`` is what a resumed first pass restores).
    order : list of int
        The order frames are given to ``step``.
    """

    def __init__(self, reference: Reference, frames: Sequence[int], *, start: int | None = None,
                 track: TrackConfig | None = None, sequence=None,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        from mvtrack.track.sequence import SequenceTracker

        self.reference = reference
        track = track or TrackConfig()
        track = dataclasses.replace(track, max_iters=min(track.max_iters, FIRST_PASS_MAX_ITERS))
        self.tracker = SequenceTracker(reference, frames, start=start, track=track, sequence=sequence,
                                       refine=RefineConfig(enabled=False),
                                       detail=DetailConfig(enabled=False), bounds=bounds)
        self.order = self.tracker.order

    def step(self, points: np.ndarray | None, normals: np.ndarray | None, *, frame: int) -> np.ndarray:
        """Track ``frame`` (the next of ``order``) and return its row of ``carved``'s input.

        Parameters
        ----------
        points, normals : (M, 3) float64 or None
            The frame's observed hull points and outward normals (None: no observations).
        frame : int

        Returns
        -------
        (V,) float64
            Signed distance of each tracked vertex to the frame's hull surface, positive
            outside; NaN for a frame without data or not tracked ``ok`` (a held pose says
            nothing about this frame's hull).
        """
        from mvtrack.track.sequence import FrameStatus

        out = self.tracker.step(points, normals, frame=frame)
        if out.status is not FrameStatus.OK:
            return np.full(len(self.reference.vertices), np.nan)
        return outside_distances(self.tracker.tracker.vertices_of(out.motions), points, normals)

    def carved(self, outside: np.ndarray, *, quantile: float = CARVE_QUANTILE) -> tuple[Reference, dict]:
        """The carved reference from the rows ``step`` returned (any order).

        Parameters
        ----------
        outside : (T, V) float64
        quantile : float

        Returns
        -------
        reference : Reference
            Same faces, vertices moved inward.
        record : dict
            ``quantile``, ``frames`` (rows with data), mean / max depth (m) and the share of
            vertices moved more than 1 cm.
        """
        v, depth = carve_reference(self.reference.vertices, self.reference.faces, outside,
                                   groups=self.tracker.tracker.patches.labels, quantile=quantile)
        rows = int(np.isfinite(np.asarray(outside, dtype=np.float64)).any(axis=1).sum())
        return Reference(v, self.reference.faces), {
            "quantile": quantile, "frames": rows, "depth_mean_m": round(float(depth.mean()), 5),
            "depth_max_m": round(float(depth.max()), 5),
            "moved_over_1cm": round(float(np.mean(depth > 0.01)), 4)}

