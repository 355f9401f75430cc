"""Recon speed and accuracy: seconds per frame and IoU against the truth, beside Open3D.

The synthetic dancer (data_synth) seen by 8 cameras at 640x480 on a ring; exact silhouettes
(recon.raster). Per resolution (64, 128, 256 voxels along the volume's longest side), per
volume (``scene``: the scene's tight box, as ``mvtrack recon`` uses; ``cube``: the cube around
it, so that 128 means 128³ voxels) and frame:

- ours: ``recon.hull.FrameReconstructor`` (what ``mvtrack recon`` computes: octree carving +
  fused signed distance + marching cubes + cleanup + normals + 10k oriented points, no
  decimation, the consistency step), wall time per frame;
- Open3D: ``VoxelGrid.create_dense`` + ``carve_silhouette`` per camera on the same masks and the
  same voxel grid, wall time per frame;
- IoU against the truth voxelised on the same grid (voxel centres inside the true mesh): our
  carved voxels, our mesh (voxelised the same way), Open3D's voxels; our mesh's silhouette
  error (|rendered XOR mask| / |mask|, worst camera); mean distance from our hull's points to
  the true surface.

Times are the fastest of ``--repeat`` runs per frame (one at 256), for ours and Open3D alike,
then averaged over frames: the machine is shared, and the minimum is the least disturbed.

Usage: ``python bench/bench_recon.py [--frames 3] [--resolutions 64 128 256] [--quick]``.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time

import numpy as np
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.geometry import vertex_normals
from mvtrack.recon.carve import VoxelLUT, carve_full
from mvtrack.recon.config import CarvingConfig, MeshingConfig
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import FrameReconstructor
from mvtrack.recon.mesh import sample_points
from mvtrack.recon.raster import silhouette
from scipy.spatial import cKDTree


def voxelize(vertices, faces, grid: VoxelGrid) -> np.ndarray:
    """(nx, ny, nz) bool: voxel centres inside a closed mesh (parity of z-ray crossings)."""
    xs, ys, zs = grid.axis_centres()
    nx, ny, nz = grid.shape
    tri = vertices[faces]
    # columns whose (x, y) centre falls in each triangle's xy bounding box
    # nudge the rays off the lattice, in a direction no mesh edge through a lattice point has
    ex, ey = 1.0e-7 * grid.spacing, 0.5497e-7 * grid.spacing
    i0 = np.ceil((tri[:, :, 0].min(1) - xs[0] - ex) / grid.spacing).astype(int).clip(0, nx)
    i1 = np.floor((tri[:, :, 0].max(1) - xs[0] - ex) / grid.spacing).astype(int).clip(-1, nx - 1)
    j0 = np.ceil((tri[:, :, 1].min(1) - ys[0] - ey) / grid.spacing).astype(int).clip(0, ny)
    j1 = np.floor((tri[:, :, 1].max(1) - ys[0] - ey) / grid.spacing).astype(int).clip(-1, ny - 1)
    ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    count = ni * nj
    owner = np.repeat(np.arange(len(tri)), count)
    offs = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    ci = i0[owner] + offs % ni[owner]
    cj = j0[owner] + offs // ni[owner]
    px, py = xs[ci] + ex, ys[cj] + ey
    t = tri[owner]
    d = (t[:, 1, 1] - t[:, 2, 1]) * (t[:, 0, 0] - t[:, 2, 0]) + (t[:, 2, 0] - t[:, 1, 0]) * (
        t[:, 0, 1] - t[:, 2, 1]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        b0 = (
            (t[:, 1, 1] - t[:, 2, 1]) * (px - t[:, 2, 0])
            + (t[:, 2, 0] - t[:, 1, 0]) * (py - t[:, 2, 1])
        ) / d
        b1 = (
            (t[:, 2, 1] - t[:, 0, 1]) * (px - t[:, 2, 0])
            + (t[:, 0, 0] - t[:, 2, 0]) * (py - t[:, 2, 1])
        ) / d
        b2 = 1 - b0 - b1
        hit = (b0 >= 0) & (b1 >= 0) & (b2 >= 0) & (d != 0)
    zc = b0[hit] * t[hit, 0, 2] + b1[hit] * t[hit, 1, 2] + b2[hit] * t[hit, 2, 2]
    col = ci[hit] * ny + cj[hit]
    span = zs[-1] - zs[0] + 4 * grid.spacing
    key = np.sort(col + (zc - zs[0] + 2 * grid.spacing).clip(0, span) / span * 0.999)
    vcol = np.repeat(np.arange(nx * ny), nz)
    vkey = vcol + np.tile((zs - zs[0] + 2 * grid.spacing) / span * 0.999, nx * ny)
    below = np.searchsorted(key, vkey) - np.searchsorted(key, vcol.astype(float))
    return (below % 2 == 1).reshape(nx, ny, nz)


def iou(a, b) -> float:
    return float(np.count_nonzero(a & b) / max(np.count_nonzero(a | b), 1))


def open3d_carve(cams, masks, grid: VoxelGrid):
    """Open3D's dense grid carved by every silhouette; (occupancy on ``grid``, seconds)."""
    import open3d as o3d

    t0 = time.perf_counter()
    ext = grid.spacing * (np.asarray(grid.shape) - 0.5)  # Open3D rounds the count up
    vg = o3d.geometry.VoxelGrid.create_dense(
        origin=grid.volume_min,
        color=[1.0, 1.0, 1.0],
        voxel_size=grid.spacing,
        width=ext[0],
        height=ext[1],
        depth=ext[2],
    )
    for cam, m in zip(cams, masks, strict=True):
        p = o3d.camera.PinholeCameraParameters()
        p.intrinsic = o3d.camera.PinholeCameraIntrinsic(
            cam.width, cam.height, cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
        )
        p.extrinsic = cam.cam_from_world
        vg.carve_silhouette(
            o3d.geometry.Image(m.astype(np.float32)), p, keep_voxels_outside_image=False
        )
    seconds = time.perf_counter() - t0
    idx = np.array([v.grid_index for v in vg.get_voxels()], dtype=np.int64).reshape(-1, 3)
    centres = np.array([vg.get_voxel_center_coordinate(i) for i in idx]).reshape(-1, 3)
    ours = np.rint((centres - grid.origin) / grid.spacing).astype(np.int64)
    ok = np.all((ours >= 0) & (ours < np.asarray(grid.shape)), axis=1)
    occ = np.zeros(grid.shape, dtype=bool)
    occ[tuple(ours[ok].T)] = True
    return occ, seconds



def fastest(repeat: int, run, *args, **kwargs):
    """(wall seconds, result) of the fastest of ``repeat`` calls of ``run(*args, **kwargs)``: the
    least disturbed by other jobs."""
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = run(*args, **kwargs)
        runs.append((time.perf_counter() - t0, result))
    return min(runs, key=lambda r: r[0])


def worst_silhouette_error(cams, masks, hull) -> float:
    """The largest |rendered XOR mask| / |mask| over the cameras."""
    return max(np.count_nonzero(silhouette(c, hull.vertices, hull.faces) ^ m) / m.sum()
               for c, m in zip(cams, masks, strict=True))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=3, help="dancer frames per resolution")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--quick", action="store_true", help="one frame, 64³ and 128³")
    ap.add_argument("--repeat", type=int, default=3, help="runs per frame up to 128 (fastest kept)")
    args = ap.parse_args()
    if args.quick:
        args.frames, args.resolutions = 1, [64, 128]
    load = round(os.getloadavg()[0], 2)
    truth = make_scene("dancer", n_frames=max(2 * args.frames, 2), seed=0)
    frames = list(range(0, truth.n_frames, 2))[: args.frames]
    cams = ring_rig(8, width=640, height=480, volume=truth.volume)  # frames the dancer
    masks = {t: [silhouette(c, truth.vertices[t], truth.faces) for c in cams] for t in frames}
    dense = {
        t: sample_points(
            truth.vertices[t],
            truth.faces,
            vertex_normals(truth.vertices[t], truth.faces),
            300_000,
            np.random.default_rng(t),
        )[0]
        for t in frames
    }
    lo, hi = truth.volume
    half = (hi - lo).max() / 2
    volumes = {"scene": (lo, hi), "cube": ((lo + hi) / 2 - half, (lo + hi) / 2 + half)}
    rows = []
    for res, (vol_name, volume) in itertools.product(args.resolutions, volumes.items()):
        grid = VoxelGrid.from_volume(*volume, res)
        carving, meshing = CarvingConfig(resolution=res), MeshingConfig()
        rec = FrameReconstructor(cams, grid, carving=carving, meshing=meshing)

        def ours(ms, t, rec=rec):
            return rec(ms, frame=t).hull

        ours(masks[frames[0]], frames[0])  # warm-up
        acc = {
            k: []
            for k in (
                "ours_s",
                "carve_s",
                "mesh_s",
                "points_s",
                "open3d_s",
                "iou_voxels",
                "iou_mesh",
                "iou_open3d",
                "sil_err_max",
                "hull_to_truth_mm",
            )
        }
        repeat = args.repeat if res <= 128 else 1
        for t in frames:
            wall, hull = fastest(repeat, ours, masks[t], t)
            acc["ours_s"].append(wall)
            for k in ("carve", "mesh", "points"):
                acc[f"{k}_s"].append(hull.seconds[k])
            o3d_runs = [open3d_carve(cams, masks[t], grid) for _ in range(repeat)]
            occ_o3d, s_o3d = min(o3d_runs, key=lambda r: r[1])
            acc["open3d_s"].append(s_o3d)
            gt = voxelize(truth.vertices[t], truth.faces, grid)
            acc["iou_voxels"].append(iou(hull.occupancy, gt))
            acc["iou_mesh"].append(iou(voxelize(hull.vertices, hull.faces, grid), gt))
            acc["iou_open3d"].append(iou(occ_o3d, gt))
            acc["sil_err_max"].append(worst_silhouette_error(cams, masks[t], hull))
            acc["hull_to_truth_mm"].append(1000 * cKDTree(dense[t]).query(hull.points)[0].mean())
        row = {
            "resolution": res,
            "volume": vol_name,
            "grid": "x".join(map(str, grid.shape)),
            "voxel_mm": round(1000 * grid.spacing, 2),
        }
        row.update({k: round(float(np.mean(v)), 4) for k, v in acc.items()})
        if res <= 128 and vol_name == "cube":  # the reference full grid and the lookup table
            t0 = time.perf_counter()
            carve_full(cams, masks[frames[0]], grid)
            row["full_grid_carve_s"] = round(time.perf_counter() - t0, 4)
            t0 = time.perf_counter()
            lut = VoxelLUT(cams, grid)
            row["lut_build_s"] = round(time.perf_counter() - t0, 4)
            t0 = time.perf_counter()
            lut.carve(masks[frames[0]])
            row["lut_carve_s"] = round(time.perf_counter() - t0, 4)
        rows.append(row)
    at128 = next((r for r in rows if r["resolution"] == 128 and r["volume"] == "cube"), None)
    summary = {
        "setup": f"dancer, {len(frames)} frames, {len(cams)} cameras "
        f"{cams[0].width}x{cams[0].height}, exact masks; ours = carve + mesh + 10k points, "
        "no decimation",
        "target_s_per_frame_128": 0.3,
        "meets_time_target": None if at128 is None else at128["ours_s"] <= 0.3,
        "iou_higher_than_open3d": all(r["iou_mesh"] > r["iou_open3d"] for r in rows),
        "cpu": platform.processor() or platform.machine(),
        "load_average_at_start": load,  # other jobs on the machine inflate the times
        "results": rows,
    }
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
