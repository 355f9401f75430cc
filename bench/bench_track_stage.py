"""CPU and wall seconds of the whole track stage (`mvtrack track`), per part: the EM, the
surface detail, the temporal smoothing, the file reads and the writes (issue 15's target: track
stage end to end <= 0.5 s/frame, 5k-vertex reference, 10k-vertex hulls, 2 cores).

The scene and recon run are ``bench_realmotion``'s (same arguments, same ``--work``, reused);
the recon run's ``recon/`` and ``run.json`` are copied to a temporary run directory and
``mvtrack track RUN -q`` runs there in this process with the default configs, once per entry
of ``--threads`` (``run_track_stage``'s: 2, frame t's surface detail and writes in a worker
thread during frame t+1's EM, which also answers half of the EM's k-d tree queries and
distance gathers when idle, ``track.pipeline``; 1, all in one thread), its functions wrapped by
counters of the calling thread's CPU time (``time.thread_time``) and of wall time:
(the stage's loop is ``track.run_frames``; the counters wrap what it calls)
``SequenceTracker._begin`` and ``_finish`` (the EM with recovery, then the output mesh; the
detail's share is ``_surface_detail``; the anchored EM's share of ``_begin`` is
``_anchored``, ``anchored_em_s``, and the appearance rows', ``_anchor_rows``, ``anchors_s``),
``SequenceTracker.smoothed``, ``build_reference`` (what it calls counted there only), the
stage's mesh/point/state reads and its writes (the per-frame state ``.npz`` and mesh ``.ply``,
then the smoothed meshes, ``sequence.npz``, ``.pc2``, ``.glb``). ``em_s`` is ``_begin`` plus
``_finish`` without the detail and the rows, plus ``em_in_worker_s``: the worker thread's CPU outside
``_finish`` and the writes (the EM's halves it answered). ``total_s`` is the process's CPU
(every thread); everything of it not in a part (configs, run.json, logging, imports) is
``other_s``. Wall seconds per part are those of the thread that ran it (the parts overlap).

Wall seconds depend on the machine's load (quoted beside them: the 1-minute load average at
the start, the end, and its mean and max over the frames). ``critical_path_s_per_frame`` is what
two idle cores would take by the threads' CPU alone: the process's CPU less, between the ends
of two frames' fits, the shorter of the two threads' CPU (which run side by side); with one
thread, the process's CPU. It leaves out waits for the GIL and for each other.
With both thread counts run, ``identical_output`` says whether every frame's saved state (its
vertices, motions, carried state) and ``sequence.npz`` are equal to the bit.

Usage: ``python bench/bench_track_stage.py [SOURCE] [--frames 60] [--degrade shadows=0.5]
[--segmentation given] [--work DIR] [--threads 1,2] [--keep DIR] [--same-as DIR] [--config F]``; prints one JSON
object. ``--keep DIR`` keeps the runs' folders there (``DIR/threadsN/RUN``); ``--same-as DIR``
compares every run's frames, as ``identical_output`` does, with those of a run kept before
(``DIR/threads1/RUN``, e.g. by the code before an optimisation): ``identical_to_kept`` (``run_all
--only bench_track_stage`` stores it in bench/out/bench_track_stage.json). Without arguments:
the built-in dancer, 60 frames, as ``bench_realmotion``'s default. The top-level
``cpu_s_per_frame`` / ``wall_s_per_frame`` are those of the last ``--threads`` entry.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_realmotion import prepare, scene_arguments  # noqa: E402

from bench.common import code_version  # noqa: E402

PARTS = {"writes": ("save_npz", "write_mesh", "write_pc2", "write_glb"),
         "reads": ("read_points", "read_mesh", "load_npz")}


def _worker_cpu() -> float:
    """CPU seconds so far of the pipeline's worker thread (0 before it exists)."""
    for t in threading.enumerate():
        if t.name.startswith("mvtrack-detail") and t.ident is not None:
            return time.clock_gettime(time.pthread_getcpuclockid(t.ident))
    return 0.0


def timed_stage(run: Path, threads: int, config: str | None = None) -> dict:
    """Run ``mvtrack track run -q`` in this process with ``threads``; seconds of each part (see
    the module doc)."""
    from mvtrack.track.pipeline import FramePipeline
    from mvtrack.track.sequence import SequenceTracker

    import mvtrack.stages as stages
    import mvtrack.track_stage as stage
    from mvtrack.cli import main

    cpu: dict[str, float] = {}
    wall: dict[str, float] = {}
    lock = threading.Lock()
    marks: list[tuple[float, float]] = []  # at the end of each _begin: both threads' CPU so far
    loads: list[float] = []
    worker_total = [0.0]

    in_reference = [False]  # the reference's first pass steps a tracker too: counted once, there

    def wrap(owner, name: str, key: str) -> None:
        f = getattr(owner, name)

        @functools.wraps(f)
        def counted(*args, **kwargs):
            if in_reference[0]:
                return f(*args, **kwargs)
            c0, w0 = time.thread_time(), time.perf_counter()
            in_reference[0] = key == "reference"
            try:
                return f(*args, **kwargs)
            finally:
                in_reference[0] = False
                c, w = time.thread_time() - c0, time.perf_counter() - w0
                with lock:
                    cpu[key] = cpu.get(key, 0.0) + c
                    wall[key] = wall.get(key, 0.0) + w
                    if threading.current_thread() is not threading.main_thread():
                        cpu[f"worker_{key}"] = cpu.get(f"worker_{key}", 0.0) + c
                if key == "begin":
                    marks.append((time.thread_time(), _worker_cpu()))
                    loads.append(os.getloadavg()[0])

        setattr(owner, name, counted)

    def close(self):  # the worker's CPU once its last frame is done, before it stops
        self.flush()
        worker_total[0] = _worker_cpu()
        return real_close(self)

    real_close = FramePipeline.close
    saved = {(owner, name): getattr(owner, name) for owner, name in
             [(stage, n) for names in PARTS.values() for n in names]
             + [(SequenceTracker, n) for n in ("_begin", "_finish", "_surface_detail", "smoothed", "_anchor_rows",
                                                "_anchored")]
             + [(stage, "build_reference"), (stages, "run_track_stage"), (FramePipeline, "close")]}
    try:
        for key, names in PARTS.items():
            for name in names:
                wrap(stage, name, key)
        wrap(SequenceTracker, "_begin", "begin")
        wrap(SequenceTracker, "_finish", "finish")
        wrap(SequenceTracker, "_surface_detail", "detail")
        wrap(SequenceTracker, "smoothed", "smoothing")
        wrap(SequenceTracker, "_anchor_rows", "anchors")  # the appearance rows, within _begin
        wrap(SequenceTracker, "_anchored", "anchored_em")  # the anchors' EM, within _begin
        wrap(stage, "build_reference", "reference")
        FramePipeline.close = close
        stages.run_track_stage = functools.partial(stage.run_track_stage, threads=threads)
        load0 = os.getloadavg()[0]
        w0, c0 = time.perf_counter(), time.process_time()
        if main(["track", str(run), "-q", *(["--config", config] if config else [])]) != 0:
            raise SystemExit(f"mvtrack track {run} failed")
        cpu["total"], wall["total"] = time.process_time() - c0, time.perf_counter() - w0
        load1 = os.getloadavg()[0]
    finally:
        for (owner, name), f in saved.items():
            setattr(owner, name, f)
    # Between the ends of two frames' _begin, the calling thread reads and fits the later one
    # while the worker applies the earlier one's detail, writes it and answers query halves:
    # on two idle cores they overlap by the shorter of the two.
    overlap = sum(min(m1 - m0, w1 - w0) for (m0, w0), (m1, w1) in zip(marks[:-1], marks[1:]))
    # the worker's CPU outside _finish and the writes: the halves of the calling thread's work
    cpu["helper"] = max(0.0, worker_total[0] - cpu.get("worker_finish", 0.0) - cpu.get("worker_writes", 0.0))
    return {"cpu": cpu, "wall": wall, "critical_path": cpu["total"] - overlap,
            "load": {"start": round(load0, 2), "end": round(load1, 2),
                     "mean": round(sum(loads) / len(loads), 2), "max": round(max(loads), 2)}}


def _row(spent: dict, frames: int, threads: int) -> dict:
    cpu, wall = spent["cpu"], spent["wall"]

    def per(d, key):
        return round(d.get(key, 0.0) / frames, 4)

    def em(d, helper=0.0):  # the EM's CPU is also the halves of its queries the worker answered
        fits = d["begin"] + d.get("finish", 0.0) - d.get("detail", 0.0) - d.get("anchors", 0.0)
        return round((fits + helper) / frames, 4)

    listed = sum(cpu.get(k, 0.0) for k in ("begin", "finish", "smoothing", "reference", "reads", "writes", "helper"))
    parts = ("detail", "anchors", "anchored_em", "smoothing", "writes", "reads", "reference")
    return {
        "threads": threads,
        "cpu_s_per_frame": {"em_s": em(cpu, cpu["helper"]), "em_in_worker_s": per(cpu, "helper"),
                            **{f"{k}_s": per(cpu, k) for k in parts},
                            "other_s": round((cpu["total"] - listed) / frames, 4), "total_s": per(cpu, "total")},
        "wall_s_per_frame": {"em_s": em(wall), **{f"{k}_s": per(wall, k) for k in parts},
                             "total_s": per(wall, "total")},
        "critical_path_s_per_frame": round(spent["critical_path"] / frames, 4),
        "load_average_1min": spent["load"],
    }


def _same_output(a: Path, b: Path, frames: list[int]) -> bool:
    """Every frame's saved state and the sequence's vertices equal to the bit in runs a and b."""
    import numpy as np
    from mvtrack.recon.fileio import load_npz
    from mvtrack.recon.layout import RunLayout

    la, lb = RunLayout(a), RunLayout(b)
    for t in frames:
        x, y = load_npz(la.track_state(t)), load_npz(lb.track_state(t))
        if sorted(x) != sorted(y) or not all(np.array_equal(x[k], y[k]) for k in x):
            return False
    return bool(np.array_equal(load_npz(la.sequence_npz)["vertices"], load_npz(lb.sequence_npz)["vertices"]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scene_arguments(ap)
    ap.add_argument("--threads", default="1,2",
                    help="comma-separated thread counts of the track stage, each a separate run (1 or 2)")
    ap.add_argument("--keep", metavar="DIR", help="keep the runs' folders in DIR/threadsN/")
    ap.add_argument("--same-as", metavar="DIR", help="compare the frames with DIR/threads1/ (a --keep of before)")
    ap.add_argument("--config", help="a TOML over the default preset, as `mvtrack track --config` (e.g. "
                    "bench/configs/geometry_only.toml: the stage without the appearance anchors)")
    args = ap.parse_args()
    counts = [int(x) for x in args.threads.split(",")]
    if not counts or any(n not in (1, 2) for n in counts):
        raise SystemExit(f"--threads: expected 1 and/or 2, got {args.threads!r}")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    version = code_version()  # before the run: the code it imported, whatever is committed meanwhile
    scene, run = prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    rows, runs = {}, {}
    with tempfile.TemporaryDirectory(prefix="bench_track_stage_") as tmp:
        for n in counts:
            copy = Path(tmp) / f"threads{n}" / run.name
            copy.mkdir(parents=True)
            shutil.copytree(run / "recon", copy / "recon")
            shutil.copy2(run / "run.json", copy / "run.json")
            if (run / "silhouettes").is_dir():  # the appearance anchors read the run's masks
                os.symlink(run / "silhouettes", copy / "silhouettes")
            spent = timed_stage(copy, n, args.config)
            state = json.loads((copy / "run.json").read_text())["track"]
            frames = len(state["frames"])
            rows[f"threads_{n}"] = _row(spent, frames, n)
            runs[n] = copy
        identical = None
        if len(runs) > 1:
            from mvtrack.recon.layout import RunLayout

            frame_list = RunLayout(runs[counts[0]]).recon_frames()
            identical = all(_same_output(runs[counts[0]], runs[n], frame_list) for n in counts[1:])
        kept = None
        if args.same_as:
            from mvtrack.recon.layout import RunLayout

            before = Path(args.same_as) / "threads1" / run.name
            frame_list = RunLayout(before).recon_frames()
            kept = {f"threads_{n}": _same_output(before, runs[n], frame_list) for n in counts}
        if args.keep:
            for n in counts:
                dest = Path(args.keep) / f"threads{n}" / run.name
                if dest.exists():
                    shutil.rmtree(dest)
                shutil.copytree(runs[n], dest)
    last = rows[f"threads_{counts[-1]}"]
    result = {
        "source": args.source, "frames": args.frames, "degrade": args.degrade, "segmentation": args.segmentation,
        "scene": str(scene), "run": str(run), "code": version, "config": args.config and Path(args.config).read_text(),
        "reference_vertices": state["reference"]["vertices"], "patches": state["reference"]["patches"],
        "threads": counts[-1], "blas_threads": 1, "kdtree_openmp_threads": 1,
        "cpu_s_per_frame": last["cpu_s_per_frame"], "wall_s_per_frame": last["wall_s_per_frame"],
        "critical_path_s_per_frame": last["critical_path_s_per_frame"],
        "load_average_1min": last["load_average_1min"],
        "rows": rows, "identical_output": identical,
        **({"identical_to_kept": kept, "kept_run": args.same_as} if args.same_as else {}),
        "target_s_per_frame": 0.5,
    }
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
