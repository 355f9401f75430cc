"""track.carving: the first pass's EM is capped at FIRST_PASS_MAX_ITERS iterations (its only
difference from the sequence's EM); a lower max_iters of the sequence is kept."""

from __future__ import annotations

import numpy as np
import trimesh
from mvtrack.track import Reference, TrackConfig
from mvtrack.track.carving import FIRST_PASS_MAX_ITERS, ReferenceCarver


def _reference():
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    return Reference(np.asarray(s.vertices) + [0.0, 0.0, 1.0], np.asarray(s.faces, dtype=np.int64))


def test_the_first_pass_caps_the_em_iterations_and_keeps_the_rest_of_the_config():
    ref = _reference()
    cfg = TrackConfig(max_iters=30, sigma_min=0.2)
    carver = ReferenceCarver(ref, range(4), track=cfg)
    used = carver.tracker.tracker.config
    assert used.max_iters == FIRST_PASS_MAX_ITERS == 10
    assert used.sigma_min == 0.2 and cfg.max_iters == 30  # the rest kept, the caller's config untouched
    assert ReferenceCarver(ref, range(4), track=TrackConfig(max_iters=5)).tracker.tracker.config.max_iters == 5
    # control: the sequence's own tracker (not the first pass) keeps its 30
    from mvtrack.track import SequenceTracker

    assert SequenceTracker(ref, range(4), track=cfg).tracker.config.max_iters == 30
