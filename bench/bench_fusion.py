"""Occupancy fusion vs the exact hull on camouflaged subjects (issue 16).

Synthesises the dancer (8 cameras on a ring, or ``--cameras C``, 640x480, png frames or ``--format mp4``
videos, frames from the first) clean
(plain plate, no degradation: the pipeline bench's dancer) and over a cluttered, multi-coloured
plate with floor shadows at camouflage 0, 0.3 and 0.6 (``data_synth``: ``clutter=1``,
``shadows=0.6``, ``camouflage=S``). Each frame is segmented from the videos and plates
(``segmentation.method = "plate"``; the thresholded masks and the foreground probabilities,
``recon.foreground``), then reconstructed by ``recon.hull.FrameReconstructor`` (what
``mvtrack recon`` computes, 128 voxels along the scene's longest side) with
``carving.method = "exact"`` and ``"probabilistic"`` (``recon.fusion``). Per scene and method:

- segmentation per view against ``gt/masks``: false negatives and false positives as % of the
  true silhouette area (mean over frames, then the worst view);
- hull silhouette error against ``gt/masks`` (|rendered XOR truth| / |truth|, per view and frame),
  hull false negatives and false positives (% of the true silhouette area): mean over views and
  frames, and the worst view's mean;
- volume IoU of the hull mesh against the true mesh, both voxelised on the recon grid;
- seconds per frame (wall and CPU of this process): the probabilities, and the reconstruction.

A fourth scene, ``view_miss`` (given masks: in every frame one random view's mask loses a disk of a limb),
scores what the carving variants do with a confident miss. Variants (``VARIANTS``): ``exact``, ``exact_k1``
(``max_outside = 1``: the k-of-n tolerance, a voxel outside one camera's silhouette is kept),
``probabilistic`` (the fusion with the plate check: a view whose plate model fails it near its mask
fuses its binary mask; per view the % of frames it was trusted) and ``probabilistic_unchecked``
(every view's probabilities, the fusion before the check); not run by default,
``probabilistic_former_prior`` (the fusion with the false-positive prior of the rule before
c7e5262: all the other C - 1 views' certain foreground weighs ``7 log 2`` on every rig, fp = 0.20
on 4 views; the same as ``probabilistic`` on 8). Given masks carry no probabilities: the fusion is
the exact hull on them.

``--track METHOD ...`` also tracks those variants' hulls with the default configs, as
``bench_realmotion.py``'s ``default`` row (the tracked vertex error against the true mesh, % of
the subject's height). ``--from-meshes SEQ.npz --up y`` renders a mesh sequence instead (the crane:
``../shared/realdata/vlasic-crane/crane.npz``), ``--frames`` evenly spaced frames of the whole sequence.

Usage: ``python bench/bench_fusion.py [--frames 12] [--format png] [--camouflage 0 0.3 0.6] [--view-miss 1]
[--from-meshes SEQ.npz --up y] [--cameras 8] [--methods exact probabilistic] [--track exact probabilistic]
[--work DIR] [--out J]``.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_recon import iou, voxelize

# carving variants side by side: the exact hull, the exact hull with a one-view tolerance (k-of-n:
# a voxel outside one camera's silhouette is kept), the occupancy fusion
# the occupancy fusion with the plate check (a view whose plate model fails it near its mask fuses its
# binary mask: the default of ``method = "probabilistic"``) and without it (every view's probabilities)
VARIANTS = {"exact": {"method": "exact"}, "exact_k1": {"method": "exact", "max_outside": 1},
            "probabilistic": {"method": "probabilistic"},
            "probabilistic_unchecked": {"method": "probabilistic", "plate_check": False},
            "probabilistic_former_prior": {"method": "probabilistic", "false_positive": "former"}}
DEFAULT_VARIANTS = ["exact", "exact_k1", "probabilistic", "probabilistic_unchecked"]


def former_false_positive(n_cameras: int, false_negative: float = 1e-4) -> float:
    """The default false-positive prior before c7e5262: certain foreground in all the other C - 1
    views weighs ``7 log 2`` on every rig (0.20 on 4 views, 0.5 on 8, 0.72 on 16)."""
    return float((1 - false_negative) * np.exp(-7 * np.log(2.0) / max(n_cameras - 1, 1)))


def carving_kwargs(method: str, n_cameras: int) -> dict:
    kw = dict(VARIANTS[method])
    if kw.get("false_positive") == "former":
        kw["false_positive"] = former_false_positive(n_cameras)
    return kw


def score_scene(root: Path, methods, frames: int, resolution: int, *, given: bool = False,
                track_methods=()) -> dict:
    from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
    from mvtrack.recon.foreground import checked_probability
    from mvtrack.recon.frames import make_grid
    from mvtrack.recon.hull import FrameReconstructor
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.scene import Scene
    from mvtrack.recon.segment import Segmenter

    scene = Scene.open(root)
    seg = SegmentationConfig(method="given" if given else "plate")
    grid = make_grid(scene, CarvingConfig(resolution=resolution), segmentation=seg)
    segmenter = Segmenter(scene, seg)
    recs = {m: FrameReconstructor(scene.cameras, grid, segmentation=seg,
                                  carving=CarvingConfig(resolution=resolution, **carving_kwargs(m, len(scene.cameras))),
                                  meshing=MeshingConfig())
            for m in methods}
    n_cam = len(scene.cameras)
    seg_fn, seg_fp = np.zeros((frames, n_cam)), np.zeros((frames, n_cam))
    out = {m: {"err": np.zeros((frames, n_cam)), "fn": np.zeros((frames, n_cam)), "fp": np.zeros((frames, n_cam)),
               "iou": [], "wall": [], "cpu": []} for m in methods}
    kept = {m: {"hulls": {}, "obs": {}, "truth": []} for m in track_methods}
    prob_wall, prob_cpu = [], []
    trusted, share = np.zeros((frames, n_cam), bool), np.zeros((frames, n_cam))
    for t in range(frames):
        w0, c0 = time.perf_counter(), time.process_time()
        triples = [segmenter.mask_probability_check(c.name, t) for c in scene.cameras]
        prob_wall.append(time.perf_counter() - w0)
        prob_cpu.append(time.process_time() - c0)
        masks, raw = [p[0] for p in triples], [p[1] for p in triples]
        checked = [checked_probability(m, p, chk) for m, p, chk in triples]
        for c, (_m, _p, chk) in enumerate(triples):
            trusted[t, c] = chk is None or chk.trusted
            share[t, c] = np.nan if chk is None else chk.share
        gts = [scene.gt_mask(c.name, t) for c in scene.cameras]
        for c, (m, g) in enumerate(zip(masks, gts, strict=True)):
            seg_fn[t, c] = (g & ~m).sum() / g.sum()
            seg_fp[t, c] = (m & ~g).sum() / g.sum()
        v_true, f_true = scene.gt_mesh(t)
        truth = voxelize(v_true, f_true, grid)
        for m in methods:
            w0, c0 = time.perf_counter(), time.process_time()
            probs = checked if recs[m].carving.plate_check else raw
            hull = recs[m](masks, probabilities=probs, frame=t).hull
            out[m]["wall"].append(time.perf_counter() - w0)
            out[m]["cpu"].append(time.process_time() - c0)
            if m in kept:
                kept[m]["hulls"][t] = (hull.vertices, hull.faces)
                kept[m]["obs"][t] = (hull.points, hull.point_normals)
            for c, (cam, g) in enumerate(zip(scene.cameras, gts, strict=True)):
                r = silhouette(cam, hull.vertices, hull.faces)
                out[m]["err"][t, c] = (r ^ g).sum() / g.sum()
                out[m]["fn"][t, c] = (g & ~r).sum() / g.sum()
                out[m]["fp"][t, c] = (r & ~g).sum() / g.sum()
            out[m]["iou"].append(iou(voxelize(hull.vertices, hull.faces, grid), truth))
    pct = lambda x: round(100 * float(x), 2)  # noqa: E731
    row = {
        "frames": frames, "grid": list(grid.shape), "voxel_mm": round(1000 * grid.spacing, 1),
        "segmentation_fn_pct_per_view": [pct(x) for x in seg_fn.mean(0)],
        "segmentation_fp_pct_per_view": [pct(x) for x in seg_fp.mean(0)],
        "segmentation_fn_pct_worst_view": pct(seg_fn.mean(0).max()),
        "segmentation_fp_pct_worst_view": pct(seg_fp.mean(0).max()),
        "probabilities_s_per_frame": round(float(np.mean(prob_wall)), 3),
        "probabilities_cpu_s_per_frame": round(float(np.mean(prob_cpu)), 3),
        # the plate check (recon.foreground.plate_check): % of the frames each view was trusted in,
        # and the band's share below the background model's median (mean, max over frames)
        "plate_check_trusted_pct_per_view": [pct(x) for x in trusted.mean(0)],
        "plate_check_trusted_pct": pct(trusted.mean()),
        "plate_check_share_mean": None if np.isnan(share).all() else round(float(np.nanmean(share)), 4),
        "plate_check_share_max": None if np.isnan(share).all() else round(float(np.nanmax(share)), 4),
    }
    for m in methods:
        o = out[m]
        row[m] = {
            "hull_sil_error_pct_mean": pct(o["err"].mean()),
            "hull_sil_error_pct_median_frame": pct(np.median(o["err"].mean(1))),
            "hull_sil_error_pct_worst_view": pct(o["err"].mean(0).max()),
            "hull_fn_pct_mean": pct(o["fn"].mean()), "hull_fn_pct_worst_view": pct(o["fn"].mean(0).max()),
            "hull_fp_pct_mean": pct(o["fp"].mean()), "hull_fp_pct_worst_view": pct(o["fp"].mean(0).max()),
            "hull_sil_error_pct_per_view": [pct(x) for x in o["err"].mean(0)],
            "volume_iou_mean": round(float(np.mean(o["iou"])), 4), "volume_iou_min": round(float(np.min(o["iou"])), 4),
            "recon_s_per_frame": round(float(np.mean(o["wall"])), 3),
            "recon_cpu_s_per_frame": round(float(np.mean(o["cpu"])), 3),
        }
    if track_methods:
        truth = np.stack([scene.gt_mesh(t)[0] for t in range(frames)])
        lo = grid.origin - 0.5 * grid.spacing
        bounds = (lo, lo + grid.spacing * np.asarray(grid.shape, dtype=float))
        fps = float(scene.fps or 25.0)
        for m in track_methods:
            row[m]["tracked"] = track_hulls(kept.pop(m), truth, bounds, fps)
    return row


def track_hulls(kept: dict, truth: np.ndarray, bounds, fps: float) -> dict:
    """Vertex error of the geometry-only tracker on these hulls, as bench_realmotion's
    ``geometry_only`` row (``track``: reference, SequenceTracker, temporal smoothing; ``metrics``:
    each tracked vertex against its nearest truth vertex at the reference frame, % of the
    subject's height). The hulls are compared without the appearance anchors: these hulls come
    without a run folder of videos for them, and the anchors choose where on a hull a vertex
    sits, not which hull is nearer the truth."""
    from bench_realmotion import metrics, track

    frames = sorted(kept["hulls"])
    c0 = time.process_time()
    ref, meta, out, _em, recs, secs = track(frames, kept["obs"], kept["hulls"], bounds, (), fps,
                                            options={"appearance_weight": 0.0})
    cpu = (time.process_time() - c0) / len(frames)
    meta.pop("raw_vertices", None)
    row = metrics(ref, meta, out, recs, secs, truth, frames)
    row["track_cpu_s_per_frame"] = round(cpu, 3)
    return row


def fusion_headline(results: dict, subject: str, fmt: str, cameras: int = 8) -> dict | None:
    """The headline record: hull silhouette error against gt/masks of each variant on the
    camouflage-0.3 scene (the issue's target: <= 3%); None without that scene."""
    from common import headline

    name = next((n for n in results if n.endswith("_clutter_shadows_camouflage0.3")), None)
    if name is None:
        return None
    r = results[name]
    rows = [{"method": f"ours, {m}", "value": r[m]["hull_sil_error_pct_mean"],
             "s_per_frame": r[m]["recon_cpu_s_per_frame"], "frames": f"0-{r['frames'] - 1}"}
            for m in VARIANTS if m in r]
    rig = "" if cameras == 8 else f", {cameras} cameras"
    return headline(f"{subject}, {name}: hull vs gt ({fmt} frames{rig})",
                    "hull silhouette error vs gt/masks, % of the true area (CPU s/frame)", rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--camouflage", type=float, nargs="+", default=[0.0, 0.3, 0.6])
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--no-clean", dest="clean", action="store_false", help="skip the clean dancer")
    ap.add_argument("--view-miss", type=float, default=1.0,
                    help="strength of the view_miss scene (given masks, one view's limb disk dropped in this "
                         "fraction of the frames; 0 skips it)")
    ap.add_argument("--format", choices=["mp4", "png"], default="png",
                    help="colour frames: png (lossless, default) or mp4 (the codec's artefacts on the cluttered "
                         "plate become segmentation false positives)")
    ap.add_argument("--from-meshes", metavar="SEQ.npz",
                    help="a mesh sequence instead of the dancer (e.g. the crane: vertices (T, V, 3), faces (F, 3)); "
                         "--frames evenly spaced frames spanning the whole sequence, from its first")
    ap.add_argument("--up", choices=["z", "y"], default="z", help="up axis of --from-meshes")
    ap.add_argument("--methods", nargs="+", choices=list(VARIANTS), default=DEFAULT_VARIANTS,
                    help=f"carving variants to run (default: {' '.join(DEFAULT_VARIANTS)})")
    ap.add_argument("--cameras", type=int, default=8, help="cameras on the ring (default 8)")
    ap.add_argument("--track", nargs="*", choices=list(VARIANTS), default=[], metavar="METHOD",
                    help="also track these variants' hulls with the default configs (bench_realmotion's default "
                         "row) and score the vertex error against the true mesh")
    ap.add_argument("--work", help="work directory (kept)")
    ap.add_argument("--out", help="also write the JSON here (run_all stores a run under this name's stem when it "
                                  "lies in bench/out: bench_fusion_crane, bench_fusion_mp4, ...)")
    args = ap.parse_args()

    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_fusion_"))
    work.mkdir(parents=True, exist_ok=True)
    if args.from_meshes:
        from mvtrack.data_synth.scenes import scene_from_sequence
        from mvtrack.recon.fileio import load_npz

        data = load_npz(Path(args.from_meshes))
        picked = np.unique(np.linspace(0, len(data["vertices"]) - 1, args.frames).round().astype(int))
        subject = Path(args.from_meshes).stem
        truth = scene_from_sequence(data["vertices"][picked], data["faces"], name=subject, up=args.up)
        args.frames = truth.n_frames
    else:
        subject, picked = "dancer", np.arange(args.frames)
        truth = make_scene("dancer", n_frames=args.frames, seed=0)
    cams = ring_rig(args.cameras, width=640, height=480, volume=truth.volume)
    scenes = ({f"{subject}_clean": ""} if args.clean else {}) | {
        f"{subject}_clutter_shadows_camouflage{s:g}": f"shadows=0.6,clutter=1,camouflage={s:g}"
        for s in args.camouflage}
    if args.view_miss > 0:
        scenes[f"{subject}_view_miss{args.view_miss:g}"] = f"view_miss={args.view_miss:g}"
    methods = tuple(m for m in VARIANTS if m in args.methods or m in args.track)
    track_methods = tuple(m for m in methods if m in args.track)
    load = round(os.getloadavg()[0], 2)
    results = {}
    for name, degrade in scenes.items():
        root = work / name
        t0 = time.perf_counter()
        write_scene(root, truth, cams, degrade=degrade or None, formats=(args.format,), seed=0, workers=2)
        synth_s = time.perf_counter() - t0
        given = "view_miss" in degrade
        if not given:
            shutil.rmtree(root / "masks", ignore_errors=True)  # segment the videos, not given masks
        results[name] = {"degrade": degrade or "none", "synth_s": round(synth_s, 1),
                         "segmentation": "given" if given else "plate",
                         **score_scene(root, methods, args.frames, args.resolution, given=given,
                                       track_methods=track_methods)}
    setup = (f"{subject}, {args.frames} frames from the first"
             + (f" (source frames {picked.tolist()})" if args.from_meshes else "")
             + f", {args.cameras} cameras 640x480 ring, {args.format} frames, "
             "plate segmentation (given masks for view_miss), "
             f"FrameReconstructor at {args.resolution} voxels, " + " / ".join(methods)
             + (f"; tracked with the default configs: {' / '.join(track_methods)}" if track_methods else ""))
    from common import code_version

    text = json.dumps({
        "setup": setup, "git": code_version(), "headline": fusion_headline(results, subject, args.format, args.cameras),
        "load_average_at_start": load, "work_dir": str(work) if args.work else None, "results": results,
    }, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    if not args.work:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
