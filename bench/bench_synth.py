"""Time writing the default synthetic dancer scene: 8 cameras, 640x480, 60 frames.

Measures, in a fresh temporary directory each run: the ground truth (``make_scene``, including
building the body mesh once), and ``write_scene`` (rendering, degradations, mp4 + png + masks +
gt meshes, all written atomically) with a process pool over cameras. Variants: no
degradations, and all of them at typical strengths. Target: total <= 60 s on 2 cores.

Usage: ``python bench/bench_synth.py [--workers 2] [--frames 60] [--quick]``. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.data_synth.writer import write_scene

DEGRADED = "shadows=0.6,occluders=0.25,mask_noise=0.3,mask_holes=0.5,calib_jitter=1,compression=0.3"
TARGET_S = 60.0


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--quick", action="store_true", help="10 frames, for a smoke run")
    args = ap.parse_args()
    frames = 10 if args.quick else args.frames

    t0 = time.perf_counter()
    truth = make_scene("dancer", n_frames=frames)
    t_truth = time.perf_counter() - t0
    cams = ring_rig(args.cameras, width=640, height=480, volume=truth.volume)
    rows = []
    for name, degrade in (("clean", ""), ("degraded", DEGRADED)):
        tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
        try:
            t1 = time.perf_counter()
            write_scene(tmp / "scene", truth, cams, degrade=degrade, formats=("mp4", "png"),
                        workers=args.workers)
            t_write = time.perf_counter() - t1
            rows.append({"variant": name, "degradations": degrade or "none",
                         "write_s": round(t_write, 2), "total_s": round(t_truth + t_write, 2),
                         "per_view_frame_ms": round(1000 * t_write / (frames * len(cams)), 1),
                         "output_mb": round(_size_mb(tmp / "scene"), 1),
                         "meets_target": bool(t_truth + t_write <= TARGET_S * frames / 60)})
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps({
        "benchmark": "synth",
        "scene": "dancer", "cameras": len(cams), "resolution": "640x480", "frames": frames,
        "vertices": int(truth.vertices.shape[1]), "workers": args.workers,
        "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "truth_s": round(t_truth, 2), "target_total_s": TARGET_S * frames / 60, "variants": rows,
    }, indent=2))


if __name__ == "__main__":
    main()
