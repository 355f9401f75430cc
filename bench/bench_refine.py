"""Benchmark of the silhouette refinement (track.refine) on the synthetic dancer.

Setup: the dancer truth, 8 ring cameras at 640x480 framing the scene volume, exact silhouettes
(recon.raster.silhouette of the truth). Observations for EM: the truth sampled to 10k points with
2 mm noise (as bench_track). The reference is the truth's frame 0 (same vertex order, so the
vertex error is the distance to the same truth vertex). Two sequences are tracked: EM alone, and
EM followed by refinement in every frame, the refined motions seeding the next frame. Silhouette
errors are measured with the exact rasteriser against the truth masks.

Controls (what the refinement's silhouette number must beat to say the tracker did something):
the reference left unmoved (frame 0's mesh against every frame's masks), and the unmoved
reference refined in every frame (``refine_silhouettes`` from the rest pose, the same config):
the silhouette fit the refinement reaches without any tracking. ``--no-controls`` skips the
second (it costs as much as the refinement itself).

Usage: ``python bench/bench_refine.py [--frames 30] [--width 640 --height 480]``; prints one
JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvtrack.data_synth.rigs import ring_rig  # noqa: E402
from mvtrack.data_synth.scenes import make_scene  # noqa: E402
from mvtrack.recon.raster import rasterize, silhouette  # noqa: E402
from mvtrack.track import Reference, Tracker  # noqa: E402
from mvtrack.track.refine import RefineConfig, refine_silhouettes  # noqa: E402

from tests.track.synth import sample_points  # noqa: E402


def face_ids(camera, vertices, faces):
    return rasterize(camera, vertices, faces).face


def sil_errors(cameras, vertices, faces, masks):
    return [float(np.count_nonzero(silhouette(c, vertices, faces) ^ m) / np.count_nonzero(m))
            for c, m in zip(cameras, masks)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-controls", action="store_true", help="skip the unmoved reference + refinement control")
    args = ap.parse_args()
    t_start = time.perf_counter()
    scene = make_scene("dancer", n_frames=args.frames, seed=0)
    cameras = ring_rig(8, width=args.width, height=args.height, volume=scene.volume)
    tracker = Tracker(Reference(scene.vertices[0], scene.faces))
    cfg = RefineConfig(enabled=True)
    em_motions = ref_motions = None
    rows = []
    for t in range(args.frames):
        truth = scene.vertices[t]
        masks = [silhouette(c, truth, scene.faces) for c in cameras]
        pts, nrm = sample_points(truth, scene.faces, 10000, noise=0.002, seed=t)
        em = tracker.track_frame(pts, nrm, em_motions)  # EM alone
        em_motions = em.motions
        seeded = tracker.track_frame(pts, nrm, ref_motions)  # EM of the refined sequence
        t0 = time.perf_counter()
        res = refine_silhouettes(tracker, seeded.motions, cameras, masks, rasterize=face_ids, config=cfg)
        seconds = time.perf_counter() - t0
        ref_motions = res.motions if cfg.seed_next_frame else seeded.motions
        e_em = sil_errors(cameras, em.vertices, scene.faces, masks)
        e_before = sil_errors(cameras, seeded.vertices, scene.faces, masks)
        e_after = sil_errors(cameras, res.vertices, scene.faces, masks)

        def v(x, truth=truth):
            return float(np.linalg.norm(x - truth, axis=1).mean())

        control = {"sil_median_unmoved": float(np.median(sil_errors(cameras, scene.vertices[0], scene.faces, masks))),
                   "vertex_mm_unmoved": 1000 * v(scene.vertices[0])}
        if not args.no_controls:
            still = refine_silhouettes(tracker, tracker.rest_motions(), cameras, masks, rasterize=face_ids, config=cfg)
            e_still = sil_errors(cameras, still.vertices, scene.faces, masks)
            control["sil_median_unmoved_refined"] = float(np.median(e_still))
            control["vertex_mm_unmoved_refined"] = 1000 * v(still.vertices)

        rows.append({"frame": t, "refine_s": round(seconds, 3), "iterations": res.iterations,
                     "sil_median_em": float(np.median(e_em)),
                     "sil_median_before": float(np.median(e_before)),
                     "sil_median_after": float(np.median(e_after)),
                     "vertex_mm_em": 1000 * v(em.vertices),
                     "vertex_mm_before": 1000 * v(seeded.vertices),
                     "vertex_mm_after": 1000 * v(res.vertices), **control})
    col = lambda k: np.array([r[k] for r in rows])  # noqa: E731
    h = scene.height

    def row(name, sil, vert):
        return {"sequence": name, "sil_err_median": round(float(np.median(col(sil))), 4),
                "vertex_err_mean_mm": round(float(col(vert).mean()), 2),
                "vertex_err_pct_height": round(float(col(vert).mean()) / (10 * h), 3)}

    controls = [row("control: reference left unmoved", "sil_median_unmoved", "vertex_mm_unmoved")]
    if not args.no_controls:
        controls.append(row("control: unmoved reference + refinement", "sil_median_unmoved_refined",
                            "vertex_mm_unmoved_refined"))
    table = [row("EM only", "sil_median_em", "vertex_mm_em"),
             row("EM (refined seeding), before refinement", "sil_median_before", "vertex_mm_before"),
             row("EM + refinement", "sil_median_after", "vertex_mm_after")]
    out = {
        "setup": f"dancer, {args.frames} frames, 8 cameras {args.width}x{args.height}, exact masks, "
                 "EM on 10k points (2 mm noise), refinement seeds the next frame",
        "refine_s_per_frame_mean": round(float(col("refine_s").mean()), 3),
        "table": table + controls,
        "headline": {"what": f"silhouette refinement, dancer {args.frames} frames, exact masks",
                     "metric": "median silhouette error, % (vertex error, % of height)",
                     "rows": [{"method": f"ours, {r['sequence']} ({r['vertex_err_pct_height']}%)",
                               "value": round(100 * r["sil_err_median"], 2),
                               **({"s_per_frame": round(float(col("refine_s").mean()), 3)}
                                  if r["sequence"] == "EM + refinement" else {})} for r in table],
                     "controls": [{"method": f"{r['sequence'][9:]} ({r['vertex_err_pct_height']}%)",
                                   "value": round(100 * r["sil_err_median"], 2)} for r in controls]},
        "lower_in_every_frame": bool(np.all(col("sil_median_after") < col("sil_median_before"))),
        "meets_sil_target_1.5pct": bool(np.median(col("sil_median_after")) <= 0.015),
        "vertex_not_worse_than_em_only": bool(col("vertex_mm_after").mean() <= col("vertex_mm_em").mean()),
        "beats_unmoved_refined": (None if args.no_controls else bool(
            np.median(col("sil_median_after")) < np.median(col("sil_median_unmoved_refined")))),
        "frames": rows,
        "bench_wall_seconds": round(time.perf_counter() - t_start, 1),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
