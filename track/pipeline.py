"""Two frames at once: frame t's surface detail (and the caller's writes) in a worker thread
while the calling thread fits frame t+1.

The next frame's fit reads the patch motions, the velocity and the test's window of the state,
none of which the surface detail changes: the detail only shapes the output mesh and the
displacements carried to the next frame's *detail* (``SequenceTracker``). So the track stage
overlaps them: ``FramePipeline.step(t+1)`` fits frame t+1 while the worker applies frame t's
detail and calls ``done(outcome, state)`` (the stage writes the frame's files there), then
joins the worker before frame t+1 commits its state, and hands frame t+1's detail to it.
Frames finish, and ``done`` runs, in order; the result is the sequential ``step``'s to the bit
(tests/track/test_pipeline.py). numpy, scipy and the k-d trees release the GIL in their heavy
calls, so the two threads share the two cores; one BLAS thread throughout (``step``'s reason).

With ``threads=1`` every frame runs ``SequenceTracker.step`` then ``done`` in the calling
thread. One worker thread at most; ``close`` (or leaving the ``with`` block) joins it, and an
error in the worker is raised in the calling thread, at its next ``step``, ``flush`` or
``close``, with the frame named.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
from mvtrack.track._kdtree import helper_thread, mark_helper_thread
from mvtrack.track.sequence import FrameOutcome, FrameStatus, SequenceState, SequenceTracker
from threadpoolctl import threadpool_limits

__all__ = ["FrameInputs", "FramePipeline", "run_frames", "split_queries"]

log = logging.getLogger(__name__)

Done = Callable[[FrameOutcome, SequenceState], None]


@contextlib.contextmanager
def _helper_pool(name: str):
    """One worker thread that, while idle, answers half of this thread's large k-d tree queries
    (``track._kdtree.helper_thread``), and one BLAS thread in both until the block ends
    (OpenBLAS's count is per process: one limit for the block, not per call; ``step``'s
    reason); the worker is joined on leaving."""
    pool = ThreadPoolExecutor(1, thread_name_prefix=name, initializer=mark_helper_thread)
    try:
        with threadpool_limits(limits=1, user_api="blas"), helper_thread(pool):
            yield pool
    finally:
        pool.shutdown(wait=True)


@contextlib.contextmanager
def split_queries(threads: int = 2):
    """Within the block, large k-d tree queries (and the E-step's sort and gathers) send half
    their rows to one helper thread when ``threads == 2``: for work with no detail to overlap,
    the reference carving's first pass (``build_reference``). The same arrays to the bit
    (``track._kdtree.in_halves``); the thread is joined on leaving the block."""
    if threads not in (1, 2):
        raise ValueError(f"threads: expected 1 or 2, got {threads!r}")
    if threads == 1:
        yield
        return
    with _helper_pool("mvtrack-query"):
        yield


def _named(exc: BaseException, frame: int) -> BaseException:
    """``exc`` again, its message prefixed with the frame (the type kept when it can be)."""
    msg = f"frame {frame}: {exc}"
    try:
        new = type(exc)(msg)
    except Exception:  # an exception type that does not take one message
        new = RuntimeError(f"frame {frame}: {type(exc).__name__}: {exc}")
    return new


class FramePipeline:
    """Steps a ``SequenceTracker`` with frame t's surface detail and ``done`` overlapping frame
    t+1's fit (see the module doc).

    Parameters
    ----------
    tracker : SequenceTracker
    done : callable
        ``done(outcome, state)`` once per frame, in order: the frame's ``FrameOutcome`` and the
        ``SequenceState`` after it (what a resumed run starts the next frame from). In the worker
        thread when ``threads`` is 2: it must not touch ``tracker``.
    threads : int
        2 (the detail and ``done`` in one worker thread) or 1 (all in the calling thread).

    Use as a context manager (or call ``close``); before reading or replacing ``tracker.state``
    between steps, call ``flush``.
    """

    def __init__(self, tracker: SequenceTracker, done: Done, *, threads: int = 2) -> None:
        if threads not in (1, 2):
            raise ValueError(f"threads: expected 1 or 2, got {threads!r}")
        self.tracker, self.done, self.threads = tracker, done, threads
        self._pending: tuple[int, Future] | None = None
        self._context = contextlib.ExitStack()  # what close undoes (joins the worker)
        # the worker runs frame t's detail and, when idle, half of the caller's large queries
        self._pool = self._context.enter_context(_helper_pool("mvtrack-detail")) if threads == 2 else None

    def __enter__(self) -> FramePipeline:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if exc is None:
            self.close()
            return
        try:  # leaving on an error: still join the worker, but the caller's error is the one raised
            self.close()
        except Exception:
            pass

    def step(self, points, normals, *, frame: int, hull=None, silhouettes=None, anchors=None) -> None:
        """Track the next frame (``SequenceTracker.step``'s arguments); its outcome goes to ``done``."""
        if self._pool is None:
            out = self.tracker.step(points, normals, frame=frame, hull=hull, silhouettes=silhouettes,
                                    anchors=anchors)
            self.done(out, self.tracker.state)
            return
        seqt = self.tracker
        if frame not in seqt.frames:
            raise ValueError(f"frame: {frame} is not one of the sequence's frames")
        begun = seqt._begin(points, normals, frame, hull, silhouettes, anchors, wait=self.flush)
        self._pending = (frame, self._pool.submit(self._finish, begun))

    def _finish(self, begun) -> None:
        self.done(self.tracker._finish(begun), begun.state)

    def flush(self) -> None:
        """Wait for the frame in the worker; its error, if any, raised here with the frame named."""
        if self._pending is None:
            return
        frame, future = self._pending
        self._pending = None
        exc = future.exception()
        if exc is not None:
            raise _named(exc, frame) from exc

    def close(self) -> None:
        """``flush``, then stop the worker thread."""
        try:
            self.flush()
        finally:
            self._context.close()


@dataclasses.dataclass
class FrameInputs:
    """One frame's inputs to ``SequenceTracker.step`` (``run_frames``'s ``inputs``).

    Attributes
    ----------
    points, normals : (M, 3) float64 or None
    hull, silhouettes, anchors : optional
        As ``SequenceTracker.step`` takes them.
    record : dict
        Extra entries of the frame's record (e.g. the appearance anchors' ``{"appearance": ...}``).
    """

    points: np.ndarray | None
    normals: np.ndarray | None
    hull: object = None
    silhouettes: object = None
    anchors: object = None
    record: dict = dataclasses.field(default_factory=dict)


def run_frames(tracker: SequenceTracker, inputs: Callable[[int], FrameInputs], save: Done, *,
               resume: Callable[[int], dict | None] | None = None, threads: int = 2,
               progress: Callable | None = None) -> dict[int, dict]:
    """Track every frame of ``tracker.order``, resuming the frames already saved: the track
    stage's loop (``mvtrack track`` is this with files behind the callables).

    Parameters
    ----------
    tracker : SequenceTracker
    inputs : callable
        ``inputs(t) -> FrameInputs``: frame t's observations (called when t is tracked, in the
        calling thread, in ``tracker.order``).
    save : callable
        ``save(outcome, state)`` once per tracked frame, in order (``FramePipeline``'s ``done``:
        in the worker thread when ``threads`` is 2; it must not touch ``tracker``).
    resume : callable, optional
        ``resume(t)`` -> the arrays a frame's ``save`` kept (``SequenceState.to_arrays()``'s
        entries among them, plus ``status``), or None when t is to be tracked. A frame given
        arrays is not tracked: the tracker's state becomes the one after it.
    threads : int
        ``FramePipeline``'s (1 or 2).
    progress : callable, optional
        ``progress(iterable, total=, desc=)`` returning a tqdm-like bar (``set_postfix`` used).

    Returns
    -------
    dict
        Per frame (ascending): the outcome's ``record`` with ``status`` and ``seconds`` (since
        the frame started or the frame before it was saved, whichever is later: frames overlap
        in the pipeline, so the frames' seconds add up to the loop's), the ``inputs``'
        ``record``; for a resumed frame ``{"status": "skipped", "was": status}``.
    """
    records: dict[int, dict] = {}
    extra: dict[int, dict] = {}
    started: dict[int, float] = {}
    finished = [0.0]  # when the last frame was saved
    bar = progress(tracker.order, total=len(tracker.order), desc="track") if progress else tracker.order

    def done(out: FrameOutcome, state: SequenceState) -> None:  # the worker thread when pipelined
        save(out, state)
        now = time.perf_counter()
        t = out.frame
        rec = dict(out.record, status=out.status.value, seconds=round(now - max(started.pop(t), finished[0]), 4))
        finished[0] = now
        rec.update(extra.pop(t, {}))
        records[t] = rec
        if out.status is not FrameStatus.OK:
            log.warning("frame %d: %s (%s); holding the last good pose", t, out.status.value,
                        rec.get("reason", "no observations"))
        if hasattr(bar, "set_postfix") and "sigma" in rec:
            bar.set_postfix(sigma=f"{1000 * rec['sigma']:.1f}mm", iters=rec["iterations"], status=rec["status"])

    with FramePipeline(tracker, done, threads=threads) as pipe:
        for t in bar:
            saved = resume(t) if resume is not None else None
            if saved is not None:
                pipe.flush()
                tracker.state = SequenceState.from_arrays(saved)
                records[t] = {"status": "skipped", "was": str(np.asarray(saved["status"]).item())}
                continue
            started[t] = time.perf_counter()
            frame = inputs(t)
            if frame.record:
                extra[t] = dict(frame.record)
            pipe.step(frame.points, frame.normals, frame=t, hull=frame.hull, silhouettes=frame.silhouettes,
                      anchors=frame.anchors)
    return dict(sorted(records.items()))
