"""Volume of interest from the data: the cameras' common view, cut down by the silhouette cones.

Used when a scene's ``scene.json`` gives no ``volume``. Two steps:

1. ``common_view``: the box of the region seen (in front of the camera, inside its image) by at
   least ``min_views`` cameras, found by sampling a box around the rig.
2. ``volume_from_silhouettes``: coarse conservative carving of that box with the silhouettes
   (union over a few frames, so a moving subject fits at every one of them), repeated on the
   box of the kept cells until it stops shrinking; then one carving of that box by the rule of
   ``recon.carve`` (voxel centres) at twice the resolution. The result is the bounding box of
   those voxels grown by one voxel and a margin, optionally clipped at a floor height.

The coarse test is conservative: a cell is removed by a camera only when the pixel rectangle
holding the projections of its 8 corners (plus a pixel) lies inside the image and holds no
foreground pixel, and it counts as seen by every camera whose image that rectangle meets. So no
part of the silhouettes' visual hull is lost however coarse the grid; but near the silhouette
outlines such cells overshoot by about their own footprint, hence the final pass.
"""

from __future__ import annotations

import cv2
import numpy as np
import scipy.ndimage as ndi

from checks import EmptyResultError, InputError, check_array
from recon.camera import Camera
from recon.carve import NEAR, carve, project_points
from recon.config import CarvingConfig
from recon.grid import VoxelGrid

__all__ = ["common_view", "volume_from_silhouettes", "union_masks"]

_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)


def _seen(camera: Camera, points: np.ndarray) -> np.ndarray:
    """(N,) bool: in front of ``camera`` and projecting inside its image (rounded pixel)."""
    with np.errstate(invalid="ignore"):  # NaN beyond the lens fold: unseen
        u, v, d = project_points(camera, points[:, 0], points[:, 1], points[:, 2])
        ui, vi = np.rint(u), np.rint(v)
        return (d > NEAR) & (ui >= 0) & (ui < camera.width) & (vi >= 0) & (vi < camera.height)


def common_view(
    cameras: list[Camera], *, min_views: int = 2, samples: int = 48
) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the region seen by at least ``min_views`` cameras.

    Samples the box around the rig (the camera centres' bounding box grown by its largest side
    on every side) on a ``samples``-per-axis lattice.

    Parameters
    ----------
    cameras : list of C Camera
    min_views : int
        Cameras that must see a point (in front, inside the image).
    samples : int
        Lattice points per axis.

    Returns
    -------
    volume_min, volume_max : (3,) float64
        Metres, world; grown by one lattice step and kept inside the sampled box.

    Raises
    ------
    InputError
        No lattice point is seen by ``min_views`` cameras.
    """
    if not 1 <= min_views <= len(cameras):
        raise ValueError(f"min_views: expected 1..{len(cameras)} (cameras), got {min_views}")
    centres = np.array([c.center for c in cameras])
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    size = max(float((hi - lo).max()), 1e-3)
    lo, hi = lo - size, hi + size
    axes = [np.linspace(lo[a], hi[a], samples) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    n_seen = np.zeros(len(pts), dtype=np.int64)
    for cam in cameras:
        n_seen += _seen(cam, pts)
    keep = n_seen >= min_views
    if not keep.any():
        raise InputError(
            f"volume of interest: no point is seen by {min_views} of the cameras "
            f"{[c.name for c in cameras]}; give 'volume' in scene.json"
        )
    step = (hi - lo) / (samples - 1)
    seen = pts[keep]
    return np.maximum(seen.min(axis=0) - step, lo), np.minimum(seen.max(axis=0) + step, hi)


def union_masks(cameras: list[Camera], masks) -> list[np.ndarray]:
    """Per camera, the union over frames of its silhouettes.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C arrays, each (H, W) or (T, H, W) bool
        Silhouettes of camera c (True = foreground), one frame or several.

    Returns
    -------
    list of C (H, W) bool
    """
    if len(masks) != len(cameras):
        raise ValueError(f"masks: expected one entry per camera ({len(cameras)}), got {len(masks)}")
    out = []
    for cam, m in zip(cameras, masks, strict=True):
        m = np.asarray(m)
        if m.ndim == 3:
            m = check_array(m, f"masks[{cam.name}]", shape=(None, cam.height, cam.width), dtype=bool)
            m = m.any(axis=0)
        out.append(check_array(m, f"masks[{cam.name}]", shape=(cam.height, cam.width), dtype=bool))
    return out


def _classify_cells(camera: Camera, sat: np.ndarray, lo_xyz: np.ndarray, step: np.ndarray):
    """What ``camera`` says of cells (lower corners ``lo_xyz`` (K, 3), size ``step`` (3,)).

    Returns
    -------
    may_see : (K,) bool
        Some point of the cell may be seen: a corner lies in front and, when all do, the
        rectangle of the corner projections (+1 px) meets the image.
    empty : (K,) bool
        The cell is wholly in front, its rectangle lies inside the image and holds no
        foreground pixel: no point of it is in this camera's silhouette.
    """
    corners = lo_xyz[None, :, :] + (_CORNERS * step)[:, None, :]  # (8, K, 3)
    with np.errstate(invalid="ignore"):  # NaN beyond the lens fold: never carves
        u, v, d = project_points(camera, corners[..., 0], corners[..., 1], corners[..., 2])
    front = np.all(d > NEAR, axis=0) & np.all(np.isfinite(u) & np.isfinite(v), axis=0)
    some_front = np.any(d > NEAR, axis=0)
    with np.errstate(invalid="ignore"):
        u0 = np.floor(np.nan_to_num(u.min(axis=0), nan=-1.0) - 1.0)
        u1 = np.ceil(np.nan_to_num(u.max(axis=0), nan=-1.0) + 1.0)
        v0 = np.floor(np.nan_to_num(v.min(axis=0), nan=-1.0) - 1.0)
        v1 = np.ceil(np.nan_to_num(v.max(axis=0), nan=-1.0) + 1.0)
    meets = (u1 >= 0) & (v1 >= 0) & (u0 < camera.width) & (v0 < camera.height)
    may_see = some_front & (~front | meets)
    inside = front & (u0 >= 0) & (v0 >= 0) & (u1 < camera.width) & (v1 < camera.height)
    u0, u1, v0, v1 = (np.where(inside, x, 0).astype(np.int64) for x in (u0, u1, v0, v1))
    count = sat[v1 + 1, u1 + 1] - sat[v0, u1 + 1] - sat[v1 + 1, u0] + sat[v0, u0]
    return may_see, inside & (count == 0)


def _best_components(occ: np.ndarray, n_seen: np.ndarray) -> np.ndarray:
    """Keep the 26-connected components of ``occ`` (3-D bool) seen by the most cameras.

    A component's score is the largest ``n_seen`` (3-D int, cameras seeing the cell's centre)
    over its cells; the components with the best score are kept. Cones of a few cameras also
    meet far from the subject (behind it, outside the other cameras' fields of view), but only
    the subject is seen by (nearly) the whole rig; several objects seen by all are all kept.
    """
    labels, n = ndi.label(occ, structure=np.ones((3, 3, 3), dtype=bool))
    if n <= 1:
        return occ
    score = ndi.maximum(n_seen, labels, index=np.arange(1, n + 1))
    best = np.flatnonzero(score == score.max()) + 1
    return np.isin(labels, best)


def _carve_box(cameras, sats, lo, hi, resolution, min_views):
    """Kept cells of a ``resolution``-per-longest-side grid over [lo, hi]: (K, 3) lower corners
    and the (3,) cell size."""
    extent = hi - lo
    n = np.maximum(np.ceil(extent / (extent.max() / resolution) - 1e-9), 1).astype(np.int64)
    step = extent / n
    idx = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    lo_xyz = lo + idx * step
    may_see = np.zeros(len(idx), dtype=np.int64)
    n_seen = np.zeros(len(idx), dtype=np.int64)
    keep = np.ones(len(idx), dtype=bool)
    for cam, sat in zip(cameras, sats, strict=True):
        may, empty = _classify_cells(cam, sat, lo_xyz, step)
        may_see += may
        n_seen += _seen(cam, lo_xyz + step / 2)
        keep &= ~empty
    keep &= may_see >= min_views
    keep = _best_components(keep.reshape(tuple(n)), n_seen.reshape(tuple(n))).ravel()
    return lo_xyz[keep], step


def volume_from_silhouettes(
    cameras: list[Camera],
    masks,
    *,
    resolution: int = 40,
    min_views: int = 2,
    margin: float = 0.0,
    floor_z: float | None = None,
    search: tuple | None = None,
    max_passes: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the silhouettes' visual hull, by coarse conservative carving.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C arrays, each (H, W) or (T, H, W) bool
        Silhouettes per camera (True = foreground); several frames are united.
    resolution : int
        Cells along the longest side of the box carved at each pass (32-48 is plenty: the
        box is refined by repeated passes).
    min_views : int
        Cells fewer cameras see are dropped (2: a single cone has no depth). Of the connected
        regions left, only those seen by the most cameras are kept: cones of a few cameras
        also meet far from the subject (the dino's ring has such regions 1.8 m away, where
        only two cameras look), while the subject is seen by (nearly) the whole rig.
    margin : float
        Metres added on every side of the result.
    floor_z : float or None
        When given, the result starts no lower than this world z (metres): floor shadows and
        the cones under the feet do not extend the box below the floor.
    search : ((3,), (3,)) float64, optional
        Box to carve (metres, world); default ``common_view(cameras, min_views=min_views)``.
    max_passes : int
        Carving passes at most; each one carves the previous box's kept cells.

    Returns
    -------
    volume_min, volume_max : (3,) float64
        Metres, world: the bounding box of the voxel centres kept by carving (``recon.carve``
        rule, ``min_views``) a grid of ``2 * resolution`` voxels along the longest side of the
        converged coarse box, grown by one voxel plus ``margin`` on each side.

    Raises
    ------
    EmptyResultError
        No cell survives (silhouettes empty or inconsistent with the cameras).
    """
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 4:
        raise ValueError(f"resolution: expected an integer >= 4, got {resolution!r}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin: expected a finite number >= 0, got {margin!r}")
    if floor_z is not None and not np.isfinite(floor_z):
        raise ValueError(f"floor_z: expected a finite number or None, got {floor_z!r}")
    if not 1 <= min_views <= len(cameras):
        raise ValueError(f"min_views: expected 1..{len(cameras)} (cameras), got {min_views}")
    united = union_masks(cameras, masks)
    if search is None:
        lo, hi = common_view(cameras, min_views=min_views)
    else:
        lo = check_array(search[0], "search[0]", shape=(3,), copy=True)
        hi = check_array(search[1], "search[1]", shape=(3,), copy=True)
        if np.any(hi <= lo):
            raise ValueError(f"search: max must exceed min, got {lo.tolist()} {hi.tolist()}")
    if floor_z is not None:
        lo[2] = max(lo[2], floor_z)
        if hi[2] <= lo[2]:
            raise InputError(f"volume of interest: the searched box lies below the floor z = {floor_z}")
    sats = [cv2.integral(m.astype(np.uint8)).astype(np.int64) for m in united]
    for _ in range(max_passes):
        kept, step = _carve_box(cameras, sats, lo, hi, resolution, min_views)
        if len(kept) == 0:
            raise EmptyResultError(
                "volume of interest: no region lies inside the silhouettes of "
                f"{min_views} or more of the cameras {[c.name for c in cameras]}"
            )
        new_lo, new_hi = kept.min(axis=0), kept.max(axis=0) + step
        shrunk = np.max((new_lo - lo).clip(0) + (hi - new_hi).clip(0))
        lo, hi = new_lo, new_hi
        if shrunk <= 2 * float(step.max()):  # converged: the box lost at most two cells
            break
    # the conservative cells overshoot the hull by about a cell's footprint in each view: a
    # last pass with the carving rule itself (voxel centres, recon.carve) on a finer grid
    grid = VoxelGrid.from_volume(lo, hi, 2 * resolution)
    occ = carve(cameras, united, grid, CarvingConfig(min_views=min_views))
    if not occ.any():
        raise EmptyResultError(
            "volume of interest: no voxel lies inside the silhouettes of "
            f"{min_views} or more of the cameras {[c.name for c in cameras]}"
        )
    centres = grid.world_from_voxel(np.argwhere(occ).astype(np.float64))
    n_seen = np.zeros(grid.shape, dtype=np.int64)
    n_seen[occ] = sum(_seen(cam, centres).astype(np.int64) for cam in cameras)
    ijk = np.argwhere(_best_components(occ, n_seen)).astype(np.float64)
    lo = grid.world_from_voxel(ijk.min(axis=0)[None])[0] - grid.spacing
    hi = grid.world_from_voxel(ijk.max(axis=0)[None])[0] + grid.spacing
    lo, hi = lo - margin, hi + margin
    if floor_z is not None:
        lo[2] = max(lo[2], floor_z)
    return lo, hi
