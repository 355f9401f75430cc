"""track.SequenceTracker: state round trip, statuses, order, resume from a saved state."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.track import FrameStatus, Reference, SequenceState, SequenceTracker, TrackConfig
from mvtrack.track.detail import DetailConfig

from tests.track.synth import sample_points

CENTRE = np.array([0.0, 0.0, 1.0])
NO_DETAIL = DetailConfig(enabled=False)


def _sphere(radius=0.3, subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + CENTRE, np.asarray(s.faces, dtype=np.int64)


def _sliding(n=6, step=0.02):
    v, f = _sphere()
    truth = [v + [step * t, 0.0, 0.0] for t in range(n)]
    obs = [sample_points(x, f, 3000, noise=0.001, seed=t) for t, x in enumerate(truth)]
    return Reference(v, f), truth, obs


def test_state_round_trips_through_npz_without_pickle(tmp_path):
    ref, truth, obs = _sliding(3)
    st = SequenceTracker(ref, range(3), detail=NO_DETAIL)
    for t in st.order:
        st.step(*obs[t], frame=t)
    path = tmp_path / "state.npz"
    np.savez(path, **st.state.to_arrays())
    with np.load(path, allow_pickle=False) as z:
        back = SequenceState.from_arrays(z)
    a, b = st.state.to_arrays(), back.to_arrays()
    assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)


def test_steps_follow_the_data_and_report_typed_statuses():
    ref, truth, obs = _sliding(6)
    st = SequenceTracker(ref, range(6), track=TrackConfig(max_iters=20), detail=NO_DETAIL)
    outs = []
    for t in st.order:
        p, n = (None, None) if t == 3 else obs[t]  # frame 3: no observations
        outs.append(st.step(p, n, frame=t))
    assert [o.status for o in outs] == [FrameStatus.OK] * 3 + [FrameStatus.NO_DATA] + [FrameStatus.OK] * 2
    assert np.array_equal(outs[3].vertices, outs[2].vertices)  # held
    # the 2 cm steps followed within 8 mm: EM stops once patches move < 0.07 edges (3 mm here)
    # per iteration, so a few mm of lag remain; a held or wrong start pose is off by >= 2 cm
    for t in (0, 1, 2, 4, 5):
        assert np.linalg.norm(outs[t].vertices.mean(0) - truth[t].mean(0)) < 8e-3


def test_resuming_from_a_saved_state_gives_the_same_frames():
    ref, truth, obs = _sliding(5)
    full = SequenceTracker(ref, range(5), detail=NO_DETAIL)
    through = [full.step(*obs[t], frame=t).vertices for t in full.order]
    part = SequenceTracker(ref, range(5), detail=NO_DETAIL)
    for t in (0, 1, 2):
        part.step(*obs[t], frame=t)
    saved = part.state.to_arrays()
    resumed = SequenceTracker(ref, range(5), detail=NO_DETAIL)
    resumed.state = SequenceState.from_arrays(saved)
    for t in (3, 4):
        assert np.array_equal(resumed.step(*obs[t], frame=t).vertices, through[t])


def test_backward_pass_starts_from_the_reference_frame():
    ref, truth, obs = _sliding(5)
    st = SequenceTracker(Reference(truth[2], ref.faces), range(5), start=2, detail=NO_DETAIL)
    assert st.order == [2, 3, 4, 1, 0]
    outs = {t: st.step(*obs[t], frame=t) for t in st.order}
    for t in range(5):  # as above: 8 mm of lag at most, a wrong start pose is 2 cm off
        assert np.linalg.norm(outs[t].vertices.mean(0) - truth[t].mean(0)) < 8e-3


def test_bad_arguments_are_refused():
    ref, truth, obs = _sliding(2)
    with pytest.raises(ValueError, match="start"):
        SequenceTracker(ref, range(2), start=7)
    st = SequenceTracker(ref, range(2))
    with pytest.raises(ValueError, match="frame"):
        st.step(*obs[0], frame=9)
    with pytest.raises(ValueError, match="hull"):  # the detail is on by default: it needs the hull
        st.step(*obs[0], frame=0)


class _Source:
    """An anchor source that records what it is asked with and returns ``out``."""

    def __init__(self, out):
        self.out, self.seen = out, {}

    def rows(self, frame, vertices, origin):
        self.seen.update(frame=frame, vertices=vertices, origin=origin)
        return self.out


def test_synthesized_anchors_are_measured_at_the_frames_geometry_only_fit():
    """The source is asked by ``step`` once the geometry-only fit is done, with that fit's mesh:
    the twin without anchors gives the fit to compare to the bit (no rows: the anchored EM does
    not run). The frame moved 2 cm (``_sliding``): the mesh before the step is no stand-in. Its
    rows (``Anchors`` fields) are wrapped."""
    ref, truth, obs = _sliding(3)
    track = TrackConfig(appearance_weight=30.0)
    st, twin = (SequenceTracker(ref, range(3), detail=NO_DETAIL, track=tc) for tc in (track, TrackConfig()))
    for s in (st, twin):
        s.step(*obs[0], frame=0)
    src = _Source(None)
    before = st.state.held.copy()
    out = st.step(*obs[1], frame=1, anchors=st.anchors(src, 1))
    fit = twin.step(*obs[1], frame=1)
    assert np.array_equal(src.seen["vertices"], twin.tracker.vertices_of(fit.motions))
    assert np.array_equal(src.seen["origin"], twin.tracker.own_predictions(fit.motions))
    shift = (src.seen["vertices"] - before).mean(axis=0)
    assert abs(shift[0] - 0.02) < 0.005  # metres: the fit followed the 2 cm step (5 mm: its lag)
    assert out.record["appearance"]["rows"] == 0 and "anchors" not in out.record
    assert np.array_equal(out.vertices, fit.vertices)
    held, origin = st.state.held, st.tracker.own_predictions(st.state.motions)
    src.out = {"vertex": np.array([0, 5]), "origin": origin[[0, 5]], "jacobian": np.ones((2, 2, 3)),
               "target": np.zeros((2, 2)), "weight": np.ones(2)}
    anchors = st.anchors(src, 2)(held, origin)
    assert len(anchors) == 2 and np.array_equal(anchors.vertex, [0, 5]) and src.seen["frame"] == 2
