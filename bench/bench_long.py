"""Long sequences: memory stays flat over frames through recon + track (issue 8, item 5).

A synthetic dancer of N frames (default 1000) at a small size (4 cameras, 160x120, 48^3 grid,
3000 points, a 1500-vertex reference) runs through ``mvtrack run --stages recon,track`` in
this process (``workers=1``), and the resident set size is sampled after every tracked frame.
Reports peak RSS, RSS at 10% and at the end of tracking, and the least-squares slope of RSS per
100 frames (flat memory: slope near 0). Prints one JSON object.

Usage: ``python bench/bench_long.py [--frames 1000] [--keep DIR]``

``--retrack N --keep DIR [--out JSON]``: no pipeline; the first N frames of a kept run
(``DIR/scene``, ``DIR/run``) tracked again by ``bench_realmotion``'s tracking code (the default
config, as the track stage does), with the vertex error against the scene's truth and, for every
hard frame, its record and error: the hard-frame policy on a sparse rig (docs/tracking.md, "Real
motion").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--keep", help="work directory to keep (default: a temporary one)")
    ap.add_argument("--retrack", type=int, metavar="N", help="track the first N frames of the run kept in --keep again")
    ap.add_argument("--out", help="JSON path of --retrack's result (also printed)")
    args = ap.parse_args()
    if args.retrack:
        if not args.keep:
            raise SystemExit("--retrack: give the kept run's directory with --keep")
        return retrack(Path(args.keep), args.retrack, args.out)

    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene
    from mvtrack.track.sequence import SequenceTracker

    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_long_"))
    samples: list[float] = []
    original = SequenceTracker.step  # the track stage's one call per frame

    def sampled(self, *a, **k):  # sample RSS once per tracked frame
        out = original(self, *a, **k)
        samples.append(rss_mb())
        return out

    SequenceTracker.step = sampled
    try:
        t0 = time.perf_counter()
        truth = make_scene("dancer", n_frames=args.frames, seed=0)
        rig = ring_rig(4, width=160, height=120, volume=truth.volume)
        write_scene(root / "scene", truth, rig, formats=("png",), seed=0, workers=2)
        t_synth = time.perf_counter() - t0
        del truth
        cfg = load_config(preset="fast")
        cfg = dataclasses.replace(cfg, carving=dataclasses.replace(cfg.carving, resolution=48),
                                  meshing=dataclasses.replace(cfg.meshing, n_points=3000),
                                  sequence=dataclasses.replace(cfg.sequence, reference_vertices=1500))
        rss_before = rss_mb()
        out = run_pipeline(root / "scene", root / "run", cfg, workers=1, stages=("recon", "track"))
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        s = np.asarray(samples)
        slope = float(np.polyfit(np.arange(len(s)), s, 1)[0] * 100) if len(s) > 2 else None
        statuses = [r["status"] for r in out["track"]["frames"].values()]
        result = {
            "frames": args.frames, "cameras": 4, "image": "160x120", "grid": 48,
            "synth_s": round(t_synth, 1),
            "recon_s_per_frame": round(out["seconds"]["recon"] / args.frames, 3),
            "track_s_per_frame": round(out["seconds"]["track"] / args.frames, 3),
            "rss_before_pipeline_mb": round(rss_before, 1),
            "rss_at_10pct_of_tracking_mb": round(float(s[len(s) // 10]), 1) if len(s) else None,
            "rss_end_of_tracking_mb": round(float(s[-1]), 1) if len(s) else None,
            "rss_slope_mb_per_100_frames": round(slope, 3) if slope is not None else None,
            "peak_rss_mb": round(peak, 1),
            "track_status_counts": {k: statuses.count(k) for k in sorted(set(statuses))},
        }
        print(json.dumps(result, indent=2))
    finally:
        SequenceTracker.step = original
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


def retrack(root: Path, n: int, out: str | None) -> None:
    import os
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_realmotion as br
    from common import code_version

    load0 = os.getloadavg()[0]
    scene, run = root / "scene", root / "run"
    frames, obs, hulls, truth, _, bounds = br.load_run(scene, run)
    frames, truth = frames[:n], truth[:n]
    c0, w0 = time.process_time(), time.perf_counter()
    ref, meta, final, _, recs, secs = br.track(frames, obs, hulls, bounds, (), br.scene_fps(scene), run=run)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    m = br.metrics(ref, meta, final, recs, secs, truth, frames)
    per = m["per_frame_error_pct_height"]
    hard = [i for i, r in enumerate(recs) if "recovery" in r or r.get("reason")]
    result = {"what": "bench_long's kept run, first frames tracked again (bench_realmotion.track, default config)",
              "run": str(run), "code": code_version(), "load_average_1min_at_start": round(load0, 2),
              "load_average_1min_at_end": round(os.getloadavg()[0], 2),
              "track_cpu_s_per_frame": round(cpu / len(frames), 3), "wall_s": round(wall, 1),
              **m,
              "hard_frames": [{"frame": int(frames[i]), "status": recs[i]["status"],
                               "error_pct_height": per[i], **{k: recs[i][k] for k in ("start", "recovery", "reason",
                                                                                      "first_attempt") if k in recs[i]}}
                              for i in hard]}
    text = json.dumps(result, indent=1, default=str)
    if out:
        Path(out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
