"""The Middlebury dino (16 calibrated views, real static object): carving and reprojection.

Imports the set (``mvtrack import middlebury``, reference silhouettes as ``masks/``), computes the
volume of interest from the silhouettes (``recon.volume``; the dino's world has no floor: no
clip), carves and meshes it (``recon.hull.reconstruct``, the pipeline's recon) at about 150
voxels along the volume's longest side, and rasterises the mesh back through every camera.
Per camera: **coverage** (% of the silhouette's pixels inside the reprojected hull; issue 9
asks >= 99%), false positives and silhouette error (|rendered XOR mask| / |mask|), IoU, and
where the missed pixels lie (share within 1, 2, 4 px of the silhouette's outline).

Variants (``--variants``): the exact visual hull, and with a one-pixel (and 1.5 px) silhouette
tolerance (``CarvingConfig.tolerance_px``; snapping the vertices onto the continuous fused
distance, measured here before, left the product: docs/recon.md):
the reference silhouettes disagree with the calibration by about a pixel, and most of what the
exact hull misses is not reachable by any hull of these masks. ``--explain`` measures that per
camera: for every missed pixel, points along its ray (inside the volume) are tested against
every other camera's continuous silhouette distance; the pixel is *reachable* when some point
is inside all of them, else the smallest silhouette dilation (px) that would make it so is
recorded.

Twice: from the reference silhouettes, and from our own segmentation of the images. The
background is black, so the plate model gets a constant black plate per camera
(``background/<camera>.png`` all zeros, written into a copy of the scene made of symbolic
links): ``segmentation.method = "plate"`` then keeps pixels whose RMS colour exceeds
``color_threshold * min_std`` grey levels (the shadow test never fires on a black plate),
followed by the usual morphology and hole filling. Two thresholds by default: the config's
default 5 (15 grey levels), and 8 (24 grey levels): the backdrop is dark grey cloth, not black,
and its lit folds pass 15 grey levels in some views. Each threshold alone and then refined by
GrabCut (``segmentation.refine = "grabcut"``, ``recon/segment.py``; ``--refines``): in view
dinoSR0006 a lit fold of the backdrop touches the top of the dino at 24 grey levels, which the
consistency filter below cannot drop (one component with the dino); the cut follows the strong
edge between the bright plaster and the dim cloth. Our masks are also compared with the
reference ones (IoU per camera), raw and after the reference recipe's own post-processing
(dilate 10 px, erode 7 px: the reference silhouettes are 3 px fatter than the object by design,
which alone costs about 3% of IoU). Last, our masks as ``mvtrack recon`` scores them: after its
multi-view consistency filter (``recon/consistency.py``: mask components the first hull does not
explain are dropped; ``--no-consistency`` skips it).

Our segmentation is also scored through the occupancy fusion of its foreground probabilities
(``carving.method = "probabilistic"``, ``recon/fusion.py``; 1 px tolerance): coverage against
our masks, as the other variants; with the plate check (``tolerance_1px_probabilistic``: a view
whose plate model fails ``recon.foreground.plate_check`` fuses its mask; the checks per camera
recorded) and without (``tolerance_1px_probabilistic_unchecked``).

Usage: ``python bench/bench_realdata_dino.py [DATA] [--resolution 150] [--work DIR] [--out J] [--explain]
[--thresholds 5 8] [--refines none grabcut]``
(DATA default: ``../shared/realdata/middlebury-dino-sparse-ring`` relative to the repo root).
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

ROOT = Path(__file__).resolve().parent.parent


def import_scene(data: Path, scene: Path) -> None:
    from mvtrack.cli import main as cli

    if (scene / "scene.json").is_file():
        return
    rc = cli(["import", "middlebury", str(data), str(scene), "-q",
              "--masks", str(data / "reference_silhouettes")])
    if rc != 0:
        raise SystemExit(f"import failed ({rc})")


def black_plate_scene(scene: Path, out: Path) -> Path:
    """``scene`` without masks, plus an all-black plate per camera (symbolic links otherwise)."""
    from mvtrack.recon.calibration import read_calibration
    from mvtrack.recon.fileio import write_png

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name in ("calibration.json", "images", "scene.json"):
        os.symlink(scene / name, out / name)
    for cam in read_calibration(scene / "calibration.json"):
        write_png(out / "background" / f"{cam.name}.png", np.zeros((cam.height, cam.width, 3), np.uint8))
    return out


VARIANTS = {
    "exact": ({"tolerance_px": 0.0}, {}),
    "tolerance_1px": ({"tolerance_px": 1.0}, {}),
    "tolerance_1.5px": ({"tolerance_px": 1.5}, {}),
}


def score(cameras, masks, resolution: int, *, carving_kw=None, meshing_kw=None, explain=False,
          probabilities=None) -> dict:
    """Volume, carving, meshing and per-camera reprojection scores of one set of masks (with
    ``probabilities``, the hull of the masks the occupancy fusion repaired, ``recon.fusion``)."""
    import scipy.ndimage as ndi
    from mvtrack.recon.config import CarvingConfig, MeshingConfig
    from mvtrack.recon.grid import VoxelGrid
    from mvtrack.recon.hull import reconstruct
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.volume import volume_from_silhouettes

    t0 = time.perf_counter()
    lo, hi = volume_from_silhouettes(cameras, masks, margin=0.005)
    t1 = time.perf_counter()
    grid = VoxelGrid.from_volume(lo, hi, resolution)
    carving = CarvingConfig(resolution=resolution, **(carving_kw or {}))
    meshing = MeshingConfig(**(meshing_kw or {}))
    hull_masks = masks
    if probabilities is not None:
        from mvtrack.recon.fusion import repaired_masks

        hull_masks = repaired_masks(cameras, masks, probabilities, grid, carving)[0]
    hull = reconstruct(cameras, hull_masks, grid, carving=carving, meshing=meshing)
    t2 = time.perf_counter()
    rows, near, n_miss = [], np.zeros(3), 0
    for cam, m in zip(cameras, masks, strict=True):
        r = silhouette(cam, hull.vertices, hull.faces)
        n = m.sum()
        miss = m & ~r
        depth = ndi.distance_transform_edt(m)[miss]  # px from the missed pixel to the outline
        near += [(depth <= b).sum() for b in (1, 2, 4)]
        n_miss += int(miss.sum())
        rows.append({"camera": cam.name,
                     "coverage_pct": round(100 * float((r & m).sum() / n), 2),
                     "false_pos_pct": round(100 * float((r & ~m).sum() / n), 2),
                     "error_pct": round(100 * float((r ^ m).sum() / n), 2),
                     "iou": round(float((r & m).sum() / (r | m).sum()), 4),
                     "mask_touches_border": bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())})
        if explain:
            rows[-1].update(explain_misses(cameras, masks, cam, miss, lo, hi))
    cov = np.array([r["coverage_pct"] for r in rows])
    pts = grid.world_from_voxel(np.argwhere(hull.occupancy).astype(float))
    return {
        "carving": {"tolerance_px": carving.tolerance_px, "method": carving.method},
        "volume_min": [round(float(x), 4) for x in lo], "volume_max": [round(float(x), 4) for x in hi],
        "hull_min": [round(float(x), 4) for x in pts.min(0)], "hull_max": [round(float(x), 4) for x in pts.max(0)],
        "grid": list(grid.shape), "voxel_mm": round(1000 * grid.spacing, 3),
        "volume_s": round(t1 - t0, 2), "recon_s": round(t2 - t1, 2),
        "carve_s": round(hull.seconds["carve"], 2), "mesh_s": round(hull.seconds["mesh"], 2),
        "mesh_vertices": int(len(hull.vertices)),
        "coverage_min_pct": float(cov.min()), "coverage_mean_pct": round(float(cov.mean()), 2),
        "cameras_below_99pct": int((cov < 99).sum()),
        "false_pos_max_pct": float(max(r["false_pos_pct"] for r in rows)),
        "false_pos_mean_pct": round(float(np.mean([r["false_pos_pct"] for r in rows])), 2),
        "error_mean_pct": round(float(np.mean([r["error_pct"] for r in rows])), 2),
        "missed_px": n_miss,
        "missed_within_1_2_4_px_of_outline_pct": [round(100 * float(x) / max(n_miss, 1), 1) for x in near],
        "per_camera": rows,
    }


def explain_misses(cameras, masks, cam, miss, lo, hi, steps: int = 1600) -> dict:
    """Whether any hull of these masks could cover ``cam``'s missed pixels (see module doc)."""
    from mvtrack.geometry import mask_signed_distance, sample_bilinear
    from mvtrack.recon.carve import project_points

    if not miss.any():
        return {"missed_reachable_pct": None, "dilation_needed_px_median": None}
    others = [(c, mask_signed_distance(m)) for c, m in zip(cameras, masks, strict=True) if c.name != cam.name]
    uv = np.argwhere(miss)[:, ::-1].astype(float)
    origin, direction = cam.pixel_rays(uv)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    reach = np.linalg.norm(corners - cam.center, axis=1)
    need = np.full(len(uv), np.inf)
    for t in np.linspace(reach.min(), reach.max(), steps):  # 0.1 mm steps on the dino
        p = origin + t * direction
        worst = np.full(len(uv), -np.inf)
        for c, dimg in others:
            u, v, z = project_points(c, p[:, 0], p[:, 1], p[:, 2])
            seen = (z > 0) & (u >= 0) & (u <= c.width - 1) & (v >= 0) & (v <= c.height - 1)
            worst[seen] = np.maximum(worst[seen], -sample_bilinear(dimg, np.stack([u[seen], v[seen]], axis=-1)))
        in_volume = np.all((p >= lo) & (p <= hi), axis=1)
        need = np.minimum(need, np.where(in_volume, worst, np.inf))
    return {"missed_reachable_pct": round(100 * float((need <= 0).mean()), 1),
            "dilation_needed_px_median": round(float(np.median(need)), 2),
            "dilation_needed_px_p90": round(float(np.quantile(need, 0.9)), 2)}


def consistency_cleaned(cameras, masks, resolution: int, carving_kw=None) -> tuple[list[np.ndarray], int]:
    """Masks without the components the hull does not explain, as ``mvtrack recon`` does
    (``segmentation.consistency``, ``recon/consistency.py``); and the pixels dropped."""
    from mvtrack.recon.config import CarvingConfig
    from mvtrack.recon.consistency import consistent_masks
    from mvtrack.recon.grid import VoxelGrid
    from mvtrack.recon.hull import reconstruct
    from mvtrack.recon.volume import volume_from_silhouettes

    lo, hi = volume_from_silhouettes(cameras, masks, margin=0.005)
    grid = VoxelGrid.from_volume(lo, hi, resolution)
    hull = reconstruct(cameras, masks, grid, carving=CarvingConfig(resolution=resolution, **(carving_kw or {})))
    cleaned, reports = consistent_masks(cameras, masks, hull.occupancy, grid)
    return cleaned, int(sum(r.pixels for r in reports.values()))


def middlebury_post(mask: np.ndarray) -> np.ndarray:
    """The reference recipe's morphology: dilate by 10 px, then erode by 7 px (square)."""
    import cv2

    u8 = cv2.dilate(mask.astype(np.uint8), np.ones((21, 21), np.uint8))
    return cv2.erode(u8, np.ones((15, 15), np.uint8)).astype(bool)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?",
                    default=str(ROOT.parent / "shared" / "realdata" / "middlebury-dino-sparse-ring"))
    ap.add_argument("--resolution", type=int, default=150)
    ap.add_argument("--work", help="work directory (kept)")
    ap.add_argument("--out", help="also write the JSON here (run_all stores a run under this name's stem when it "
                                  "lies in bench/out: bench_realdata_dino_fusion)")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[5.0, 8.0],
                    help="segmentation color_threshold values to run (x min_std = grey levels)")
    ap.add_argument("--refines", nargs="+", default=["none", "grabcut"], choices=["none", "grabcut"],
                    help="segmentation.refine values to run with every threshold")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS),
                    help="carving/meshing variants scored on the reference silhouettes")
    ap.add_argument("--ours-variants", nargs="+", default=["exact", "tolerance_1px"],
                    choices=list(VARIANTS), help="variants scored on our own segmentation")
    ap.add_argument("--no-consistency", dest="consistency", action="store_false",
                    help="skip scoring our masks after the pipeline's multi-view consistency filter")
    ap.add_argument("--explain", action="store_true",
                    help="per camera, how many missed pixels any hull of the masks could cover (~1 min)")
    args = ap.parse_args()

    from mvtrack.recon.config import SegmentationConfig
    from mvtrack.recon.foreground import checked_probability
    from mvtrack.recon.scene import Scene
    from mvtrack.recon.segment import Segmenter

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_dino_", dir="/tmp"))
    scene_dir = work / "scene"
    import_scene(Path(args.data).resolve(), scene_dir)
    scene = Scene.open(scene_dir)
    cams = scene.cameras
    reference = [scene.given_mask(c.name, 0) for c in cams]
    ref_results = {}
    for name in args.variants:
        carving_kw, meshing_kw = VARIANTS[name]
        ref_results[name] = score(cams, reference, args.resolution, carving_kw=carving_kw, meshing_kw=meshing_kw,
                                  explain=args.explain and name == "exact")

    black = Scene.open(black_plate_scene(scene_dir, work / "scene_black_plate"))
    ours_results = {}
    for threshold, refine in [(t, r) for t in args.thresholds for r in args.refines]:
        t0 = time.perf_counter()
        seg = Segmenter(black, SegmentationConfig(method="plate", color_threshold=threshold, refine=refine))
        triples = [seg.mask_probability_check(c.name, 0) for c in cams]
        ours, raw = [m for m, _, _ in triples], [p for _, p, _ in triples]
        probs = [checked_probability(m, p, chk) for m, p, chk in triples]  # the plate check (the default)
        t_seg = time.perf_counter() - t0
        ious = [float((a & b).sum() / (a | b).sum()) for a, b in zip(ours, reference, strict=True)]
        post = [middlebury_post(a) for a in ours]
        ious_post = [float((a & b).sum() / (a | b).sum()) for a, b in zip(post, reference, strict=True)]
        key = f"color_threshold {threshold:g} ({threshold * SegmentationConfig().min_std:g} grey levels)"
        if refine != "none":
            key += f", refine {refine}"
        ours_results[key] = {
            "segmentation_s": round(t_seg, 2),
            "iou_vs_reference_masks": {"min": round(min(ious), 4), "mean": round(float(np.mean(ious)), 4)},
            "iou_vs_reference_masks_after_their_dilate10_erode7": {
                "min": round(min(ious_post), 4), "mean": round(float(np.mean(ious_post)), 4)},
            # recon.foreground.plate_check per camera: trusted views fuse their probabilities
            "plate_check": {c.name: chk.record() for c, (_m, _p, chk) in zip(cams, triples, strict=True)},
            "plate_check_trusted_views": int(sum(chk.trusted for _m, _p, chk in triples)),
        }
        for name in args.ours_variants:
            carving_kw, meshing_kw = VARIANTS[name]
            ours_results[key][name] = score(cams, ours, args.resolution, carving_kw=carving_kw, meshing_kw=meshing_kw)
        # the occupancy fusion of the foreground probabilities (carving.method = "probabilistic")
        ours_results[key]["tolerance_1px_probabilistic"] = score(
            cams, ours, args.resolution, carving_kw={"tolerance_px": 1.0, "method": "probabilistic"},
            probabilities=probs)
        # every view's probabilities (without the plate check)
        ours_results[key]["tolerance_1px_probabilistic_unchecked"] = score(
            cams, ours, args.resolution, carving_kw={"tolerance_px": 1.0, "method": "probabilistic"},
            probabilities=raw)
        if args.consistency:  # what the pipeline scores: masks cleaned by the first hull
            name = args.ours_variants[-1]
            carving_kw, meshing_kw = VARIANTS[name]
            cleaned, dropped = consistency_cleaned(cams, ours, args.resolution, carving_kw)
            result = score(cams, cleaned, args.resolution, carving_kw=carving_kw, meshing_kw=meshing_kw)
            result["pixels_dropped"] = dropped
            ious = [float((a & b).sum() / (a | b).sum()) for a, b in zip(cleaned, reference, strict=True)]
            result["iou_vs_reference_masks"] = {"min": round(min(ious), 4), "mean": round(float(np.mean(ious)), 4)}
            ours_results[key][f"{name}_consistency_filtered"] = result
    text = json.dumps({
        "setup": f"Middlebury dinoSparseRing, 16 cameras 640x480, {args.resolution} voxels along the "
                 "longest side of the volume computed from the silhouettes, recon.hull.reconstruct "
                 "(octree carving, fused signed distance, marching cubes), mesh rasterised back",
        "target": "coverage >= 99% of every camera's silhouette",
        "reference_silhouettes": ref_results,
        "our_segmentation_black_plate": ours_results,
        "work_dir": str(work),
    }, indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
