"""Voxel carving of the visual hull: full grid, coarse-to-fine (octree), and lookup tables.

Rule (the same in every path, so they agree voxel for voxel): a voxel centre is *seen* by a
camera when it lies in front of it and projects (rounded to the nearest pixel centre) inside its
image; a seen voxel is *outside* in that camera when that pixel is background. A voxel is kept
when it is outside in at most ``max_outside`` cameras (0 = classic visual hull) and seen by at
least ``min_views``. Cameras that do not see a voxel never carve it.

The octree tests cells of ``2**l`` voxels at once: the voxel centres of a cell project inside
the bounding rectangle of its corner centres' projections (exact for a pinhole camera, as
perspective projection maps the box to the convex hull of its projected corners; for lens
distortion the rectangle comes from the distorted boundary of that hull, padded by a pixel).
A summed-area table of each silhouette tells whether such a rectangle is all foreground, all
background or mixed, and only undecided cells are split, down to single voxels, which take the
per-voxel test above.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.camera import Camera, distort_normalized
from mvtrack.recon.config import CarvingConfig
from mvtrack.recon.grid import VoxelGrid, check_memory

__all__ = [
    "carve",
    "carve_full",
    "carve_octree",
    "VoxelLUT",
    "project_points",
    "distortion_limit",
    "carve_memory_bytes",
]

NEAR = 1e-6  # metres; voxel centres closer to a camera's plane are not seen by it
_CHUNK = 1 << 20  # voxels per chunk of the full-grid carving


def project_points(camera: Camera, x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Project world points given as coordinate arrays, elementwise (no BLAS).

    Elementwise arithmetic gives bit-identical results for a point whatever the batch it comes
    in, which the octree's agreement with the full grid relies on.

    Parameters
    ----------
    camera : Camera
    x, y, z : (N,) float64
        World coordinates (metres).

    Returns
    -------
    u, v : (N,) float64
        Pixel coordinates (distortion applied); meaningless where ``depth <= 0``. NaN beyond the
        lens model's fold (``distortion_limit``): there the polynomial turns back and would map
        points far outside the field of view into the image.
    depth : (N,) float64
        Camera-frame z (metres).
    """
    R, t, K = camera.R, camera.t, camera.K
    xc = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
    yc = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
    zc = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = xc / zc
        b = yc / zc
    if camera.has_distortion:
        beyond = a * a + b * b > distortion_limit(camera)
        a, b = distort_normalized(a, b, camera.dist)
        a[beyond] = np.nan
    return K[0, 0] * a + K[0, 1] * b + K[0, 2], K[1, 1] * b + K[1, 2], zc


def distortion_limit(camera: Camera) -> float:
    """Largest ``r² = (x/z)² + (y/z)²`` up to which the radial distortion is monotonic.

    ``r (1 + k1 r² + k2 r⁴ + k3 r⁶)`` increases with r until its derivative
    ``1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶`` first vanishes (strong barrel lenses fold back within the
    sensor's reach); ``inf`` when it never does for r up to 3 (72 degrees off-axis).
    """
    return _fold(*(float(k) for k in camera.dist[[0, 1, 4]]))


@functools.lru_cache(maxsize=64)
def _fold(k1: float, k2: float, k3: float) -> float:
    s = np.linspace(0.0, 9.0, 90_001)
    slope = 1.0 + s * (3 * k1 + s * (5 * k2 + s * 7 * k3))
    bad = np.flatnonzero(slope <= 0.0)
    return float(s[bad[0] - 1]) if bad.size else np.inf


def _voxel_pixels(camera: Camera, x, y, z) -> np.ndarray:
    """(N,) int64 flat pixel index ``v * W + u`` of each point, ``W * H`` where unseen."""
    u, v, d = project_points(camera, x, y, z)
    with np.errstate(invalid="ignore"):
        ui = np.rint(u)
        vi = np.rint(v)
        seen = (d > NEAR) & (ui >= 0) & (ui < camera.width) & (vi >= 0) & (vi < camera.height)
    flat = np.full(u.shape, camera.width * camera.height, dtype=np.int64)
    flat[seen] = vi[seen].astype(np.int64) * camera.width + ui[seen].astype(np.int64)
    return flat


def _padded_masks(cameras: list[Camera], masks) -> list[np.ndarray]:
    """Flat masks with one sentinel (True: an unseen voxel is never outside) appended."""
    out = []
    for cam, m in zip(cameras, masks, strict=True):
        m = check_array(m, f"masks[{cam.name}]", shape=(cam.height, cam.width), dtype=bool)
        out.append(np.append(m.ravel(), True))
    return out


def _check_inputs(cameras, masks, grid, config):
    if not isinstance(grid, VoxelGrid):
        raise TypeError(f"grid: expected a VoxelGrid, got {type(grid).__name__}")
    if len(masks) != len(cameras):
        raise ValueError(f"masks: expected one per camera ({len(cameras)}), got {len(masks)}")
    config = config or CarvingConfig()
    if config.min_views > len(cameras):
        raise ValueError(
            f"min_views: {config.min_views} exceeds the number of cameras ({len(cameras)})"
        )
    return config


def carve_memory_bytes(grid: VoxelGrid, n_cameras: int, config: CarvingConfig) -> int:
    """Estimated peak bytes of carving and meshing on ``grid``.

    Occupancy (1 B/voxel) + fused distance field for marching cubes (8 B/voxel) + per-chunk
    temporaries; plus the lookup table (4 B/voxel/camera) when enabled.
    """
    n = grid.n_voxels
    total = 9 * n + 64 * min(n, _CHUNK)
    if config.lookup_table:
        total += 4 * n * n_cameras
    return int(total)


def carve(
    cameras: list[Camera],
    masks,
    grid: VoxelGrid,
    config: CarvingConfig | None = None,
    *,
    lut: VoxelLUT | None = None,
) -> np.ndarray:
    """Carve the visual hull of ``masks`` on ``grid``.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C (H_c, W_c) bool
        Silhouettes, one per camera (True = foreground).
    grid : VoxelGrid
    config : CarvingConfig, optional
        ``max_outside``, ``min_views``, ``max_memory_gb`` are used here. Carving is
        coarse-to-fine (``carve_octree``: the voxels of ``carve_full``, fewer projections).
    lut : VoxelLUT, optional
        A lookup table built for these cameras and this grid (used instead of projecting).

    Returns
    -------
    (nx, ny, nz) bool
        Occupancy: True where the voxel is kept.

    Raises
    ------
    MvtrackError
        The memory estimate exceeds ``config.max_memory_gb``.
    """
    config = _check_inputs(cameras, masks, grid, config)
    check_memory(
        f"carving a {grid.shape} grid with {len(cameras)} cameras",
        carve_memory_bytes(grid, len(cameras), config),
        config.max_memory_gb,
    )
    if lut is not None:
        return lut.carve(masks, max_outside=config.max_outside, min_views=config.min_views)
    return carve_octree(cameras, masks, grid, max_outside=config.max_outside, min_views=config.min_views)


def _decide(flat_pixels_per_cam, padded, n_cams, max_outside, min_views):
    outside = np.zeros(flat_pixels_per_cam[0].shape, dtype=np.int16)
    seen = np.zeros_like(outside)
    for c in range(n_cams):
        flat = flat_pixels_per_cam[c]
        outside += ~padded[c][flat]
        seen += flat < padded[c].size - 1
    return (outside <= max_outside) & (seen >= min_views)


def _voxel_test(cameras, padded, grid, ijk, max_outside, min_views) -> np.ndarray:
    """(N,) bool keep-test of the voxels ``ijk`` (N, 3) int64."""
    o, s = grid.origin, grid.spacing
    x = o[0] + s * ijk[:, 0].astype(np.float64)
    y = o[1] + s * ijk[:, 1].astype(np.float64)
    z = o[2] + s * ijk[:, 2].astype(np.float64)
    flats = [_voxel_pixels(cam, x, y, z) for cam in cameras]
    return _decide(flats, padded, len(cameras), max_outside, min_views)


def carve_full(
    cameras: list[Camera], masks, grid: VoxelGrid, *, max_outside: int = 0, min_views: int = 1
) -> np.ndarray:
    """Carve by projecting every voxel centre into every camera (the reference; see ``carve``)."""
    padded = _padded_masks(cameras, masks)
    nx, ny, nz = grid.shape
    occ = np.zeros(grid.n_voxels, dtype=bool)
    for start in range(0, grid.n_voxels, _CHUNK):
        lin = np.arange(start, min(start + _CHUNK, grid.n_voxels), dtype=np.int64)
        ijk = np.stack(np.unravel_index(lin, grid.shape), axis=1)
        occ[lin] = _voxel_test(cameras, padded, grid, ijk, max_outside, min_views)
    return occ.reshape(nx, ny, nz)


# ---------------------------------------------------------------------------- octree
_IN_ALL, _OUT_ALL, _NOCARVE, _UNSEEN, _MIXED = range(5)
_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)


def _cell_rects(camera: Camera, lo_xyz: np.ndarray, extent: float):
    """Pixel rectangles containing the rounded projections of every point of each box.

    Parameters
    ----------
    lo_xyz : (K, 3) float64
        Lower corners of the boxes (metres, world).
    extent : float
        Edge length of every box (metres).

    Returns
    -------
    rect : (4, K) int64
        ``u0, u1, v0, v1`` inclusive, valid where ``front``.
    front : (K,) bool
        Every corner in front of the camera (so the whole box is).
    behind : (K,) bool
        No corner in front (so no point of the box is seen).
    """
    R, t, K = camera.R, camera.t, camera.K
    base = lo_xyz @ R.T + t  # (K, 3) camera coordinates of the lower corners
    offsets = (_CORNERS * extent) @ R.T  # (8, 3): the other corners, by linearity
    xc = base[None, :, 0] + offsets[:, 0, None]  # (8, K)
    yc = base[None, :, 1] + offsets[:, 1, None]
    zc = base[None, :, 2] + offsets[:, 2, None]
    front = np.all(zc > NEAR, axis=0)
    behind = np.all(zc <= NEAR, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = xc / zc
        b = yc / zc
    if not camera.has_distortion:
        u = K[0, 0] * a + K[0, 1] * b + K[0, 2]
        v = K[1, 1] * b + K[1, 2]
        pad = 1e-6  # covers last-bit differences from the per-voxel projection
    else:
        # the normalised projection of the box lies in this rectangle; distort its boundary
        amin, amax = np.minimum.reduce(a), np.maximum.reduce(a)
        bmin, bmax = np.minimum.reduce(b), np.maximum.reduce(b)
        # a box reaching past the lens fold is left undecided: its voxels take the exact test
        reach = np.maximum(amin**2, amax**2) + np.maximum(bmin**2, bmax**2)
        folds = ~(reach <= distortion_limit(camera))
        front &= ~folds
        s = np.linspace(0.0, 1.0, 9)
        sa = np.concatenate([s, s, np.zeros(9), np.ones(9)])[:, None]
        sb = np.concatenate([np.zeros(9), np.ones(9), s, s])[:, None]
        da, db = distort_normalized(amin + (amax - amin) * sa, bmin + (bmax - bmin) * sb, camera.dist)
        u = K[0, 0] * da + K[0, 1] * db + K[0, 2]
        v = K[1, 1] * db + K[1, 2]
        pad = 1.0
    bounds = [np.minimum.reduce(u), np.maximum.reduce(u), np.minimum.reduce(v), np.maximum.reduce(v)]
    lim = (camera.width + 10.0, camera.width + 10.0, camera.height + 10.0, camera.height + 10.0)
    rect = np.empty((4, len(lo_xyz)), dtype=np.int64)
    with np.errstate(invalid="ignore"):
        for i, (x, sign) in enumerate(zip(bounds, (-pad, pad, -pad, pad), strict=True)):
            rect[i] = np.rint(np.nan_to_num(np.clip(x + sign, -10.0, lim[i]), nan=0.0))
    return rect, front, behind


def _classify(camera: Camera, sat: np.ndarray, lo_xyz, extent) -> np.ndarray:
    """(K,) int codes (_IN_ALL ...) of cells for one camera, from the summed-area table."""
    rect, front, behind = _cell_rects(camera, lo_xyz, extent)
    W, H = camera.width, camera.height
    u0, u1, v0, v1 = rect
    full_in_image = front & (u0 >= 0) & (u1 < W) & (v0 >= 0) & (v1 < H)
    cu0, cu1 = np.clip(u0, 0, W), np.clip(u1 + 1, 0, W)
    cv0, cv1 = np.clip(v0, 0, H), np.clip(v1 + 1, 0, H)
    area = np.maximum(cu1 - cu0, 0) * np.maximum(cv1 - cv0, 0)
    count = sat[cv1, cu1] - sat[cv0, cu1] - sat[cv1, cu0] + sat[cv0, cu0]
    count = np.where(area > 0, count, 0)
    code = np.full(rect.shape[1], _MIXED, dtype=np.int8)
    code[front & ~full_in_image & (count == area)] = _NOCARVE
    code[front & (area == 0)] = _UNSEEN
    code[behind] = _UNSEEN
    code[full_in_image & (count == area)] = _IN_ALL
    code[full_in_image & (count == 0)] = _OUT_ALL
    return code


def carve_octree(
    cameras: list[Camera],
    masks,
    grid: VoxelGrid,
    *,
    max_outside: int = 0,
    min_views: int = 1,
    levels: int = 3,
) -> np.ndarray:
    """Coarse-to-fine carving; returns exactly the occupancy of ``carve_full`` (see module doc)."""
    padded = _padded_masks(cameras, masks)
    sats = [cv2.integral(np.asarray(m, dtype=np.uint8)) for m in masks]  # (H+1, W+1) int32
    shape = np.asarray(grid.shape, dtype=np.int64)
    n_cams = len(cameras)
    size = 1 << levels
    n_cells = -(-shape // size)
    cells = np.stack(np.meshgrid(*[np.arange(n) for n in n_cells], indexing="ij"), -1).reshape(
        -1, 3
    )
    full_per_level: dict[int, np.ndarray] = {}
    occ_leaf = np.zeros(0, dtype=np.int64)
    for level in range(levels, -1, -1):
        size = 1 << level
        if cells.size == 0:
            break
        if level == 0:
            keep = _voxel_test(cameras, padded, grid, cells, max_outside, min_views)
            occ_leaf = cells[keep]
            break
        # the box spanning the cell's voxel centres (cells at the far edges of the grid reach
        # past it: a larger box only makes the test more conservative)
        lo_xyz = grid.origin + grid.spacing * (cells * size)
        extent = grid.spacing * (size - 1)
        codes = np.stack(
            [_classify(c, s, lo_xyz, extent) for c, s in zip(cameras, sats, strict=True)], axis=1
        )
        n_in = np.count_nonzero(codes == _IN_ALL, axis=1)
        n_out = np.count_nonzero(codes == _OUT_ALL, axis=1)
        n_nocarve = np.count_nonzero((codes == _NOCARVE) | (codes == _UNSEEN), axis=1)
        n_unseen = np.count_nonzero(codes == _UNSEEN, axis=1)
        empty = (n_out > max_outside) | (n_cams - n_unseen < min_views)
        full = ~empty & (n_cams - n_in - n_nocarve <= max_outside) & (n_in + n_out >= min_views)
        full_per_level[level] = cells[full]
        split = cells[~empty & ~full]
        children = (split[:, None, :] * 2 + _CORNERS[None]).reshape(-1, 3)
        child_size = size // 2
        cells = children[np.all(children * child_size < shape, axis=1)]
    occ = np.zeros(grid.shape, dtype=bool)
    for level, full in full_per_level.items():
        if full.size == 0:
            continue
        size = 1 << level
        coarse = np.zeros(tuple(-(-shape // size)), dtype=bool)
        coarse[full[:, 0], full[:, 1], full[:, 2]] = True
        up = coarse.repeat(size, 0).repeat(size, 1).repeat(size, 2)
        occ |= up[: shape[0], : shape[1], : shape[2]]
    if occ_leaf.size:
        occ[occ_leaf[:, 0], occ_leaf[:, 1], occ_leaf[:, 2]] = True
    return occ


# ---------------------------------------------------------------------------- lookup table
class VoxelLUT:
    """Per-rig table of the pixel every voxel centre projects to, in every camera.

    Built once for a rig and a grid (``C x N`` int32, N voxels); carving a frame is then one
    gather per camera. Worth it when many frames share the rig.

    Parameters
    ----------
    cameras : list of C Camera
    grid : VoxelGrid
    """

    def __init__(self, cameras: list[Camera], grid: VoxelGrid):
        self.cameras = list(cameras)
        self.grid = grid
        n = grid.n_voxels
        self.pixels = np.empty((len(cameras), n), dtype=np.int32)
        for start in range(0, n, _CHUNK):
            lin = np.arange(start, min(start + _CHUNK, n), dtype=np.int64)
            ijk = np.stack(np.unravel_index(lin, grid.shape), axis=1).astype(np.float64)
            x, y, z = (grid.origin[a] + grid.spacing * ijk[:, a] for a in range(3))
            for c, cam in enumerate(cameras):
                self.pixels[c, lin] = _voxel_pixels(cam, x, y, z)
        sentinel = np.array([c.width * c.height for c in cameras])[:, None]
        self.n_seen = np.count_nonzero(self.pixels < sentinel, axis=0).astype(np.int16)

    def carve(self, masks, *, max_outside: int = 0, min_views: int = 1) -> np.ndarray:
        """(nx, ny, nz) bool occupancy of ``masks`` (same rule and result as ``carve_full``)."""
        padded = _padded_masks(self.cameras, masks)
        outside = np.zeros(self.grid.n_voxels, dtype=np.int16)
        for c in range(len(self.cameras)):
            outside += ~padded[c][self.pixels[c]]
        return ((outside <= max_outside) & (self.n_seen >= min_views)).reshape(self.grid.shape)
