"""Temporal smoothing of the tracked output: which filter, on the frames' own results.

Reads the unsmoothed output that ``bench_realmotion.py`` saved for its ``no_temporal_smoothing``
variant (``--work``: ``<run>_no_temporal_smoothing.npz`` and its records), and scores filters
of it against the truth and the run's silhouettes, no tracking re-run: the frames' own result
(none), the shipped ``track.temporal.smooth_by_speed`` (a Gaussian-weighted local quadratic:
sigma 2.5 frames (0.1 s at 25 fps) for the change along each frame's surface, half of it for
the change along its normals, the window halved for a vertex moving 2 m/s) and its alternatives: a fixed window
(``smooth_along_surface``), all three components alike (``smooth_in_time``), other sigmas,
the normal part kept as each frame had it. Sigmas are in frames.

Per filter: mean and worst-frame vertex error in % of height (frame-0 correspondence, as
``bench_realmotion``), jitter over the truth's, median silhouette error over every
``--every``-th frame and all cameras (|rendered XOR input| / |input|, input = the run's
silhouettes); how far the same filter moves the *true* trajectories (mm): what it would
cut of real motion; its CPU seconds per frame.

When ``--work`` holds no such output for the scene (or no scene), the scene and its recon run
are prepared (``bench_realmotion.prepare``) and the ``no_temporal_smoothing`` variant tracked
(``bench_realmotion.run_variant``) first, so this bench runs on its own.

Usage: ``python bench/bench_temporal.py [SOURCE] [--frames 60] [--work DIR] [--every 2] [--out J]``
(the scene arguments of ``bench_realmotion.py``: the built-in dancer, 60 frames, by default).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

import bench_realmotion as br  # noqa: E402
from common import headline, write_result  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    br.scene_arguments(ap)
    ap.add_argument("--every", type=int, default=2, help="silhouette error on every k-th frame")
    ap.add_argument("--out")
    args = ap.parse_args()
    from mvtrack.eval.geometry import jitter
    from mvtrack.track import build_reference
    from mvtrack.track.temporal import smooth_along_surface, smooth_by_speed, smooth_in_time

    from mvtrack.config import load_config

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    scene, run = br.prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    saved, records = work / f"{run.name}_no_temporal_smoothing.npz", \
        work / f"{run.name}_no_temporal_smoothing_records.json"
    if not (saved.is_file() and records.is_file()):
        print(f"no {saved.name} in {work}: tracking bench_realmotion's no_temporal_smoothing variant", file=sys.stderr)
        br.run_variant("no_temporal_smoothing", str(scene), str(run), False, str(work))
    frames, obs, hulls, truth, _, _ = br.load_run(scene, run)
    saved = np.load(saved)
    recs = json.loads(records.read_text())
    raw, faces = np.asarray(saved["vertices"], dtype=np.float64), np.asarray(saved["faces"], dtype=np.int64)
    valid = np.array([r["status"] == "ok" for r in recs])
    cfg = load_config(preset="default")
    ref, meta = build_reference(cfg.sequence, frames, hull=lambda t: hulls[t], points=lambda t: obs[t])
    assert len(ref.vertices) == raw.shape[1], "the reference differs from the saved run's"
    k0 = frames.index(meta["frame"])
    _, index = cKDTree(truth[k0]).query(ref.vertices)
    true = truth[:, index]
    height = float(np.ptp(truth[k0][:, 2]))
    sub = list(range(0, len(frames), args.every))
    fps = br.scene_fps(scene)
    filters = {
        "none (each frame's own result)": lambda x: x,
        "along the surface, sigma 2": lambda x: smooth_along_surface(x, faces, 2.0, valid=valid),
        "along the surface, sigma 1": lambda x: smooth_along_surface(x, faces, 1.0, valid=valid),
        "along the surface, sigma 3": lambda x: smooth_along_surface(x, faces, 3.0, valid=valid),
        "along sigma 2 + normal sigma 0.7": lambda x: smooth_along_surface(x, faces, 2.0, normal_sigma=0.7,
                                                                            valid=valid),
        "along sigma 2 + normal sigma 1": lambda x: smooth_along_surface(x, faces, 2.0, normal_sigma=1.0,
                                                                          valid=valid),
        "along 2 + normal 1, window halved at 2 m/s": lambda x: smooth_by_speed(
            x, faces, 2.0, speed_scale=2.0 / fps, valid=valid),
        "along 2 + normal 1, window halved at 1 m/s": lambda x: smooth_by_speed(
            x, faces, 2.0, speed_scale=1.0 / fps, valid=valid),
        "along 2.5 + normal 1.25, window halved at 2 m/s (default)": lambda x: smooth_by_speed(
            x, faces, 2.5, speed_scale=2.0 / fps, valid=valid),
        "along sigma 3 + normal sigma 1.5": lambda x: smooth_along_surface(x, faces, 3.0, normal_sigma=1.5,
                                                                            valid=valid),
        "all components, sigma 2": lambda x: smooth_in_time(x, 2.0, valid=valid),
        "all components, sigma 1": lambda x: smooth_in_time(x, 1.0, valid=valid),
    }
    rows = []
    for name, f in filters.items():
        c0 = time.process_time()
        out = f(raw)
        cpu = (time.process_time() - c0) / len(raw)
        err = np.linalg.norm(out - true, axis=2).mean(axis=1)
        j = jitter(out, truth, index)
        sil = br.silhouette_errors(scene, run, [frames[i] for i in sub], out[sub], faces)
        moved = np.linalg.norm(f(true) - true, axis=2).mean()
        rows.append({"filter": name, "vertex_error_mean_pct_height": round(100 * float(err.mean()) / height, 3),
                     "worst_frame_pct_height": round(100 * float(err.max()) / height, 3),
                     "jitter_ratio_to_truth": round(float(j.tracked.mean() / j.truth.mean()), 3),
                     "silhouette_error_median_pct": round(100 * float(np.nanmedian(sil)), 2),
                     "truth_moved_mm": round(1000 * float(moved), 2), "cpu_s_per_frame": round(cpu, 4)})
        print(rows[-1], file=sys.stderr, flush=True)
    result = {"source": args.source, "frames": args.frames, "degrade": args.degrade,
              "segmentation": args.segmentation, "silhouettes_every": args.every,
              "input": f"{run.name}_no_temporal_smoothing.npz (bench_realmotion)",
              "code": subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                                     capture_output=True, text=True).stdout.strip(),
              "filters": rows}
    by = {r["filter"]: r for r in rows}

    def row(name, method):
        r = by[name]
        return {"method": method, "value": r["jitter_ratio_to_truth"],
                "silhouette_error_median_pct": r["silhouette_error_median_pct"],
                "vertex_error_mean_pct_height": r["vertex_error_mean_pct_height"]}

    result["headline"] = headline(
        f"temporal smoothing of the tracked output ({Path(args.source).stem}, {args.frames} frames, exact silhouettes)",
        "jitter / truth's (silhouette error median %, vertex error % of height beside)",
        [row("along 2.5 + normal 1.25, window halved at 2 m/s (default)",
             "along the surface 2.5 frames, normals 1.25, halved at 2 m/s (default)"),
         row("along sigma 2 + normal sigma 1", "along 2, normals 1, fixed window")],
        [row("none (each frame's own result)", "none (control)"),
         row("all components, sigma 2", "all components 2 frames")])
    write_result(result, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
