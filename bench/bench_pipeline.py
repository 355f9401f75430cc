"""Full pipeline on the synthetic dancer: seconds per frame per stage and the error table.

The dancer (8 cameras on a ring, 640x480, 60 frames) is synthesised twice, clean and with floor
shadows, and each scene goes through ``recon -> track -> eval`` with the default preset and
segmentation from the videos and clean plates (``method = "plate"``). The visual hulls are
evaluated too (``--what recon``), so the table shows what tracking adds over per-frame hulls,
and so are two controls the tracked silhouette error must beat (``bench.common.control_runs``):
the reference mesh left unmoved, and the unmoved reference with the per-frame surface detail
onto each hull (what the output would be if the EM did nothing: the share of the silhouette
error the snap to the hull earns alone). Both controls reuse the run's recon and silhouettes;
their surface detail runs on ``--workers`` processes. Prints one JSON object with a ``headline``
record, wall and CPU seconds per stage and the load average.

BLAS threads: ``--blas-threads`` (default 1) is set before numpy loads, in this process and the
workers it spawns. With OpenBLAS's default (one thread per core) the surface detail's conjugate
gradients (``track/detail.py``: dot products of 15k-vectors) spend most of their time in thread
hand-offs: profiled (py-spy) on the loaded 2-core machine, 56% of this bench was the detail and
44% BLAS level-1 calls, and one frame's detail took 2.35 CPU s against 0.22 s with one thread.
``--blas-threads 0`` keeps the library's default (the product as shipped).

Usage: ``python bench/bench_pipeline.py [--frames 60] [--size 640x480] [--cameras 8] [--keep DIR]
[--workers 2] [--blas-threads 1]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.common import BLAS_THREADS_HELP, set_blas_threads  # noqa: E402


def _control(metrics: dict) -> dict:
    gt = metrics.get("ground_truth") or {}
    ve = gt.get("vertex_error_m") or {}
    return {"sil_error_median_pct": round(100 * metrics["silhouette"]["error"]["median"], 2),
            "vertex_error_mean_cm": round(100 * ve["mean"], 2) if ve else None}


def _row(name: str, out: dict, hull: dict, n_frames: int) -> dict:
    from mvtrack.summary import stage_timings

    t = stage_timings(out)
    sil, sil_h = out["eval"]["silhouette"]["error"], hull["silhouette"]["error"]
    gt = out["eval"].get("ground_truth") or {}
    ve = gt.get("vertex_error_m") or {}
    return {
        "scene": name, "frames": n_frames,
        "recon_s_per_frame": round(t["recon"]["s_per_frame"], 3),
        "track_s_per_frame": round(t["track"]["s_per_frame"], 3),
        "eval_s_per_frame": round(t["eval"]["s_per_frame"], 3),
        "hull_sil_error_median_pct": round(100 * sil_h["median"], 2),
        "tracked_sil_error_median_pct": round(100 * sil["median"], 2),
        "tracked_sil_error_p95_pct": round(100 * sil["p95"], 2),
        "vertex_error_mean_cm": round(100 * ve["mean"], 2) if ve else None,
        "vertex_error_p95_cm": round(100 * ve["p95"], 2) if ve else None,
        "vertex_error_mean_pct_height": round(100 * ve["mean"] / gt["subject_height_m"], 2) if ve else None,
        "flagged_frames": sum(r.get("status") in ("no_data", "diverged") for r in out["track"]["frames"].values()),
    }


def _cpu() -> float:
    """CPU seconds of this process and its finished children."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--keep", help="work directory to keep")
    ap.add_argument("--workers", type=int, default=2, help="processes of the recon stage and the controls")
    ap.add_argument("--blas-threads", type=int, default=1, help=BLAS_THREADS_HELP)
    args = ap.parse_args()
    blas = set_blas_threads(args.blas_threads)
    w, h = (int(x) for x in args.size.split("x"))

    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene
    from mvtrack.eval.evaluate import evaluate_run

    from bench.common import control_runs, headline
    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

    load_start = round(os.getloadavg()[0], 2)
    t_bench, c_bench = time.perf_counter(), _cpu()
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_pipeline_"))
    cfg = load_config(preset="default")
    cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, method="plate"),
                              eval=dataclasses.replace(cfg.eval, overlay_videos=False))
    truth = make_scene("dancer", n_frames=args.frames, seed=0)
    rig = ring_rig(args.cameras, width=w, height=h, volume=truth.volume)
    rows = []
    try:
        for name, degrade in (("dancer", None), ("dancer+shadows", "shadows=0.6")):
            scene, run = root / name / "scene", root / name / "run"
            t0 = time.perf_counter()
            write_scene(scene, truth, rig, degrade=degrade, formats=("mp4",), seed=0, workers=args.workers)
            t_synth = time.perf_counter() - t0
            out: dict = {"seconds": {}}
            cpu = {}
            for stage in ("recon", "track", "eval"):  # one stage a call: CPU seconds per stage
                c0 = _cpu()
                o = run_pipeline(scene, run, cfg, stages=(stage,), workers=args.workers)
                cpu[stage] = _cpu() - c0
                out[stage] = o[stage]
                out["seconds"].update(o["seconds"])
            hull = evaluate_run(run, scene=scene, what="recon", config=cfg.eval)
            row = _row(name, out, hull, args.frames)
            row.update({f"{k}_cpu_s_per_frame": round(v / args.frames, 3) for k, v in cpu.items()})
            row["synth_s"] = round(t_synth, 1)
            t0, c0 = time.perf_counter(), _cpu()
            ctl_cfg = dataclasses.replace(cfg.eval, surface_samples=1000)
            for key, d in control_runs(run, root / name / "controls", workers=args.workers).items():
                c = _control(evaluate_run(d, scene=scene, config=ctl_cfg))
                row[f"{key}_sil_error_median_pct"] = c["sil_error_median_pct"]
                row[f"{key}_vertex_error_mean_cm"] = c["vertex_error_mean_cm"]
            row["controls_wall_s"] = round(time.perf_counter() - t0, 1)
            row["controls_cpu_s"] = round(_cpu() - c0, 1)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    setup = (f"{args.cameras} cameras {w}x{h}, {args.frames} frames from frame 0, default preset, "
             "segmentation from videos + clean plates")
    h_rows, h_ctl = [], []
    for r in rows:
        h_rows.append({"method": f"ours, {r['scene']}", "value": r["tracked_sil_error_median_pct"],
                       "s_per_frame": round(r["recon_cpu_s_per_frame"] + r["track_cpu_s_per_frame"]
                                            + r["eval_cpu_s_per_frame"], 3),
                       "frames": f"0-{r['frames'] - 1}", "vertex_error_mean_cm": r["vertex_error_mean_cm"]})
        h_ctl += [{"method": f"hull, {r['scene']}", "value": r["hull_sil_error_median_pct"]},
                  {"method": f"reference left unmoved, {r['scene']}", "value": r["unmoved_sil_error_median_pct"],
                   "vertex_error_mean_cm": r["unmoved_vertex_error_mean_cm"]},
                  {"method": f"reference unmoved + surface detail, {r['scene']}",
                   "value": r["unmoved_detail_sil_error_median_pct"],
                   "vertex_error_mean_cm": r["unmoved_detail_vertex_error_mean_cm"]}]
    what = f"{setup}; CPU s/frame (the machine is shared)"
    print(json.dumps({"setup": setup, "workers": args.workers,
                      "blas_threads": blas,
                      "load_average_1min_at_start": load_start,
                      "load_average_1min_at_end": round(os.getloadavg()[0], 2),
                      "bench_wall_s": round(time.perf_counter() - t_bench, 1),
                      "bench_cpu_s": round(_cpu() - c_bench, 1),
                      "results": rows,
                      "headline": headline(what, "median silhouette error, %", h_rows, h_ctl)}, indent=2))


if __name__ == "__main__":
    main()
