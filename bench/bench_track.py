"""Benchmark of the EM patch tracker on the synthetic dancer and the ablation table of the
tracker's options. The peers (trimesh's nricp_amberg, pycpd's deformable CPD) are in
``bench_track_peers.py``, on subsamples spanning the whole sequence.

Observations: the dancer truth sampled to ``--points`` noisy points with normals per frame
(2 mm noise); the reference is the truth's frame 0 (same vertex order, so the vertex error is
the distance to the same truth vertex). Wall and CPU seconds are both reported (the machine may
be shared; CPU time is less sensitive to other load). Every method starts frame t from its own
frame t-1 result.

The ablation runs every variant of ``ABLATION`` on up to four observation sets (``--ablation-data``):

- ``truth_points``: the truth-sampled points above;
- ``truth_points_outliers``: the same plus point-level degradations: 30% outliers (half uniform
  in the volume, half a floor slab like carved shadows) and the left forearm's points removed
  for the middle third of the sequence;
- ``hull_clean``: the dancer rendered by data_synth (``--hull-cameras`` on a ring,
  ``--hull-size``), segmented from the videos and clean plates and carved by the pipeline's
  recon stage (default preset, ``segmentation.method = "plate"``): the visual-hull points the
  product really tracks;
- ``hull_degraded``: the same rendered with ``--hull-degrade`` (default cast shadows at full
  strength, which the segmentation's shadow test no longer rejects, and pillars hiding a
  shoulder and upper arm in a quarter of the views).

On the hulls the reference is frame 0's hull decimated as the track stage does
(``SequenceConfig.reference_vertices``), the outlier box is the recon grid's box, and the vertex
error is scored as ``mvtrack eval`` does: each tracked vertex stands for its nearest truth vertex
at frame 0. Rendered scenes and recon runs live in ``--work DIR`` (reused when their parameters
match, whatever the code) or a temporary directory. Variants run in ``--jobs`` processes.

Usage: ``python bench/bench_track.py [--frames 60] [--no-ablation]
[--ablation-data truth_points,hull_degraded] [--work DIR]``;
prints one JSON object.

``python bench/run_all.py --only bench_track`` runs all four sets (the default) and writes
bench/out/bench_track.json; ``-- --ablation-data truth_points,truth_points_outliers`` leaves the
hulls out (a few minutes less).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mvtrack.data_synth.body import body_mesh  # noqa: E402
from mvtrack.data_synth.scenes import make_scene  # noqa: E402
from mvtrack.data_synth.skeleton import JOINT_INDEX  # noqa: E402
from mvtrack.eval import geometry  # noqa: E402
from mvtrack.eval.config import EvalConfig  # noqa: E402
from mvtrack.track import Reference, TrackConfig, Tracker  # noqa: E402

from tests.track.synth import add_outliers, sample_points  # noqa: E402

NOISE = 0.002  # metres
FAR = 0.03  # metres: an observation this far from the truth surface is false geometry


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


@dataclasses.dataclass(frozen=True)
class Dataset:
    """One observation sequence and what the tracking of it is scored against.

    ``observations``: per frame (points (M, 3), normals (M, 3)), metres, world.
    ``truth_vertices`` (T, Vt, 3) float64 and ``truth_faces`` (Ft, 3) int64: the ground truth.
    ``bounds``: the box of the EM's outlier component (metres, world).
    """

    name: str
    reference: Reference
    observations: list
    truth_vertices: np.ndarray
    truth_faces: np.ndarray
    height: float
    bounds: tuple


def truth_dataset(name, scene, obs) -> Dataset:
    """Truth-sampled points tracked from the truth's frame 0 (vertex i is truth vertex i)."""
    return Dataset(name, Reference(scene.vertices[0], scene.faces), obs, scene.vertices, scene.faces,
                   scene.height, scene.volume)


def track_dataset(ds: Dataset, config: TrackConfig) -> dict:
    """Track every frame (warm start from the previous one) and score the vertices.

    Vertex correspondence as ``mvtrack eval`` makes it (``EvalConfig.correspondence``): the
    identity when the reference is the truth, else each tracked vertex's nearest truth vertex at
    frame 0.
    """
    tracker = Tracker(ds.reference, config, bounds=ds.bounds)
    motions, verts, iters, outliers = None, [], [], []
    t0, c0 = time.perf_counter(), time.process_time()
    for points, normals in ds.observations:
        r = tracker.track_frame(points, normals, motions)
        motions = r.motions
        verts.append(r.vertices)
        iters.append(r.iterations)
        outliers.append(r.outlier_fraction)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    tracked = np.stack(verts)
    index, _ = geometry.vertex_correspondence(tracked[0], ds.reference.faces, ds.truth_vertices[0],
                                              ds.truth_faces, method=EvalConfig().correspondence)
    err = geometry.vertex_errors(tracked, ds.truth_vertices[:len(tracked)], index)  # (T, V) metres
    out = summarise(np.column_stack([err.mean(axis=1), err.max(axis=1)]), wall, cpu, ds.height)
    out["frame0_mean_error_m"] = round(float(err[0].mean()), 5)  # the reference's own error
    out["mean_iterations"] = round(float(np.mean(iters)), 2)
    out["mean_outlier_fraction"] = round(float(np.mean(outliers)), 3)
    return out


def run_ours(scene, obs, config, frames):
    return track_dataset(truth_dataset("truth_points", scene, obs[:frames]), config)


ABLATION = {"default": {}}
DATASETS = ("truth_points", "truth_points_outliers", "hull_clean", "hull_degraded")


def describe(config: TrackConfig) -> dict:
    """The table columns that say what a variant is (the options it changes)."""
    default = TrackConfig()
    return {k: v for k, v in dataclasses.asdict(config).items() if getattr(default, k) != v}


def reconstruct(root: Path, truth, *, degrade: str | None, cameras: int, size: tuple[int, int]) -> Path:
    """Render the dancer (data_synth) and carve it (the pipeline's recon stage); the run directory.

    A ``root`` holding a finished run made with the same parameters is reused.
    """
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.writer import write_scene

    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

    params = {"scene": "dancer", "seed": 0, "frames": truth.n_frames, "degrade": degrade,
              "cameras": cameras, "size": list(size), "segmentation": "plate", "preset": "default"}
    scene, run, stamp = root / "scene", root / "run", root / "bench_params.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == params:
        return run
    shutil.rmtree(root, ignore_errors=True)
    rig = ring_rig(cameras, width=size[0], height=size[1], volume=truth.volume)
    write_scene(scene, truth, rig, degrade=degrade, formats=("mp4",), seed=0, workers=2)
    cfg = load_config(preset="default")  # segmentation from the videos: the shadows reach the masks
    cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, method="plate"))
    run_pipeline(scene, run, cfg, stages=("recon",), workers=2)
    stamp.write_text(json.dumps(params))
    return run


def hull_dataset(name: str, run: Path, truth) -> Dataset:
    """A recon run's hull points, tracked from frame 0's hull decimated as the track stage does."""
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh, read_points
    from mvtrack.track.reference import reference_from_mesh

    from mvtrack.track_stage import SequenceConfig

    layout = RunLayout(run)
    ref = reference_from_mesh(*read_mesh(layout.recon_mesh(0)),
                              target_vertices=SequenceConfig().reference_vertices)
    obs = [read_points(layout.recon_points(t)) for t in range(truth.n_frames)]
    box = layout.record().recon_box()  # the bounds mvtrack track gives the tracker
    return Dataset(name, ref, obs, truth.vertices, truth.faces, truth.height, box)


def describe_data(ds: Dataset) -> dict:
    """How far the observations are from the truth: false geometry, unseen parts, the reference."""
    far, unseen, floor, n = [], [], [], []
    for t, (points, _) in enumerate(ds.observations):
        d = geometry.point_mesh_distance(points, ds.truth_vertices[t], ds.truth_faces)
        gap, _ = cKDTree(points).query(ds.truth_vertices[t])
        far.append(np.mean(d > FAR))
        unseen.append(np.mean(gap > FAR))
        floor.append(np.mean(points[:, 2] < FAR))
        n.append(len(points))
    ref = geometry.point_mesh_distance(ds.reference.vertices, ds.truth_vertices[0], ds.truth_faces)
    return {"dataset": ds.name, "points_per_frame": int(np.mean(n)),
            "points_far_from_truth_pct": round(100 * float(np.mean(far)), 1),
            "points_far_from_truth_max_pct": round(100 * float(np.max(far)), 1),
            "points_below_3cm_pct": round(100 * float(np.mean(floor)), 1),
            "truth_vertices_unseen_pct": round(100 * float(np.mean(unseen)), 1),
            "truth_vertices_unseen_max_pct": round(100 * float(np.max(unseen)), 1),
            "reference_vertices": len(ds.reference.vertices),
            "reference_to_truth_mean_mm": round(1000 * float(ref.mean()), 1),
            "reference_to_truth_max_mm": round(1000 * float(ref.max()), 1)}


def run_ablation(datasets: list[Dataset], jobs: int) -> dict:
    """Every variant on every dataset: ``{(dataset, variant): summary}``."""
    tasks = [(ds, name) for ds in datasets for name in ABLATION]
    if jobs == 1:
        return {(ds.name, v): track_dataset(ds, TrackConfig(**ABLATION[v])) for ds, v in tasks}
    with ProcessPoolExecutor(jobs, mp_context=get_context("spawn")) as pool:
        futures = {(ds.name, v): pool.submit(track_dataset, ds, TrackConfig(**ABLATION[v])) for ds, v in tasks}
        out = {}
        for key, fut in futures.items():
            out[key] = fut.result()
            print(*key, json.dumps(out[key]), file=sys.stderr, flush=True)
    return out


def ablation_tables(datasets: list[Dataset], results: dict) -> dict:
    """The summary table (one row per variant) and one detail table per dataset."""
    summary = []
    for v, kw in ABLATION.items():
        row = {"variant": v, **describe(TrackConfig(**kw))}
        for ds in datasets:
            row[f"{ds.name}_mean_pct_height"] = results[ds.name, v]["mean_error_pct_height"]
        summary.append(row)
    tables = {"ablation": summary, "ablation_data": [describe_data(ds) for ds in datasets]}
    for ds in datasets:
        tables[f"ablation_{ds.name}"] = [{"variant": v, **results[ds.name, v]} for v in ABLATION]
    return tables


def code_version() -> dict:
    """The commit and whether the packages the ablation exercises had uncommitted changes."""
    def git(*a):
        return subprocess.run(["git", *a], cwd=Path(__file__).resolve().parents[1], capture_output=True,
                              text=True).stdout
    return {"commit": git("rev-parse", "--short", "HEAD").strip(),
            "uncommitted": sorted({ln[3:].split("/")[0] for ln in
                                   git("status", "--porcelain", "track", "recon", "data_synth").splitlines()})}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--no-ablation", action="store_true")
    ap.add_argument("--ablation-data", default=",".join(DATASETS),
                    help=f"comma-separated observation sets of the ablation, from {', '.join(DATASETS)}")
    ap.add_argument("--hull-cameras", type=int, default=8)
    ap.add_argument("--hull-size", default="640x480", help="WxH of the rendered views")
    ap.add_argument("--hull-degrade", default="shadows=1,occluders=0.25",
                    help="data_synth degradations of hull_degraded")
    ap.add_argument("--work", metavar="DIR", help="keep the rendered scenes and recon runs here; reused "
                    "when their parameters match, even if recon/ or data_synth/ changed since")
    ap.add_argument("--jobs", type=int, default=2, help="processes running ablation variants")
    args = ap.parse_args()
    wanted = [d for d in args.ablation_data.split(",") if d]
    if set(wanted) - set(DATASETS):
        ap.error(f"--ablation-data: unknown {sorted(set(wanted) - set(DATASETS))}; choose from {DATASETS}")
    size = tuple(int(x) for x in args.hull_size.split("x"))

    scene = make_scene("dancer", n_frames=args.frames, seed=0)
    result = {"load_average_1min_at_start": round(os.getloadavg()[0], 2), "code": code_version(),
              "scene": "dancer", "frames": args.frames, "points_per_frame": args.points,
              "vertices": int(scene.vertices.shape[1]), "height_m": round(scene.height, 3),
              "noise_m": NOISE, "default_config": None}
    clean = observations(scene, args.points, degraded=False)
    cfg = TrackConfig()
    from mvtrack.checks import config_to_dict
    result["default_config"] = config_to_dict(cfg)
    ours = run_ours(scene, clean, cfg, args.frames)
    result["ours"] = ours
    if not args.no_ablation and wanted:
        work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_track_"))
        try:
            datasets = []
            for name in wanted:
                if name == "truth_points":
                    datasets.append(truth_dataset(name, scene, clean))
                elif name == "truth_points_outliers":
                    datasets.append(truth_dataset(name, scene, observations(scene, args.points, degraded=True)))
                else:
                    degrade = args.hull_degrade if name == "hull_degraded" else None
                    t0 = time.perf_counter()
                    run = reconstruct(work / name, scene, degrade=degrade, cameras=args.hull_cameras, size=size)
                    datasets.append(hull_dataset(name, run, scene))
                    result[f"{name}_setup"] = {
                        "cameras": args.hull_cameras, "size": args.hull_size, "degrade": degrade or "none",
                        "recon": "default preset, segmentation from videos + clean plates",
                        "synth_and_recon_s": round(time.perf_counter() - t0, 1)}
            result.update(ablation_tables(datasets, run_ablation(datasets, args.jobs)))
        finally:
            if not args.work:
                shutil.rmtree(work, ignore_errors=True)
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
