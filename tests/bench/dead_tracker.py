"""A pytest plugin that kills the tracker, to show the end-to-end tests catch it (issue 19 part 1).

Not a test module (pytest collects ``test_*.py`` only); load it into a run of the end-to-end
tests with ``-p``::

    MVTRACK_DEAD_TRACKER=em .venv/bin/python -m pytest -p tests.bench.dead_tracker \\
        tests/mvtrack/test_pipeline_smoke.py tests/mvtrack/test_hard_frames.py

``MVTRACK_DEAD_TRACKER`` says how the tracker is dead:

- ``em``: every EM fit (the plain one, each recovery attempt and the appearance anchors'
  refinement) returns the rest pose, the reference's own patch motions; everything after the
  EM runs as shipped, the per-frame surface detail onto each frame's hull included (what the
  product outputs when the EM does nothing);
- ``output``: every frame's output mesh is the reference mesh, unmoved (no detail);
- unset or ``off``: the plugin changes nothing (the tests then pass).

With either dead tracker the accuracy tests (``test_tracking_beats_the_unmoved_reference``,
``test_empty_silhouettes_are_flagged_not_fatal``) must fail on their control margins, while the
tests of what the pipeline writes (exports, resume, config) still pass: the margins, not the
plumbing, are what catches a tracker that follows nothing. ``tests/bench/test_dead_tracker.py``
runs this.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

MODES = ("em", "output")


def _mode() -> str | None:
    mode = os.environ.get("MVTRACK_DEAD_TRACKER", "off")
    if mode == "off":
        return None
    if mode not in MODES:
        raise ValueError(f"MVTRACK_DEAD_TRACKER={mode!r}: one of {MODES} or 'off'")
    return mode


def kill_tracker(mode: str) -> None:
    """Patch ``SequenceTracker`` in place (this process) so that it tracks nothing."""
    from mvtrack.geometry import vertex_normals
    from mvtrack.track.sequence import SequenceTracker

    if mode == "em":
        em = SequenceTracker._em

        def rest_em(self, points, normals, start, sigma0=None, coarse=False):
            res = em(self, points, normals, start, sigma0, coarse)  # its quality figures kept
            rest = self.tracker.rest_motions()
            v = self.tracker.vertices_of(rest)
            return dataclasses.replace(res, motions=rest, vertices=v, normals=vertex_normals(v, self.reference.faces))

        def no_refinement(self, points, normals, tree, geometry, quality, anchors):
            return geometry, {}  # the anchors' EM, dead too: the frame keeps the (rest) geometry fit

        SequenceTracker._em = rest_em
        SequenceTracker._anchored = no_refinement
    else:
        finish = SequenceTracker._finish  # the output mesh of a step (threaded or not)

        def rest_output(self, *args, **kwargs):
            out = finish(self, *args, **kwargs)
            return dataclasses.replace(out, vertices=np.array(self.reference.vertices, dtype=np.float64))

        SequenceTracker._finish = rest_output


def pytest_configure(config) -> None:
    mode = _mode()
    if mode is not None:
        kill_tracker(mode)
