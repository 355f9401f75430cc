"""Benchmark of the EM patch tracker on the synthetic dancer, against trimesh's nricp_amberg and
pycpd's deformable CPD, plus the ablation table of the tracker's options.

Observations: the dancer truth sampled to ``--points`` noisy points with normals per frame
(2 mm noise); the reference is the truth's frame 0 (same vertex order, so the vertex error is
the distance to the same truth vertex). Wall and CPU seconds are both reported (the machine may
be shared; CPU time is less sensitive to other load). The degraded variant adds 30% outliers (half uniform in
the volume, half a floor slab like carved shadows) and removes the left forearm's points for a
third of the sequence (an occluder). Every method starts frame t from its own frame t-1 result.

Usage: ``python bench/bench_track.py [--frames 60] [--peer-frames 6] [--cpd-frames 2]
[--no-ablation] [--no-peers]``; prints one JSON object.

``--hull-run RUN`` instead tracks a pipeline run's visual-hull points (``RUN/recon``, scene with
``gt/`` from run.json) twice: with frame 0's hull as the reference, and with the frame
``track.reference.choose_reference_frame`` picks (tracked forward to the end, then backward to
frame 0); it prints the silhouette error (against ``RUN/silhouettes``) and the vertex error
(nearest truth vertex at the reference frame) per variant.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from data_synth.body import body_mesh  # noqa: E402
from data_synth.scenes import make_scene  # noqa: E402
from data_synth.skeleton import JOINT_INDEX  # noqa: E402
from tests.track.synth import add_outliers, sample_points  # noqa: E402
from track import Reference, TrackConfig, Tracker  # noqa: E402

NOISE = 0.002  # metres


def observations(scene, n_points: int, *, degraded: bool):
    part = np.argmax(body_mesh().weights, axis=1)
    forearm = np.isin(part, [JOINT_INDEX["l_elbow"], JOINT_INDEX["l_wrist"]])
    t_lo, t_hi = scene.n_frames // 3, 2 * scene.n_frames // 3
    out = []
    for t in range(scene.n_frames):
        keep = ~forearm if degraded and t_lo <= t < t_hi else None
        p, n = sample_points(scene.vertices[t], scene.faces, n_points, noise=NOISE, seed=t,
                             keep_vertices=keep)
        if degraded:
            p, n = add_outliers(p, n, 0.3, seed=1000 + t)
        out.append((p, n))
    return out


def errors(vertices, truth):
    e = np.linalg.norm(vertices - truth, axis=1)
    return float(e.mean()), float(e.max())


def summarise(per_frame, seconds, cpu_seconds, height):
    per_frame = np.asarray(per_frame)
    third = max(len(per_frame) // 3, 1)
    return {
        "frames": len(per_frame),
        "seconds_per_frame": round(seconds / len(per_frame), 4),
        "cpu_seconds_per_frame": round(cpu_seconds / len(per_frame), 4),
        "mean_error_m": round(float(per_frame[:, 0].mean()), 5),
        "mean_error_pct_height": round(100 * float(per_frame[:, 0].mean()) / height, 3),
        "max_error_m": round(float(per_frame[:, 1].max()), 4),
        "last_third_mean_error_m": round(float(per_frame[-third:, 0].mean()), 5),
    }


def run_ours(scene, obs, config, frames):
    tracker = Tracker(Reference(scene.vertices[0], scene.faces), config, bounds=scene.volume)
    motions, per_frame, iters = None, [], []
    t0, c0 = time.perf_counter(), time.process_time()
    for t in range(frames):
        r = tracker.track_frame(*obs[t], motions)
        motions = r.motions
        per_frame.append(errors(r.vertices, scene.vertices[t]))
        iters.append(r.iterations)
    out = summarise(per_frame, time.perf_counter() - t0, time.process_time() - c0,
                    scene.height)
    out["mean_iterations"] = round(float(np.mean(iters)), 2)
    return out


def run_nricp(scene, obs, frames):
    import trimesh
    from trimesh.registration import nricp_amberg

    verts = scene.vertices[0].copy()
    per_frame = []
    t0, c0 = time.perf_counter(), time.process_time()
    for t in range(frames):
        src = trimesh.Trimesh(verts, scene.faces, process=False)
        # a face-less Trimesh: trimesh 4.x fails on a bare PointCloud target
        target = trimesh.Trimesh(obs[t][0], np.zeros((0, 3), dtype=np.int64), process=False)
        verts = np.asarray(nricp_amberg(src, target, distance_threshold=0.1))
        per_frame.append(errors(verts, scene.vertices[t]))
    return summarise(per_frame, time.perf_counter() - t0, time.process_time() - c0,
                    scene.height)


def run_cpd(scene, obs, frames):
    from pycpd import DeformableRegistration

    verts = scene.vertices[0].copy()
    per_frame = []
    t0, c0 = time.perf_counter(), time.process_time()
    for t in range(frames):
        # sigma2 of a warm start (the tracker's 4 meanEdge), not pycpd's all-pairs default
        reg = DeformableRegistration(X=np.array(obs[t][0]), Y=np.array(verts), alpha=2.0,
                                     beta=0.1, w=0.1, sigma2=0.08**2, max_iterations=50,
                                     tolerance=1e-4)
        verts, _ = reg.register()
        verts = np.asarray(verts)
        per_frame.append(errors(verts, scene.vertices[t]))
    return summarise(per_frame, time.perf_counter() - t0, time.process_time() - c0,
                    scene.height)


ABLATION = {  # each row changes one option of the default (see docs/tracking.md)
    "default": {},
    "priors=uniform": {"priors": "uniform"},
    "data_scaling=inv_sigma2": {"data_scaling": "inv_sigma2"},
    "match_on=patch": {"match_on": "patch"},
    "neighbor_predictions=False": {"neighbor_predictions": False},
    "mode=deterministic": {"mode": "deterministic"},
}


def run_hull(run_dir: str, reference_vertices: int) -> dict:
    from eval import geometry
    from eval.silhouette import frame_scores
    from recon.calibration import read_calibration
    from recon.fileio import read_mask
    from recon.meshio import read_mesh, read_points
    from track.reference import choose_reference_frame, reference_from_mesh

    run = Path(run_dir)
    scene = Path(json.loads((run / "run.json").read_text())["scene"])
    vol = json.loads((scene / "scene.json").read_text())["volume"]
    bounds = (np.array(vol["min"], dtype=float), np.array(vol["max"], dtype=float))
    cams = read_calibration(scene / "calibration.json")
    n = len(list((run / "recon").glob("*.points.ply")))
    hulls = [read_mesh(run / "recon" / f"{t:06d}.ply") for t in range(n)]
    obs = [read_points(run / "recon" / f"{t:06d}.points.ply") for t in range(n)]
    truth = [read_mesh(scene / "gt" / "meshes" / f"{t:06d}.ply") for t in range(n)]
    height = geometry.subject_height(truth[0][0])

    def sil(v, f, t):
        masks = [read_mask(run / "silhouettes" / c.name / f"{t:06d}.png", shape=(c.height, c.width))
                 for c in cams]
        return float(np.mean([s.error for s in frame_scores(cams, v, f, masks)]))

    k_best, stats = choose_reference_frame(hulls)
    out = {"run": str(run), "frames": n, "reference_vertices": reference_vertices,
           "hull_silhouette_error_pct": round(100 * float(np.mean([sil(*h, t) for t, h in enumerate(hulls)])), 2),
           # the truth is not carved from these masks: its own error bounds what a body-shaped mesh gets
           "truth_silhouette_error_pct": round(100 * float(np.mean([sil(*m, t) for t, m in enumerate(truth)])), 2),
           "hull_handles": [s.handles for s in stats],
           "hull_volume_m3": [round(s.volume, 4) for s in stats]}
    for name, k in (("frame0_reference", 0), ("chosen_reference", k_best)):
        ref = reference_from_mesh(*hulls[k], target_vertices=reference_vertices)
        tracker = Tracker(ref, TrackConfig(), bounds=bounds)
        res: dict = {}
        c0 = time.process_time()
        for order in (range(k, n), range(k - 1, -1, -1)):
            motions = res[k].motions if k in res else None
            for t in order:
                res[t] = tracker.track_frame(*obs[t], motions)
                motions = res[t].motions
        cpu = (time.process_time() - c0) / n
        idx, _ = geometry.vertex_correspondence(res[k].vertices, ref.faces, *truth[k], method="nearest")
        ve = np.array([np.linalg.norm(res[t].vertices - truth[t][0][idx], axis=1) for t in range(n)])
        se = np.array([sil(res[t].vertices, ref.faces, t) for t in range(n)])
        third = max(n // 3, 1)
        out[name] = {"frame": k, "cpu_seconds_per_frame": round(cpu, 3),
                     "mean_iterations": round(float(np.mean([res[t].iterations for t in range(n)])), 2),
                     "vertex_error_pct_height": round(100 * float(ve.mean()) / height, 3),
                     "vertex_error_max_m": round(float(ve.max()), 3),
                     "silhouette_error_pct": round(100 * float(se.mean()), 2),
                     "silhouette_error_first_third_pct": round(100 * float(se[:third].mean()), 2),
                     "silhouette_error_last_third_pct": round(100 * float(se[-third:].mean()), 2),
                     "silhouette_error_max_pct": round(100 * float(se.max()), 2)}
        print(name, json.dumps(out[name]), file=sys.stderr, flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--peer-frames", type=int, default=6,
                    help="first frames run by the slow peers (nricp, CPD)")
    ap.add_argument("--cpd-frames", type=int, default=2,
                    help="first frames run by pycpd (about 150 s per frame at 5k x 10k)")
    ap.add_argument("--no-ablation", action="store_true")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--hull-run", metavar="RUN", help="track a pipeline run's hull points instead")
    ap.add_argument("--reference-vertices", type=int, default=3000, help="with --hull-run")
    args = ap.parse_args()
    if args.hull_run:
        print(json.dumps(run_hull(args.hull_run, args.reference_vertices), indent=1))
        return 0

    scene = make_scene("dancer", n_frames=args.frames, seed=0)
    result = {"load_average_1min_at_start": round(os.getloadavg()[0], 2),
              "scene": "dancer", "frames": args.frames, "points_per_frame": args.points,
              "vertices": int(scene.vertices.shape[1]), "height_m": round(scene.height, 3),
              "noise_m": NOISE, "default_config": None}
    clean = observations(scene, args.points, degraded=False)
    cfg = TrackConfig()
    from checks import config_to_dict
    result["default_config"] = config_to_dict(cfg)
    ours = run_ours(scene, clean, cfg, args.frames)
    result["ours"] = ours
    if not args.no_peers:
        n = min(args.peer_frames, args.frames)
        result["peer_subset_frames"] = n
        result["ours_on_peer_subset"] = run_ours(scene, clean, cfg, n)
        result["nricp_amberg"] = run_nricp(scene, clean, n)
        n_cpd = min(args.cpd_frames, n)
        result["cpd_subset_frames"] = n_cpd
        result["pycpd_deformable"] = run_cpd(scene, clean, n_cpd)
    if not args.no_ablation:
        degraded = observations(scene, args.points, degraded=True)
        table = {}
        for name, kw in ABLATION.items():
            c = TrackConfig(**kw)
            table[name] = {"clean": run_ours(scene, clean, c, args.frames),
                           "degraded": run_ours(scene, degraded, c, args.frames)}
            print(name, json.dumps(table[name]), file=sys.stderr, flush=True)
        result["ablation"] = table
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
