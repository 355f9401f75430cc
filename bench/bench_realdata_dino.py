"""The Middlebury dino (16 calibrated views, real static object): carving and reprojection.

Imports the set (``mvtrack import middlebury``, reference silhouettes as ``masks/``), computes the
volume of interest from the silhouettes (``recon.volume``; the dino's world has no floor: no
clip), carves and meshes it (``recon.hull.reconstruct``, the pipeline's recon) at about 150
voxels along the volume's longest side, and rasterises the mesh back through every camera.
Per camera: **coverage** (% of the silhouette's pixels inside the reprojected hull; issue 9
asks >= 99%), false positives and silhouette error (|rendered XOR mask| / |mask|), IoU.

Twice: from the reference silhouettes, and from our own segmentation of the images. The
background is black, so the plate model gets a constant black plate per camera
(``background/<camera>.png`` all zeros, written into a copy of the scene made of symbolic
links): ``segmentation.method = "plate"`` then keeps pixels whose RMS colour exceeds
``color_threshold * min_std`` grey levels (the shadow test never fires on a black plate),
followed by the usual morphology and hole filling. Two thresholds by default: the config's
default 5 (15 grey levels), and 8 (24 grey levels): the backdrop is dark grey cloth, not black,
and its lit folds pass 15 grey levels in some views. Our masks are also compared with the
reference ones (IoU per camera).

Usage: ``python bench/bench_realdata_dino.py [DATA] [--resolution 150] [--work DIR]``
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
    from recon.calibration import read_calibration
    from recon.fileio import write_png

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for name in ("calibration.json", "images", "scene.json"):
        os.symlink(scene / name, out / name)
    for cam in read_calibration(scene / "calibration.json"):
        write_png(out / "background" / f"{cam.name}.png", np.zeros((cam.height, cam.width, 3), np.uint8))
    return out


def score(cameras, masks, resolution: int) -> dict:
    """Volume, carving, meshing and per-camera reprojection scores of one set of masks."""
    from recon.config import CarvingConfig
    from recon.grid import VoxelGrid
    from recon.hull import reconstruct
    from recon.raster import silhouette
    from recon.volume import volume_from_silhouettes

    t0 = time.perf_counter()
    lo, hi = volume_from_silhouettes(cameras, masks, margin=0.005)
    t1 = time.perf_counter()
    grid = VoxelGrid.from_volume(lo, hi, resolution)
    carving = CarvingConfig(resolution=resolution)
    hull = reconstruct(cameras, masks, grid, carving=carving)
    t2 = time.perf_counter()
    rows = []
    for cam, m in zip(cameras, masks, strict=True):
        r = silhouette(cam, hull.vertices, hull.faces)
        n = m.sum()
        rows.append({"camera": cam.name,
                     "coverage_pct": round(100 * float((r & m).sum() / n), 2),
                     "false_pos_pct": round(100 * float((r & ~m).sum() / n), 2),
                     "error_pct": round(100 * float((r ^ m).sum() / n), 2),
                     "iou": round(float((r & m).sum() / (r | m).sum()), 4),
                     "mask_touches_border": bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())})
    cov = np.array([r["coverage_pct"] for r in rows])
    pts = grid.world_from_voxel(np.argwhere(hull.occupancy).astype(float))
    return {
        "volume_min": [round(float(x), 4) for x in lo], "volume_max": [round(float(x), 4) for x in hi],
        "hull_min": [round(float(x), 4) for x in pts.min(0)], "hull_max": [round(float(x), 4) for x in pts.max(0)],
        "grid": list(grid.shape), "voxel_mm": round(1000 * grid.spacing, 3),
        "volume_s": round(t1 - t0, 2), "recon_s": round(t2 - t1, 2),
        "mesh_vertices": int(len(hull.vertices)),
        "coverage_min_pct": float(cov.min()), "coverage_mean_pct": round(float(cov.mean()), 2),
        "cameras_below_99pct": int((cov < 99).sum()),
        "error_mean_pct": round(float(np.mean([r["error_pct"] for r in rows])), 2),
        "per_camera": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?",
                    default=str(ROOT.parent / "shared" / "realdata" / "middlebury-dino-sparse-ring"))
    ap.add_argument("--resolution", type=int, default=150)
    ap.add_argument("--work", help="work directory (kept)")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[5.0, 8.0],
                    help="segmentation color_threshold values to run (x min_std = grey levels)")
    args = ap.parse_args()

    from recon.config import SegmentationConfig
    from recon.scene import Scene
    from recon.segment import Segmenter

    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_dino_", dir="/tmp"))
    scene_dir = work / "scene"
    import_scene(Path(args.data).resolve(), scene_dir)
    scene = Scene.open(scene_dir)
    cams = scene.cameras
    reference = [scene.given_mask(c.name, 0) for c in cams]
    ref_result = score(cams, reference, args.resolution)

    black = Scene.open(black_plate_scene(scene_dir, work / "scene_black_plate"))
    ours_results = {}
    for threshold in args.thresholds:
        t0 = time.perf_counter()
        seg = Segmenter(black, SegmentationConfig(method="plate", color_threshold=threshold))
        ours = [seg.mask(c.name, 0) for c in cams]
        t_seg = time.perf_counter() - t0
        result = score(cams, ours, args.resolution)
        ious = [float((a & b).sum() / (a | b).sum()) for a, b in zip(ours, reference, strict=True)]
        result["segmentation_s"] = round(t_seg, 2)
        result["iou_vs_reference_masks"] = {"min": round(min(ious), 4), "mean": round(float(np.mean(ious)), 4)}
        key = f"color_threshold {threshold:g} ({threshold * SegmentationConfig().min_std:g} grey levels)"
        ours_results[key] = result
    print(json.dumps({
        "setup": f"Middlebury dinoSparseRing, 16 cameras 640x480, {args.resolution} voxels along the "
                 "longest side of the volume computed from the silhouettes, recon.hull.reconstruct "
                 "(octree carving, fused signed distance, marching cubes), mesh rasterised back",
        "target": "coverage >= 99% of every camera's silhouette",
        "reference_silhouettes": ref_result,
        "our_segmentation_black_plate": ours_results,
        "work_dir": str(work),
    }, indent=2))


if __name__ == "__main__":
    main()
