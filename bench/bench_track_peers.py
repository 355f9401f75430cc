"""Our tracker against trimesh's ``nricp_amberg`` and pycpd's deformable CPD on the same frames,
spanning the dancer's hard stretch (the arms swing in and cross in front of the chest, frames
40-59 of 60), with the same inputs.

Observations as ``bench_track.py``: the dancer truth sampled to ``--points`` points with
normals per frame (2 mm noise); the reference is the truth's frame 0, so the vertex error is
the distance to the same truth vertex. Every method starts frame t from its own result on the
previous frame of the subsample, so a subsample moves further between frames for everyone.

- ``nricp``: frames ``0, S, 2S, ..., last`` (``--peer-stride S``, default 5: 13 frames); the peers
  are too slow for all 60 (trimesh ~4 s/frame, pycpd ~1 min/frame).
- ``cpd``: frames ``--cpd-frames`` (default 0, 20, 40, 59: into, through and out of the crossing).
- Normals: ours uses the observed normals (its E-step rejects candidates whose normal disagrees).
  nricp_amberg takes no normals for a point-cloud target (it estimates unoriented ones from the
  points itself) and pycpd none at all, so ours also runs without normals
  (``normal_threshold = -1``: every candidate compatible), on every frame set.
- Control: the reference left unmoved, on every frame set: what doing nothing scores.

Usage: ``python bench/bench_track_peers.py [--frames 60] [--peer-stride 5] [--cpd-frames 0,20,40,59]
[--no-cpd]``; prints one JSON object (with a ``headline`` record).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvtrack.data_synth.scenes import make_scene  # noqa: E402
from mvtrack.track import Reference, TrackConfig  # noqa: E402

from bench.bench_track import (  # noqa: E402
    Dataset,
    errors,
    observations,
    summarise,
    track_dataset,
)
from bench.common import headline  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Subset:
    """The scene at some frames only (what run_nricp / run_cpd read: vertices, faces, height)."""

    vertices: np.ndarray
    faces: np.ndarray
    height: float
    volume: tuple


def subset(scene, frames: list[int]) -> Subset:
    return Subset(scene.vertices[frames], scene.faces, scene.height, scene.volume)


def ours(sub: Subset, obs, config: TrackConfig) -> dict:
    ds = Dataset("truth_points", Reference(sub.vertices[0], sub.faces), obs, sub.vertices, sub.faces,
                 sub.height, sub.volume)
    return track_dataset(ds, config)


def unmoved(sub: Subset) -> dict:
    per_frame = [errors(sub.vertices[0], v) for v in sub.vertices]
    return summarise(per_frame, 0.0, 0.0, sub.height)


def frame_label(frames: list[int]) -> str:
    if frames == list(range(frames[0], frames[-1] + 1)):
        return f"{frames[0]}-{frames[-1]}"
    return ",".join(map(str, frames))


def run_nricp(scene, obs, frames):
    """trimesh nricp_amberg frame to frame; a point-cloud target (it estimates its own normals)."""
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


# the variants of the paper/code differences, no neighbour predictions and the deterministic
# mode were measured and left off (their rows stay in docs/tracking.md); options that remain in
# TrackConfig can be ablated here by adding a row
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--peer-stride", type=int, default=5)
    ap.add_argument("--cpd-frames", default="0,20,40,59")
    ap.add_argument("--no-cpd", action="store_true")
    args = ap.parse_args()
    scene = make_scene("dancer", n_frames=args.frames, seed=0)
    obs_all = observations(scene, args.points, degraded=False)
    last = args.frames - 1
    sets = {"all": list(range(args.frames)),
            "nricp": sorted(set(range(0, args.frames, args.peer_stride)) | {last})}
    if not args.no_cpd:
        cpd = sorted({int(x) for x in args.cpd_frames.split(",") if x.strip()})
        if not cpd or cpd[0] != 0 or cpd[-1] > last:
            ap.error(f"--cpd-frames: must start at 0 and stay within 0-{last}, got {args.cpd_frames}")
        sets["cpd"] = cpd
    with_normals = TrackConfig()
    without_normals = dataclasses.replace(with_normals, normal_threshold=-1.0)
    result: dict = {"load_average_1min_at_start": round(os.getloadavg()[0], 2), "scene": "dancer",
                    "frames": args.frames, "points_per_frame": args.points, "vertices": int(scene.vertices.shape[1]),
                    "height_m": round(scene.height, 3), "frame_sets": {k: frame_label(v) for k, v in sets.items()},
                    "rows": []}
    for name, frames in sets.items():
        sub, obs = subset(scene, frames), [obs_all[t] for t in frames]
        methods = ["ours", "ours without normals", "reference left unmoved"]
        methods += {"nricp": ["trimesh nricp_amberg"], "cpd": ["pycpd deformable"]}.get(name, [])
        for method in methods:
            print(f"{name}: {method}", file=sys.stderr, flush=True)
            if method == "ours":
                r = ours(sub, obs, with_normals)
            elif method == "ours without normals":
                r = ours(sub, obs, without_normals)
            elif method == "reference left unmoved":
                r = unmoved(sub)
            elif method == "trimesh nricp_amberg":
                r = run_nricp(sub, obs, len(frames))
            else:
                r = run_cpd(sub, obs, len(frames))
            result["rows"].append({"frame_set": name, "frames": frame_label(frames), "method": method, **r})
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)

    def hrow(r):
        return {"method": f"{r['method']}" if r["frame_set"] == "all" else f"{r['method']} [{r['frame_set']} frames]",
                "value": r["mean_error_pct_height"], "s_per_frame": r["seconds_per_frame"] or None,
                "frames": r["frames"]}
    own = [r for r in result["rows"] if r["method"].startswith("ours")]
    peers = [r for r in result["rows"] if not r["method"].startswith(("ours", "reference"))]
    controls = [r for r in result["rows"] if r["method"].startswith("reference")]
    result["headline"] = headline(
        f"tracking {args.points} truth-sampled points per frame, dancer, each peer on a subsample "
        "spanning the arm crossing (frames 40-59)", "mean vertex error, % of height",
        [hrow(r) for r in own + peers], [{k: v for k, v in hrow(r).items() if k != "s_per_frame"} for r in controls])
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
