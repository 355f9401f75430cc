"""One frame's reconstruction on arrays: silhouettes -> carved voxels -> mesh -> oriented points."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from mvtrack.geometry import vertex_normals
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import VoxelLUT, carve
from mvtrack.recon.config import CarvingConfig, MeshingConfig
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.mesh import (
    clean_mesh,
    dilate_silhouettes,
    hull_surface,
    sample_points,
    simplify,
)

__all__ = ["Hull", "reconstruct"]


@dataclass(frozen=True, eq=False)
class Hull:
    """The reconstruction of one frame.

    Attributes
    ----------
    vertices : (V, 3) float64
        Mesh vertices (metres, world).
    faces : (F, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64
        Unit outward vertex normals.
    points, point_normals : (M, 3) float64
        The tracker's observations: area-uniform samples on the mesh and their unit normals.
    occupancy : (nx, ny, nz) bool
        The carved voxels on ``grid``.
    grid : VoxelGrid
    seconds : dict
        Wall time of each step (``carve``, ``mesh``, ``points``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    point_normals: np.ndarray
    occupancy: np.ndarray
    grid: VoxelGrid
    seconds: dict = field(default_factory=dict)


def reconstruct(
    cameras: list[Camera],
    masks,
    grid: VoxelGrid,
    *,
    carving: CarvingConfig | None = None,
    meshing: MeshingConfig | None = None,
    frame: int = 0,
    lut: VoxelLUT | None = None,
) -> Hull:
    """Visual hull mesh and observations of one frame.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C (H_c, W_c) bool
        Silhouettes.
    grid : VoxelGrid
        Volume of interest and voxel size.
    carving, meshing : configs, optional
    frame : int
        Frame index, combined with ``meshing.seed`` for the point sampling.
    lut : VoxelLUT, optional
        Lookup table of this rig and grid (carving by gathers).

    Returns
    -------
    Hull

    Raises
    ------
    EmptyResultError
        The hull is empty (no voxel, or nothing left after cleanup).
    MvtrackError
        The grid would exceed the memory budget.
    """
    carving = carving or CarvingConfig()
    meshing = meshing or MeshingConfig()
    t0 = time.perf_counter()
    carve_masks = dilate_silhouettes(masks, carving.tolerance_px) if carving.tolerance_px else masks
    occ = carve(cameras, carve_masks, grid, carving, lut=lut)
    t1 = time.perf_counter()
    v, f = hull_surface(
        cameras,
        masks,
        grid,
        occ,
        band=meshing.band,
        max_outside=carving.max_outside,
        min_views=carving.min_views,
        tolerance_px=carving.tolerance_px,
        snap_iterations=meshing.snap_iterations,
    )
    v, f = clean_mesh(v, f, min_component_faces=meshing.min_component_faces)
    v, f = simplify(v, f, meshing)
    n = vertex_normals(v, f)
    t2 = time.perf_counter()
    rng = np.random.default_rng([meshing.seed, frame])
    pts, pn = sample_points(v, f, n, meshing.n_points, rng)
    t3 = time.perf_counter()
    return Hull(v, f, n, pts, pn, occ, grid, {"carve": t1 - t0, "mesh": t2 - t1, "points": t3 - t2})
