"""The real 4-camera studio video (uu-sitting-person): the whole pipeline on footage we did not make.

Imports the set (``mvtrack import opencv --units mm --link``: videos, plates and reference
masks linked, not decoded; ``--copy`` decodes the videos to PNG as before), then runs
``recon -> track -> eval`` with **our segmentation** from the raw videos and the background
plates (``segmentation.method = "plate"``, not the reference masks; the multi-view consistency
step on, ``--no-consistency`` for the old silhouettes), carving by lookup table (``--octree``
for the octree), the floor clipped at z = 0 (``carving.floor_z = 0``: the shadows at the feet
leak below it) and the volume of interest computed from the silhouettes (scene.json gives
none). Measures:

- IoU of our silhouettes against the reference masks, per camera (mean and worst frame);
- silhouette error (|rendered XOR mask| / |mask|) of the visual hulls and of the tracked mesh,
  per frame and camera, against our silhouettes (the pipeline's input, as ``mvtrack eval``)
  and against the reference masks; a plot (``bench/out/realdata_studio_silhouette_error.png``);
- drift: the slope of the per-frame error (mean over cameras) over the sequence, per 100 frames
  (least squares), and the error of the first and last tenth of the frames;
- the same for the EM meshes without the per-frame surface detail (``track/detail.py``, on by
  default: each output mesh offset onto its frame's hull), tracked again from the same recon
  with ``mvtrack track --no-surface-detail``;
- the same error for the tracker's reference mesh left unmoved (how far the subject itself
  strays from frame 0's pose: what a tracker that followed nothing would score), and for the
  unmoved reference with the per-frame surface detail onto each hull (``bench.common.
  control_runs``: what the output would be if the EM returned the rest pose; the share of the
  silhouette score the snap to the hulls earns alone);
- seconds per frame per stage: per frame in a worker (``s_per_frame``), stage wall time over
  frames (``wall_s_per_frame``, 2 workers), CPU time per frame (``cpu_s_per_frame``, the recon
  workers' included; robust to a loaded machine), with one BLAS thread per process by default
  (``--blas-threads``, see bench/bench_pipeline.py);
- distortion check (issue 9 item 3): the hull carved from the reference masks of three frames
  (first, middle, last) at 128³ covers what % of each camera's reference mask once rasterised
  through the distorted cameras; control: the same with the distortion coefficients dropped.

``--every K`` runs the evenly spaced subset of every K-th frame (a scene of those frames decoded
to PNG, masks and plates linked); K = 1 is all 426 frames.

Usage: ``python bench/bench_realdata_studio.py [DATA] [--every 1] [--work DIR] [--preset default] [--config F.toml]
[--plot P]``
(DATA default: ``../shared/realdata/uu-sitting-person`` relative to the repo root). Prints one
JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from bench.common import BLAS_THREADS_HELP, control_runs, set_blas_threads  # noqa: E402

np = None  # numpy, imported by main() once the BLAS thread count is set (bench.common.set_blas_threads)
OUT = ROOT / "bench" / "out"
PLOT = OUT / "realdata_studio_silhouette_error.png"
# set by this bench (below), kept by run_pipeline even where they equal the default; the
# tolerance too when --tolerance-px is given (else run_pipeline chooses it: recon/auto.py)
PINNED = frozenset({"segmentation.method", "carving.floor_z", "carving.lookup_table"})


def import_scene(data: Path, scene: Path, *, link: bool) -> float | None:
    """Import the set into ``scene``; seconds taken (None: a copied import reused).

    ``link``: videos, plates and masks symbolically linked (the scene reader counts the AVIs'
    decodable frames itself), redone every time (seconds); else copied, the videos decoded to
    PNG frames, reused when already there.
    """
    from mvtrack.cli import main as cli

    if (scene / "scene.json").is_file():
        if not link:
            return None
        shutil.rmtree(scene)
    t0 = time.perf_counter()
    rc = cli(["import", "opencv", str(data), str(scene), "--units", "mm", "-q",
              "--link" if link else "--copy", "--masks", str(data / "reference_silhouettes")])
    if rc != 0:
        raise SystemExit(f"import failed ({rc})")
    return time.perf_counter() - t0


def subset_scene(scene: Path, out: Path, every: int) -> list[int]:
    """A scene of every ``every``-th frame of ``scene``; the source frames.

    Image frames and masks are symbolic links; frames of videos are decoded to PNG (only the
    subset's); calibration and plates are linked.
    """
    from mvtrack.recon.fileio import read_json, write_json, write_png
    from mvtrack.recon.scene import Scene

    meta = read_json(scene / "scene.json")
    frames = list(range(0, meta["n_frames"], every))
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    os.symlink(scene / "calibration.json", out / "calibration.json")
    os.symlink(scene / "background", out / "background")
    kinds = ["masks"] + (["images"] if (scene / "images").is_dir() else [])
    for kind in kinds:
        for cam_dir in sorted((scene / kind).iterdir()):
            (out / kind / cam_dir.name).mkdir(parents=True)
            for i, t in enumerate(frames):
                os.symlink(cam_dir / f"{t:06d}.png", out / kind / cam_dir.name / f"{i:06d}.png")
    if "images" not in kinds:
        src = Scene.open(scene)
        for cam in src.cameras:
            for i, t in enumerate(frames):
                write_png(out / "images" / cam.name / f"{i:06d}.png", src.frame(cam.name, t))
        src.close()
    meta = dict(meta, n_frames=len(frames), fps=meta["fps"] / every,
                provenance=dict(meta["provenance"], subset=f"every {every}th frame of {scene}"))
    write_json(out / "scene.json", meta)
    return frames


def iou_per_camera(run: Path, scene, frames_src: list[int]) -> list[dict]:
    from mvtrack.recon.fileio import read_mask
    from mvtrack.recon.layout import RunLayout

    lay = RunLayout(run)
    rows = []
    for cam in scene.cameras:
        ious = []
        for i in range(len(frames_src)):
            ours = read_mask(lay.silhouette(cam.name, i), shape=(cam.height, cam.width))
            ref = scene.given_mask(cam.name, i)
            ious.append((ours & ref).sum() / max((ours | ref).sum(), 1))
        ious = np.array(ious)
        rows.append({"camera": cam.name, "iou_mean": round(float(ious.mean()), 4),
                     "iou_min": round(float(ious.min()), 4),
                     "iou_min_frame": frames_src[int(ious.argmin())]})
    return rows


def errors_vs_reference(run: Path, what: str, scene) -> np.ndarray:
    """(T, C) silhouette error of ``run/<what>/NNNNNN.ply`` against the reference masks."""
    from mvtrack.recon.meshio import read_mesh
    from mvtrack.recon.raster import silhouette

    err = np.full((scene.n_frames, len(scene.cameras)), np.nan)
    for t in range(scene.n_frames):
        path = run / what / f"{t:06d}.ply"
        if not path.is_file():
            continue
        v, f = read_mesh(path)
        for c, cam in enumerate(scene.cameras):
            ref = scene.given_mask(cam.name, t)
            sil = silhouette(cam, v, f)
            err[t, c] = (sil ^ ref).sum() / max(ref.sum(), 1)
    return err


def errors_of_unmoved_reference(run: Path, scene) -> np.ndarray:
    """(T, C) silhouette error of the tracker's reference mesh left where it is (frame 0's
    pose) against our silhouettes of every frame: how much the subject itself moves away
    from frame 0, the error a tracker that followed nothing would have."""
    from mvtrack.recon.fileio import read_mask
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh
    from mvtrack.recon.raster import silhouette

    v, f = read_mesh(run / "track" / "reference.ply")
    lay = RunLayout(run)
    sils = [silhouette(cam, v, f) for cam in scene.cameras]
    err = np.full((scene.n_frames, len(scene.cameras)), np.nan)
    for t in range(scene.n_frames):
        for c, cam in enumerate(scene.cameras):
            ours = read_mask(lay.silhouette(cam.name, t), shape=(cam.height, cam.width))
            err[t, c] = (sils[c] ^ ours).sum() / max(ours.sum(), 1)
    return err


def track_without_detail(run: Path, out: Path, preset: str, config: str | None = None) -> float:
    """Track and evaluate again in ``out`` (recon and silhouettes linked from ``run``) with the
    surface detail off; the seconds of that track stage."""
    from mvtrack.recon.fileio import read_json, write_json

    from mvtrack.cli import main as cli

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name in ("recon", "silhouettes"):
        os.symlink(run / name, out / name)
    meta = read_json(run / "run.json")
    write_json(out / "run.json", {k: v for k, v in meta.items() if k not in ("track", "eval")})
    t0 = time.perf_counter()
    extra = ["--config", config] if config else []
    if cli(["track", str(out), "-q", "--preset", preset, *extra, "--no-surface-detail", "--force"]) != 0:
        raise SystemExit("track --no-surface-detail failed")
    seconds = time.perf_counter() - t0
    if cli(["eval", str(out), "-q", "--no-video"]) != 0:
        raise SystemExit("eval of the EM-only run failed")
    return seconds


def errors_from_csv(path: Path, n_frames: int, cameras: list[str]) -> np.ndarray:
    """(T, C) silhouette error of an eval CSV (NaN where absent)."""
    from mvtrack.eval.io import read_silhouette_csv

    err = np.full((n_frames, len(cameras)), np.nan)
    for r in read_silhouette_csv(path):
        err[r["frame"], cameras.index(r["camera"])] = r["error"]
    return err


def drift(err: np.ndarray, frames_src: list[int]) -> dict:
    """Trend of the per-frame mean error: mean and median over frames, slope per 100 source
    frames, first/last tenth (%); p95 and max over frames and cameras."""
    per_frame = np.nanmean(err, axis=1)
    ok = np.isfinite(per_frame)
    x, y = np.asarray(frames_src, float)[ok], per_frame[ok]
    slope = np.polyfit(x, y, 1)[0] if len(x) >= 2 else float("nan")
    k = max(1, len(y) // 10)
    return {"mean_pct": round(100 * float(y.mean()), 3),
            "median_pct": round(100 * float(np.median(y)), 3),  # of the per-frame means
            "p95_pct": round(100 * float(np.nanpercentile(err, 95)), 3),
            "max_pct": round(100 * float(np.nanmax(err)), 3),
            "slope_pct_per_100_frames": round(100 * 100 * float(slope), 4),
            "first_tenth_pct": round(100 * float(y[:k].mean()), 3),
            "last_tenth_pct": round(100 * float(y[-k:].mean()), 3)}


def distortion_check(scene, *, resolution: int = 128, frames=(0,)) -> dict:
    """Carve the reference masks of ``frames`` (k1 = -0.42 lenses), mesh, rasterise through the
    same cameras: per camera, the % of each reference mask the hull covers (and its error).
    Control: the same with the distortion dropped from the cameras (what ignoring it costs)."""
    from mvtrack.recon.config import CarvingConfig
    from mvtrack.recon.grid import VoxelGrid
    from mvtrack.recon.hull import reconstruct
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.volume import volume_from_silhouettes

    out = {}
    for name, floor, cams in (
        ("no floor clip", None, scene.cameras),
        ("floor_z = 0", 0.0, scene.cameras),
        ("distortion ignored, no floor clip", None, [c.replace(dist=np.zeros(5)) for c in scene.cameras]),
    ):
        rows = {c.name: [] for c in cams}
        for t in frames:
            masks = [scene.given_mask(c.name, t) for c in cams]
            lo, hi = volume_from_silhouettes(cams, masks, floor_z=floor, margin=0.02)
            grid = VoxelGrid.from_volume(lo, hi, resolution)
            hull = reconstruct(cams, masks, grid, carving=CarvingConfig(resolution=resolution))
            for c, m in zip(cams, masks, strict=True):
                r = silhouette(c, hull.vertices, hull.faces)
                rows[c.name].append(((r & m).sum() / m.sum(), (r ^ m).sum() / m.sum()))
        out[name] = {k: {"coverage_pct": round(100 * float(np.mean([a for a, _ in v])), 2),
                         "error_pct": round(100 * float(np.mean([b for _, b in v])), 2)} for k, v in rows.items()}
        out[name]["voxel_mm"] = round(1000 * grid.spacing, 1)
    return out


def per_camera(err: np.ndarray, cameras: list[str]) -> dict:
    return {c: {"mean_pct": round(100 * float(np.nanmean(err[:, i])), 3),
                "max_pct": round(100 * float(np.nanmax(err[:, i])), 3)} for i, c in enumerate(cameras)}


def _cpu() -> float:
    """CPU seconds of this process and its finished children."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def plot(frames_src, curves: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = min(3, len(curves))
    nrows = -(-len(curves) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6 * ncols, 3.4 * nrows), sharey=True, squeeze=False)
    axes = axes.ravel()
    for ax in axes[len(curves):]:
        ax.set_visible(False)
    for ax, (name, (err, cams)) in zip(axes, curves.items()):
        for i, c in enumerate(cams):
            ax.plot(frames_src, 100 * err[:, i], lw=0.9, label=c)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
    for ax in axes[::ncols]:
        ax.set_ylabel("silhouette error (% of mask)")
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?", default=str(ROOT.parent / "shared" / "realdata" / "uu-sitting-person"))
    ap.add_argument("--every", type=int, default=1, help="run every K-th frame (1: all)")
    ap.add_argument("--work", help="work directory (kept; the import is reused)")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--config", help="TOML overlaid on the preset, as `mvtrack run --config` (e.g. a [track] "
                    "option measured against the preset in another run); its stem names the run")
    ap.add_argument("--plot", default=str(PLOT), help=f"PNG of the per-frame error (default {PLOT})")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--copy", action="store_true",
                    help="import by copying (videos decoded to PNG) instead of linking")
    ap.add_argument("--no-consistency", action="store_true",
                    help="keep the mask components no hull voxel explains (the old behaviour)")
    ap.add_argument("--octree", action="store_true",
                    help="octree carving instead of the per-rig lookup table")
    ap.add_argument("--tolerance-px", type=float,
                    help="pin carving.tolerance_px (default: chosen from the data as `mvtrack run` does, "
                    "recon/auto.py: 0 on this set; 1 px made the hulls' silhouette error 7.8%% against 2.1%%)")
    ap.add_argument("--blas-threads", type=int, default=1, help=BLAS_THREADS_HELP)
    args = ap.parse_args()
    blas = set_blas_threads(args.blas_threads)
    global np
    import numpy as np
    from mvtrack.eval.evaluate import evaluate_run
    from mvtrack.recon.scene import Scene

    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline
    from mvtrack.rundir import RunDir
    from mvtrack.summary import stage_timings

    load_start = round(os.getloadavg()[0], 2)
    data = Path(args.data).resolve()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_studio_", dir="/tmp"))
    work.mkdir(parents=True, exist_ok=True)
    scene_dir = work / ("scene_copy" if args.copy else "scene")
    t_import = import_scene(data, scene_dir, link=not args.copy)
    if args.every > 1:
        sub = work / f"scene_every{args.every}"
        frames_src = subset_scene(scene_dir, sub, args.every)
        scene_dir = sub
    else:
        frames_src = list(range(Scene.open(scene_dir).n_frames))
    tag = args.preset + (f"_{Path(args.config).stem}" if args.config else "")
    run = work / f"run_{tag}_every{args.every}"
    if run.exists():
        shutil.rmtree(run)
    cfg = load_config(args.config, preset=args.preset)
    # few cameras with strong distortion: the octree's distorted cell bounds cost more than a
    # per-rig table of every voxel's pixel (built once per worker, ~0.5 s; 12 MB)
    cfg = dataclasses.replace(
        cfg,
        segmentation=dataclasses.replace(cfg.segmentation, method="plate",
                                         consistency=not args.no_consistency),
        carving=dataclasses.replace(cfg.carving, floor_z=0.0, lookup_table=not args.octree,
                                    tolerance_px=args.tolerance_px or 0.0),
        eval=dataclasses.replace(cfg.eval, overlay_videos=False))
    pinned = PINNED | ({"carving.tolerance_px"} if args.tolerance_px is not None else set())
    t0 = time.perf_counter()
    out, cpu = {"seconds": {}}, {}
    for stage in ("recon", "track", "eval"):  # one stage a call: CPU seconds per stage
        c0, w0 = _cpu(), time.perf_counter()
        o = run_pipeline(scene_dir, run, cfg, workers=args.workers, stages=(stage,), fixed=pinned)
        cpu[stage] = _cpu() - c0
        out[stage] = o[stage]
        out["seconds"].update(o["seconds"])
        if "auto" not in out:  # the first call chose: later calls keep its choice (no second probe)
            out["auto"] = o["auto"]
            out["auto_choice_wall_s"] = round(time.perf_counter() - w0 - o["seconds"][stage], 1)
            cfg = cfg.replace("carving", tolerance_px=o["auto"]["carving.tolerance_px"]["value"])
            pinned = pinned | {"carving.tolerance_px"}
    t_pipeline = time.perf_counter() - t0
    with RunDir(run) as rd:  # the later calls recorded the kept choice as "set by the user": the run's own record
        rd.update(auto=out["auto"])
    evaluate_run(run, scene=scene_dir, what="recon", config=cfg.eval)
    scene = Scene.open(scene_dir)
    cams = [c.name for c in scene.cameras]
    n = scene.n_frames
    track_ours = errors_from_csv(run / "eval" / "silhouette_error.csv", n, cams)
    hull_ours = errors_from_csv(run / "eval" / "recon" / "silhouette_error.csv", n, cams)
    track_ref = errors_vs_reference(run, "track", scene)
    hull_ref = errors_vs_reference(run, "recon", scene)
    unmoved = errors_of_unmoved_reference(run, scene)
    # control: the unmoved reference with the per-frame surface detail onto each hull (the
    # share of the silhouette score the snap to the hulls earns without any tracking)
    t0, c0 = time.perf_counter(), _cpu()
    ctl = control_runs(run, work / "controls", workers=args.workers or 2)["unmoved_detail"]
    evaluate_run(ctl, scene=scene_dir, config=cfg.eval)
    unmoved_detail = errors_from_csv(ctl / "eval" / "silhouette_error.csv", n, cams)
    unmoved_detail_ref = errors_vs_reference(ctl, "track", scene)
    t_ctl, c_ctl = time.perf_counter() - t0, _cpu() - c0
    run_em = work / f"run_{tag}_every{args.every}_em_only"
    t_em = track_without_detail(run, run_em, args.preset, args.config)
    em_ours = errors_from_csv(run_em / "eval" / "silhouette_error.csv", n, cams)
    em_ref = errors_vs_reference(run_em, "track", scene)
    plot(frames_src, {"visual hulls vs our silhouettes": (hull_ours, cams),
                      "tracked mesh vs our silhouettes": (track_ours, cams),
                      "EM meshes (no surface detail) vs our silhouettes": (em_ours, cams),
                      "reference mesh left unmoved vs our silhouettes": (unmoved, cams),
                      "reference unmoved + surface detail vs our silhouettes": (unmoved_detail, cams),
                      "tracked mesh vs reference masks": (track_ref, cams)},
         Path(args.plot), f"uu-sitting-person, {n} frames (every {args.every}), preset {tag}")
    distortion = distortion_check(scene, frames=sorted({0, n // 2, n - 1}))
    timings = stage_timings(out)
    grid = out["recon"]["grid"]
    tracked = out["track"]["frames"]
    recon_frames = [r for r in out["recon"]["frames"].values() if r.get("status") == "done"]
    steps = sorted({k for r in recon_frames for k in r["seconds"]})
    recon_steps = {k: round(float(np.mean([r["seconds"].get(k, 0.0) for r in recon_frames])), 4) for k in steps}
    recon_cpu = [r["cpu_seconds"] for r in recon_frames if "cpu_seconds" in r]
    dropped = {c: round(float(np.mean([r.get("dropped", {}).get(c, {}).get("pixels", 0) for r in recon_frames])), 1)
               for c in cams}
    print(json.dumps({
        "setup": f"uu-sitting-person, 4 cameras 644x486, {n} of 426 frames (every {args.every}th), preset "
                 f"{tag}, segmentation 'plate' from the videos + background plates, floor_z = 0, "
                 f"tolerance_px = {out['auto']['carving.tolerance_px']['value']:g} "
                 f"({'pinned' if args.tolerance_px is not None else 'chosen from the data'}), "
                 "volume from the silhouettes",
        "frames": n, "every": args.every,
        "grid": {"shape": grid["shape"], "spacing_mm": round(1000 * grid["spacing"], 2),
                 "volume_min": [round(x - grid["spacing"] / 2, 3) for x in grid["origin"]]},
        "import": {"mode": "copy (videos decoded to PNG)" if args.copy else "link",
                   "seconds": None if t_import is None else round(t_import, 2)},
        "segmentation": {"method": "plate", "consistency": cfg.segmentation.consistency,
                         "mean_pixels_dropped_per_frame": dropped,
                         "frames_recarved": sum(bool(r.get("recarved")) for r in recon_frames)},
        "carving": {"lookup_table": cfg.carving.lookup_table,
                    "tolerance_px": out["auto"]["carving.tolerance_px"]["value"]},
        "chosen_from_the_data": out["auto"],  # recon/auto.py: what run_pipeline chose (or kept)
        "pipeline_wall_s": round(t_pipeline, 1),  # the choice's probe included
        "auto_choice_wall_s": out["auto_choice_wall_s"],
        "load_average_at_start": load_start,
        "s_per_frame": {k: (round(v["s_per_frame"], 3) if v["s_per_frame"] is not None else None)
                        for k, v in timings.items()},
        "wall_s_per_frame": {k: (round(v["wall_s"] / n, 3) if v.get("wall_s") else None)
                             for k, v in timings.items()},
        "recon_steps_s_per_frame": recon_steps,
        "recon_cpu_s_per_frame": round(float(np.mean(recon_cpu)), 3) if recon_cpu else None,
        "cpu_s_per_frame": {k: round(v / n, 3) for k, v in cpu.items()},  # recon: workers' CPU included
        "blas_threads": blas,
        "distortion_check_reference_masks": distortion,
        "segmentation_iou_vs_reference": iou_per_camera(run, scene, frames_src),
        "hull_vs_our_silhouettes": drift(hull_ours, frames_src),
        "tracked_vs_our_silhouettes": drift(track_ours, frames_src),
        "hull_vs_reference_masks": drift(hull_ref, frames_src),
        "tracked_vs_reference_masks": drift(track_ref, frames_src),
        "unmoved_reference_vs_our_silhouettes": drift(unmoved, frames_src),
        "unmoved_reference_with_detail_vs_our_silhouettes": drift(unmoved_detail, frames_src),
        "unmoved_reference_with_detail_vs_reference_masks": drift(unmoved_detail_ref, frames_src),
        "unmoved_reference_with_detail_per_camera_vs_our_silhouettes": per_camera(unmoved_detail, cams),
        "controls_wall_s": round(t_ctl, 1), "controls_cpu_s": round(c_ctl, 1),
        "em_only_no_surface_detail": {"track_s_per_frame": round(t_em / n, 3),
                                      "tracked_vs_our_silhouettes": drift(em_ours, frames_src),
                                      "tracked_vs_reference_masks": drift(em_ref, frames_src),
                                      "per_camera_vs_our_silhouettes": per_camera(em_ours, cams)},
        "tracked_per_camera_vs_our_silhouettes": per_camera(track_ours, cams),
        "tracked_per_camera_vs_reference_masks": per_camera(track_ref, cams),
        "track_flagged_frames": sum(r.get("status") in ("no_data", "diverged") for r in tracked.values()),
        "plot": os.path.relpath(args.plot, ROOT),
        "config": args.config and Path(args.config).read_text(),
        "work_dir": str(work),
    }, indent=2))


if __name__ == "__main__":
    main()
