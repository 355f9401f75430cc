"""Colour from the videos (recon/colour.py) against the renderer's known texture, and export costs.

The synthetic dancer (60 frames from frame 0, 8 ring cameras at 640x480, the product's default
rig) is rendered by data_synth over a grey plate; the per-vertex colour of the truth mesh is
computed from those images exactly as ``mvtrack export`` does for a tracked mesh, and compared
with what the renderer painted at each vertex (``shade_objects``: texture x shading, per camera,
combined with the same visibility weights). Colour units are 8-bit sRGB levels. Control: the
plain median over every camera the vertex projects into (no z-buffer, no angle test).
Also timed: ``frame_colour`` per frame (wall and CPU), ``write_usd`` and ``write_glb`` of the
whole coloured sequence.

Usage: ``python bench/bench_colour.py [--frames 60] [--width 640 --height 480]``. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from common import code_version, headline
from mvtrack.data_synth.render import Light, render_view, shade_objects
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.recon import colour as col
from mvtrack.recon.raster import Fragments
from mvtrack.recon.sequenceio import write_glb, write_usd


def renderer_colour(truth, cam, t):
    """The renderer's colour at each vertex (its own shading code on a 1 x V fragment image)."""
    F, V = truth.faces, truth.vertices.shape[1]
    face_of, slot = np.zeros(V, np.int64), np.zeros(V, np.int64)
    for k in range(3):
        face_of[F[:, k]] = np.arange(len(F))
        slot[F[:, k]] = k
    bary = np.zeros((1, V, 3))
    bary[0, np.arange(V), slot] = 1.0
    rgb = shade_objects(cam, Fragments(face_of[None], np.ones((1, V)), bary), truth.vertices[t], F,
                        truth.vertices[0], truth.object_id, light=Light(), bodies=truth.bodies, seed=0)
    return np.clip(rgb, 0.0, 1.0)


def levels(a, b, mask):
    return 255 * np.abs(a[mask] - b[mask]).max(axis=1)


def summary(err):
    return {"median": round(float(np.median(err)), 2), "p90": round(float(np.percentile(err, 90)), 2),
            "p99": round(float(np.percentile(err, 99)), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()
    truth = make_scene("dancer", n_frames=args.frames, seed=0)
    rig = ring_rig(8, width=args.width, height=args.height, volume=truth.volume)
    plate = [np.full((c.height, c.width, 3), 90, np.uint8) for c in rig]
    per_frame, expected, walls, cpus, ours_err, naive_err, coverage = [], [], [], [], [], [], []
    for t in range(args.frames):
        v, f = truth.vertices[t], truth.faces
        images = [render_view(c, v, f, truth.vertices[0], truth.object_id, p, bodies=truth.bodies, seed=0)[0]
                  for c, p in zip(rig, plate)]
        w0, c0 = time.perf_counter(), time.process_time()
        fc = col.frame_colour(rig, images, v, f)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        w = np.stack([col.view_samples(c, im, v, f).weight for c, im in zip(rig, images)], axis=1)
        exp = col.weighted_median(np.stack([renderer_colour(truth, c, t) for c in rig], axis=1), w)
        ours_err.append(levels(fc.colour, exp, fc.seen))
        nc, nw = np.zeros((v.shape[0], len(rig), 3)), np.zeros((v.shape[0], len(rig)))
        for i, (cam, im) in enumerate(zip(rig, images)):
            uv = cam.project(v)
            ok = cam.in_image(uv)
            p = np.rint(uv[ok]).astype(np.int64)
            nc[ok, i], nw[ok, i] = im[p[:, 1], p[:, 0]] / 255.0, 1.0
        naive_err.append(levels(col.weighted_median(nc, nw), exp, fc.seen))
        coverage.append(float(fc.seen.mean()))
        per_frame.append(fc)
        expected.append(exp)
    seq = col.sequence_colour(per_frame, truth.faces)
    exp_static = col.static_colour(np.stack(expected), np.stack([fc.weight for fc in per_frame]))
    seen = np.isfinite(exp_static).all(axis=1)
    with tempfile.TemporaryDirectory() as tmp:
        w0 = time.perf_counter()
        write_usd(Path(tmp) / "s.usdc", truth.vertices, truth.faces, frames=np.arange(args.frames), fps=truth.fps,
                  cameras=rig, albedo=col.srgb_to_linear(seq.albedo), colours=col.srgb_to_linear(seq.colours))
        usd_s = time.perf_counter() - w0
        usd_mb = (Path(tmp) / "s.usdc").stat().st_size / 1e6
        w0 = time.perf_counter()
        write_glb(Path(tmp) / "s.glb", truth.vertices, truth.faces, fps=truth.fps,
                  colours=col.srgb_to_linear(seq.albedo))
        glb_s = time.perf_counter() - w0
    ours, naive = summary(np.concatenate(ours_err)), summary(np.concatenate(naive_err))
    static = summary(levels(seq.albedo, exp_static, seen))
    print(json.dumps({
        "code": code_version(),
        "headline": headline(
            f"colour from the videos, dancer {args.frames} frames, 8 cameras {args.width}x{args.height}",
            "median colour error vs the renderer's texture x shading, 8-bit levels",
            [{"method": "ours, per frame", "value": ours["median"], "s_per_frame": round(float(np.mean(walls)), 3),
              "frames": f"0-{args.frames - 1}"},
             {"method": "ours, static albedo", "value": static["median"]}],
            [{"method": "median over every camera, no visibility", "value": naive["median"]}]),
        "scene": "dancer", "frames": args.frames, "cameras": len(rig), "image_size": [args.width, args.height],
        "vertices": int(truth.vertices.shape[1]),
        "colour_error_levels": [
            {"what": "per-frame colour (ours)", **ours},
            {"what": "per-frame, no visibility (control)", **naive},
            {"what": "static albedo (ours)", **static},
        ],
        "vertices_seen_fraction_mean": round(float(np.mean(coverage)), 4),
        "frame_colour_seconds_per_frame": {"wall_mean": round(float(np.mean(walls)), 3),
                                           "cpu_mean": round(float(np.mean(cpus)), 3)},
        "write_usd_seconds": round(usd_s, 2), "usd_megabytes": round(usd_mb, 1),
        "write_glb_seconds": round(glb_s, 2),
    }))


if __name__ == "__main__":
    main()
