"""Visual hull surface: marching cubes on a fused per-view signed distance; cleanup, normals.

The field (docs/recon.md): per camera, a signed distance image ``D_c`` of the silhouette
(pixels; > 0 inside, < 0 outside, 0 on the boundary between pixel centres). A point ``x`` seen
by camera ``c`` at depth ``z_c`` and sub-pixel position ``p_c(x)`` gets
``d_c(x) = D_c(p_c(x)) * z_c / f_c`` (metres across the viewing ray at that depth), and the
fused field is ``min_c d_c(x)`` — or the ``(max_outside + 1)``-th smallest value for k-of-n
voting — over the cameras that see ``x``. Its zero level set is the visual hull surface, with
sub-voxel accuracy since ``D_c`` is interpolated bilinearly. It is evaluated only in a band of
voxels around the carved boundary; elsewhere only its sign matters and it is clamped.

Marching cubes interpolates the field linearly between voxel centres, which cuts the creases
and curved outlines of a min of distances slightly inward (snapping the vertices onto the
continuous field was measured and left out: docs/recon.md). ``tolerance_px`` raises every
distance image by that many pixels (a hull tolerant to calibration error).
"""

from __future__ import annotations

import numpy as np
import scipy.ndimage as ndi
from mvtrack.checks import EmptyResultError, check_array, check_positive
from mvtrack.geometry import face_areas, mask_signed_distance, sample_bilinear
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import NEAR, project_points
from mvtrack.recon.config import MeshingConfig
from mvtrack.recon.grid import VoxelGrid
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from skimage.measure import marching_cubes

__all__ = [
    "fused_distance",
    "hull_surface",
    "dilate_silhouettes",
    "clean_mesh",
    "simplify",
    "sample_points",
]


def fused_distance(
    cameras: list[Camera],
    distance_images: list[np.ndarray],
    x,
    y,
    z,
    *,
    max_outside: int = 0,
    min_views: int = 1,
) -> np.ndarray:
    """Fused signed distance (metres) of world points to the visual hull surface.

    Parameters
    ----------
    cameras : list of C Camera
    distance_images : list of C (H_c, W_c) float32
        ``geometry.mask_signed_distance`` of each camera's silhouette (pixels).
    x, y, z : (N,) float64
        World coordinates of the points (metres).
    max_outside, min_views : int
        As in ``CarvingConfig`` (k-of-n voting; fewer seeing cameras count as outside).

    Returns
    -------
    (N,) float64
        > 0 inside the hull, < 0 outside; ``-inf`` where fewer than ``min_views`` cameras see.
    """
    per_cam = np.full((len(cameras), len(x)), np.inf)
    for c, (cam, dimg) in enumerate(zip(cameras, distance_images, strict=True)):
        u, v, depth = project_points(cam, x, y, z)
        with np.errstate(invalid="ignore"):
            ui, vi = np.rint(u), np.rint(v)
            seen = (depth > NEAR) & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
        focal = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
        per_cam[c, seen] = sample_bilinear(dimg, np.stack([u[seen], v[seen]], axis=-1)) * depth[seen] / focal
    n_seen = np.count_nonzero(np.isfinite(per_cam), axis=0)
    k = min(max_outside, len(cameras) - 1)
    fused = np.partition(per_cam, k, axis=0)[k] if k else per_cam.min(axis=0)
    fused[n_seen < min_views] = -np.inf
    return fused


def hull_surface(
    cameras: list[Camera],
    masks,
    grid: VoxelGrid,
    occupancy: np.ndarray,
    *,
    band: int,
    max_outside: int,
    min_views: int,
    tolerance_px: float,
):
    """Marching cubes on the fused signed distance around the carved ``occupancy``.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C (H_c, W_c) bool
    grid : VoxelGrid
    occupancy : (nx, ny, nz) bool
        The carved hull on ``grid``.
    band : int
        Voxels of the band around the carved boundary where the field is evaluated.
    max_outside, min_views, tolerance_px
        As in ``CarvingConfig`` (no defaults here: ``recon.hull`` passes the run's config);
        every distance image is raised by ``tolerance_px`` pixels.

    Returns
    -------
    vertices : (V, 3) float64
        World positions (metres).
    faces : (F, 3) int64
        Counter-clockwise seen from outside.

    Raises
    ------
    EmptyResultError
        No voxel is occupied.
    """
    occ = check_array(occupancy, "occupancy", shape=grid.shape, dtype=bool)
    check_positive(tolerance_px, "tolerance_px", allow_zero=True)
    idx = np.argwhere(occ)
    if idx.size == 0:
        raise EmptyResultError("visual hull is empty: no voxel is inside every silhouette")
    pad = band + 1
    lo = idx.min(axis=0) - pad
    hi = idx.max(axis=0) + pad + 1
    # the crop may reach past the grid: those voxels are outside (they were never carved in)
    sub = np.zeros(tuple(hi - lo), dtype=bool)
    src_lo = np.maximum(lo, 0)
    src_hi = np.minimum(hi, grid.shape)
    sub[tuple(slice(a - l, b - l) for a, b, l in zip(src_lo, src_hi, lo, strict=True))] = occ[
        tuple(slice(a, b) for a, b in zip(src_lo, src_hi, strict=True))
    ]
    clamp = pad * grid.spacing  # the crop's border voxels lie outside the band: closed surface
    size = 2 * band + 1
    u8 = sub.view(np.uint8)
    near = ndi.maximum_filter(u8, size=size) != ndi.minimum_filter(u8, size=size)
    field = np.where(sub, clamp, -clamp)
    ijk = np.argwhere(near) + lo
    pts = grid.world_from_voxel(ijk)
    dimgs = _distance_images(cameras, masks, pts, clamp, tolerance_px)
    d = fused_distance(
        cameras,
        dimgs,
        pts[:, 0],
        pts[:, 1],
        pts[:, 2],
        max_outside=max_outside,
        min_views=min_views,
    )
    # the volume of interest bounds the hull (e.g. the floor): outside it, the field is outside
    d[np.any((ijk < 0) | (ijk >= np.asarray(grid.shape)), axis=1)] = -clamp
    field[near] = np.clip(d, -clamp, clamp)
    verts, faces, _, _ = marching_cubes(
        field.astype(np.float32), level=0.0, gradient_direction="ascent", allow_degenerate=False
    )
    if len(faces) == 0:
        raise EmptyResultError("visual hull has no surface (the fused distance never crosses zero)")
    vertices = grid.world_from_voxel(verts.astype(np.float64) + lo)
    faces = faces.astype(np.int64)
    return vertices, faces


def _distance_images(cameras, masks, pts, clamp: float, tolerance_px: float) -> list[np.ndarray]:
    """Per camera the signed distance image plus ``tolerance_px``, exact up to ``clamp`` metres
    from ``pts``."""
    dimgs = []
    for cam, m in zip(cameras, masks, strict=True):
        # pixels farther than the clamp distance only need their sign (see geometry.mask_signed_distance)
        depth = project_points(cam, pts[:, 0], pts[:, 1], pts[:, 2])[2]
        z_min = depth.min() if depth.size else 0.0
        focal = max(cam.K[0, 0], cam.K[1, 1])
        margin = int(np.ceil(clamp * focal / z_min + tolerance_px)) + 2 if z_min > NEAR else None
        dimgs.append(mask_signed_distance(m, margin=margin) + np.float32(tolerance_px))
    return dimgs


def dilate_silhouettes(masks, tolerance_px: float) -> list[np.ndarray]:
    """Masks grown to the pixels within ``tolerance_px`` of the silhouette (Euclidean, pixel
    centres): the carving counterpart of raising the distance images by ``tolerance_px``.

    Parameters
    ----------
    masks : sequence of C (H_c, W_c) bool
    tolerance_px : float
        >= 0 pixels; below 0.5 no pixel is added.

    Returns
    -------
    list of C (H_c, W_c) bool
    """
    if not tolerance_px >= 0:
        raise ValueError(f"tolerance_px: expected a number >= 0, got {tolerance_px!r}")
    out = []
    for i, m in enumerate(masks):
        m = check_array(m, f"masks[{i}]", shape=(None, None), dtype=bool)
        if tolerance_px < 0.5:
            out.append(m)
            continue
        d = mask_signed_distance(m, margin=int(np.ceil(tolerance_px)) + 1)
        out.append(d > -tolerance_px)
    return out


def clean_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    min_component_faces: int = 100,
    min_area: float = 0.0,
):
    """Drop degenerate faces and small connected components, then unreferenced vertices.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    min_component_faces : int
        Components (connected through shared vertices) with fewer faces are dropped.
    min_area : float
        Faces with area at most this (m²) are degenerate.

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64

    Raises
    ------
    EmptyResultError
        Nothing is left.
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    distinct = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    area = face_areas(v, f)
    f = f[distinct & (area > min_area)]
    if len(f) and min_component_faces > 1:
        rows = np.concatenate([f[:, 0], f[:, 1]])
        cols = np.concatenate([f[:, 1], f[:, 2]])
        graph = coo_matrix(
            (np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(len(v), len(v))
        )
        _, label = connected_components(graph, directed=False)
        face_label = label[f[:, 0]]
        counts = np.bincount(face_label)
        f = f[counts[face_label] >= min_component_faces]
    if len(f) == 0:
        raise EmptyResultError(
            "visual hull mesh is empty after removing degenerate faces and "
            f"components under {min_component_faces} faces"
        )
    used = np.unique(f)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]


def simplify(vertices: np.ndarray, faces: np.ndarray, config: MeshingConfig):
    """Optional pymeshlab isotropic remeshing then quadric decimation (``config``).

    Returns ``(vertices (V', 3) float64, faces (F', 3) int64)``; the input when both are off.
    """
    if config.decimate_faces is None and config.remesh_edge is None:
        return vertices, faces
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(
        pymeshlab.Mesh(
            vertex_matrix=np.asarray(vertices, dtype=np.float64),
            face_matrix=np.asarray(faces, dtype=np.int32),
        )
    )
    if config.remesh_edge is not None:
        ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(config.remesh_edge))
    if (
        config.decimate_faces is not None
        and ms.current_mesh().face_number() > config.decimate_faces
    ):
        ms.meshing_decimation_quadric_edge_collapse(
            targetfacenum=config.decimate_faces,
            preservenormal=True,
            preservetopology=True,
            planarquadric=True,
        )
    m = ms.current_mesh()
    return (
        np.asarray(m.vertex_matrix(), dtype=np.float64),
        np.asarray(m.face_matrix(), dtype=np.int64),
    )


def sample_points(
    vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, n: int, rng: np.random.Generator
):
    """Area-uniform oriented points on a mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    normals : (V, 3) float64
        Unit vertex normals, interpolated barycentrically (then renormalised).
    n : int
        M, the number of points.
    rng : numpy Generator

    Returns
    -------
    points : (M, 3) float64
    point_normals : (M, 3) float64
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    nv = check_array(normals, "normals", shape=v.shape)
    area = face_areas(v, f)
    cdf = np.cumsum(area)
    tri = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(f) - 1)
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    w = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], axis=1)
    corners = f[tri]
    pts = np.einsum("mk,mkd->md", w, v[corners])
    nrm = np.einsum("mk,mkd->md", w, nv[corners])
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm / np.where(length > 0, length, 1.0)
