"""track.pipeline: frame t's surface detail in a worker thread during frame t+1's fit gives the
sequential step's output to the bit; a worker's error is raised in the caller, frame named."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import trimesh
from mvtrack.track import Reference, SequenceTracker, TrackConfig
from mvtrack.track.pipeline import FramePipeline

from tests.track.synth import sample_points

CENTRE = np.array([0.0, 0.0, 1.0])
N = 7


def _scene():
    """A sphere that slides 2 cm a frame and stretches along x by up to 10%; each frame's hull
    is that shape at a finer tessellation (the detail has a few mm to close), frame 3 has no
    observations (a held frame)."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    h = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    hv, hf = np.asarray(h.vertices), np.asarray(h.faces, dtype=np.int64)

    def shape(x, t):
        return x * [1.0 + 0.015 * t, 1.0, 1.0] + CENTRE + [0.02 * t, 0.0, 0.0]

    obs = [None if t == 3 else sample_points(shape(v, t), f, 3000, noise=0.001, seed=t) for t in range(N)]
    hulls = [(shape(hv, t), hf) for t in range(N)]
    return Reference(v + CENTRE, f), obs, hulls


def _tracker(ref, start):
    return SequenceTracker(ref, range(N), start=start, track=TrackConfig(max_iters=15))


def _sequential(ref, obs, hulls, start):
    st = _tracker(ref, start)
    outs, states = [], []
    for t in st.order:
        p, n = obs[t] if obs[t] is not None else (None, None)
        outs.append(st.step(p, n, frame=t, hull=hulls[t]))
        states.append(st.state.to_arrays())
    return outs, states


def _pipelined(ref, obs, hulls, start, threads):
    st = _tracker(ref, start)
    outs, states, where = [], [], set()

    def done(out, state):
        outs.append(out)
        states.append(state.to_arrays())
        where.add(threading.current_thread() is threading.main_thread())

    with FramePipeline(st, done, threads=threads) as pipe:
        for t in st.order:
            p, n = obs[t] if obs[t] is not None else (None, None)
            pipe.step(p, n, frame=t, hull=hulls[t])
    return outs, states, where


@pytest.mark.parametrize("start", [0, 4, N - 1])  # from the first frame; mid-sequence (backward pass);
# the last (the backward pass starts right after the reference frame, whose detail is in flight)
def test_threaded_and_sequential_paths_give_identical_frames_and_states(start):
    ref, obs, hulls = _scene()
    seq_outs, seq_states = _sequential(ref, obs, hulls, start)
    for threads in (1, 2):
        outs, states, where = _pipelined(ref, obs, hulls, start, threads)
        assert where == {threads == 1}  # done ran in the worker thread only when threaded
        assert [o.frame for o in outs] == [o.frame for o in seq_outs]
        for a, b, sa, sb in zip(outs, seq_outs, states, seq_states):
            assert a.status is b.status
            assert np.array_equal(a.vertices, b.vertices)
            assert np.array_equal(a.motions.rotations, b.motions.rotations)
            assert a.record.get("detail", {}).keys() == b.record.get("detail", {}).keys()
            assert sorted(sa) == sorted(sb) and all(np.array_equal(sa[k], sb[k]) for k in sa)
    # control: the detail moved the output (so its threading was exercised), and the held frame held
    moved = [np.abs(o.vertices - o.em.vertices).max() for o in seq_outs if o.em is not None]
    assert min(moved) > 1e-3
    assert any(o.em is None for o in seq_outs)


def test_a_failing_worker_raises_in_the_caller_with_the_frame_named_and_stops_its_thread():
    ref, obs, hulls = _scene()
    st = _tracker(ref, 0)

    def done(out, state):
        if out.frame == 2:
            raise OSError("disk full")

    before = threading.active_count()
    with pytest.raises(OSError, match=r"^frame 2: disk full$"):
        with FramePipeline(st, done, threads=2) as pipe:
            for t in (0, 1, 2, 3, 4):
                p, n = obs[t] if obs[t] is not None else (None, None)
                pipe.step(p, n, frame=t, hull=hulls[t])
    assert threading.active_count() == before  # the worker thread is gone


def test_a_missing_hull_is_refused_before_the_state_moves():
    ref, obs, hulls = _scene()
    st = _tracker(ref, 0)
    with FramePipeline(st, lambda out, state: None, threads=2) as pipe:
        pipe.step(*obs[0], frame=0, hull=hulls[0])
        state = st.state
        with pytest.raises(ValueError, match="hull"):
            pipe.step(*obs[1], frame=1, hull=None)
        assert st.state is state
    with pytest.raises(ValueError, match="threads"):
        FramePipeline(st, lambda out, state: None, threads=3)


def test_the_track_stage_writes_the_same_files_with_one_thread_or_two(tmp_path):
    from mvtrack.recon.fileio import load_npz
    from mvtrack.recon.layout import RunLayout

    from mvtrack.track_stage import SequenceConfig, run_track_stage
    from tests.mvtrack.test_track_stage import _sphere_sequence, _write_recon

    verts, faces = _sphere_sequence(5)
    runs = {}
    for threads in (1, 2):
        lay = _write_recon(tmp_path / str(threads), verts, faces, skip=(), seed=3)
        out = run_track_stage(lay.root, TrackConfig(max_iters=15), SequenceConfig(reference_vertices=2000),
                              threads=threads, fps=25.0)
        assert all(r["status"] == "ok" and r["seconds"] > 0 for r in out["frames"].values())
        runs[threads] = RunLayout(lay.root)
    for t in range(5):
        a, b = load_npz(runs[1].track_state(t)), load_npz(runs[2].track_state(t))
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)
    a, b = load_npz(runs[1].sequence_npz), load_npz(runs[2].sequence_npz)
    assert np.array_equal(a["vertices"], b["vertices"])
    # the carved reference too: its first pass splits its queries with two threads (split_queries)
    from mvtrack.recon.meshio import read_mesh

    assert np.array_equal(read_mesh(runs[1].reference_mesh)[0], read_mesh(runs[2].reference_mesh)[0])


@pytest.mark.parametrize("threads", [1, 2])
def test_run_frames_resumes_from_saved_states_to_the_bit_and_times_every_tracked_frame(threads):
    """The track stage's loop as a library call: a run stopped after frame 3 and resumed gives
    the uninterrupted run's frames and states; resumed frames are recorded as skipped."""
    from mvtrack.track.pipeline import FrameInputs, run_frames

    ref, obs, hulls = _scene()

    def inputs(t):
        p, n = obs[t] if obs[t] is not None else (None, None)
        return FrameInputs(p, n, hull=hulls[t], record={"mine": t})

    def run(saved, resume=None):
        def save(out, state):
            saved[out.frame] = dict(state.to_arrays(), status=np.array(out.status.value), vertices=out.vertices)

        return run_frames(_tracker(ref, 0), inputs, save, resume=resume, threads=threads)

    full: dict[int, dict] = {}
    records = run(full)
    assert list(records) == list(range(N))
    assert all(r["seconds"] > 0 and r["mine"] == t for t, r in records.items())
    assert records[3]["status"] == "no_data" and records[2]["status"] == "ok"
    part = {t: full[t] for t in range(4)}  # frames 0-3 complete, the rest to redo
    again = run(part, resume=lambda t: part.get(t) if t < 4 else None)
    assert [again[t]["status"] for t in range(4)] == ["skipped"] * 4 and again[3]["was"] == "no_data"
    for t in range(4, N):
        assert sorted(part[t]) == sorted(full[t]) and all(np.array_equal(part[t][k], full[t][k]) for k in full[t])
    # control: the frames after the resume moved (a resumed state that were ignored would differ)
    assert np.abs(full[N - 1]["vertices"] - full[4]["vertices"]).max() > 0.02
