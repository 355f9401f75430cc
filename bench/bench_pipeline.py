"""Full pipeline on the synthetic dancer: seconds per frame per stage and the error table.

The dancer (8 cameras on a ring, 640x480, 60 frames) is synthesised twice, clean and with floor
shadows, and each scene goes through ``recon -> track -> eval`` with the default preset and
segmentation from the videos and clean plates (``method = "plate"``). The visual hulls are
evaluated too (``--what recon``), so the table shows what tracking adds over per-frame hulls,
and so are two controls the tracked silhouette error must beat (``bench.common.control_runs``):
the reference mesh left unmoved, and the unmoved reference with the per-frame surface detail
onto each hull (what the output would be if the EM did nothing: the share of the silhouette
error the snap to the hull earns alone). Prints one JSON object with a ``headline`` record.

Usage: ``python bench/bench_pipeline.py [--frames 60] [--size 640x480] [--cameras 8] [--keep DIR]``
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--keep", help="work directory to keep")
    args = ap.parse_args()
    w, h = (int(x) for x in args.size.split("x"))

    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene
    from mvtrack.eval.evaluate import evaluate_run

    from bench.common import control_runs, headline
    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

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
            write_scene(scene, truth, rig, degrade=degrade, formats=("mp4",), seed=0, workers=2)
            t_synth = time.perf_counter() - t0
            out = run_pipeline(scene, run, cfg)
            hull = evaluate_run(run, scene=scene, what="recon", config=cfg.eval)
            row = _row(name, out, hull, args.frames)
            row["synth_s"] = round(t_synth, 1)
            ctl_cfg = dataclasses.replace(cfg.eval, surface_samples=1000)
            for key, d in control_runs(run, root / name / "controls").items():
                c = _control(evaluate_run(d, scene=scene, config=ctl_cfg))
                row[f"{key}_sil_error_median_pct"] = c["sil_error_median_pct"]
                row[f"{key}_vertex_error_mean_cm"] = c["vertex_error_mean_cm"]
            rows.append(row)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    setup = (f"{args.cameras} cameras {w}x{h}, {args.frames} frames, default preset, "
             "segmentation from videos + clean plates")
    h_rows, h_ctl = [], []
    for r in rows:
        h_rows.append({"method": f"ours, {r['scene']}", "value": r["tracked_sil_error_median_pct"],
                       "s_per_frame": round(r["recon_s_per_frame"] + r["track_s_per_frame"] + r["eval_s_per_frame"], 3),
                       "frames": f"0-{r['frames'] - 1}", "vertex_error_mean_cm": r["vertex_error_mean_cm"]})
        h_ctl += [{"method": f"hull, {r['scene']}", "value": r["hull_sil_error_median_pct"]},
                  {"method": f"reference left unmoved, {r['scene']}", "value": r["unmoved_sil_error_median_pct"],
                   "vertex_error_mean_cm": r["unmoved_vertex_error_mean_cm"]},
                  {"method": f"reference unmoved + surface detail, {r['scene']}",
                   "value": r["unmoved_detail_sil_error_median_pct"],
                   "vertex_error_mean_cm": r["unmoved_detail_vertex_error_mean_cm"]}]
    print(json.dumps({"setup": setup, "results": rows,
                      "headline": headline(setup, "median silhouette error, %", h_rows, h_ctl)}, indent=2))


if __name__ == "__main__":
    main()
