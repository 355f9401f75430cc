"""Volume of interest from the data: the cameras' common view, cut down by the silhouette cones.

Used when a scene's ``scene.json`` gives no ``volume``. Two steps:

1. ``common_view``: the box of the region seen (in front of the camera, inside its image) by at
   least ``min_views`` cameras, found by sampling a box around the rig.
2. ``volume_from_silhouettes``: carving passes over that box with the silhouettes (union over a
   few frames, so a moving subject fits at every one of them), each on the box the previous
   pass kept, until it stops shrinking; then a last pass at twice the resolution. The result is
   the bounding box of its voxels grown by two voxels and a margin, optionally clipped at a
   floor height.

Every pass carves by the rule of ``recon.carve`` (voxel centres; a camera that does not see a
voxel does not carve it). The coarse passes carve masks dilated by the voxel's footprint, so
thin parts falling between coarse voxel centres survive, and grow their box by three voxels.
Of the connected regions a pass keeps, only those seen by the most cameras stay: cones of a
few cameras also cross far from the subject, where the other cameras do not look.
"""

from __future__ import annotations

import cv2
import numpy as np
import scipy.ndimage as ndi
from mvtrack.checks import EmptyResultError, InputError, check_array
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import NEAR, carve, project_points
from mvtrack.recon.config import CarvingConfig
from mvtrack.recon.grid import VoxelGrid

__all__ = ["common_view", "volume_from_silhouettes", "union_masks", "sample_frames"]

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


def _best_components(occ: np.ndarray, n_seen: np.ndarray) -> np.ndarray:
    """Keep the 26-connected components of ``occ`` (3-D bool) seen by the most cameras.

    A component's score is the largest ``n_seen`` (3-D int, cameras seeing the voxel's centre)
    over its voxels; the components with the best score are kept. Cones of a few cameras also
    meet far from the subject (behind it, outside the other cameras' fields of view), but only
    the subject is seen by (nearly) the whole rig; several objects seen by all are all kept.
    """
    labels, n = ndi.label(occ, structure=np.ones((3, 3, 3), dtype=bool))
    if n <= 1:
        return occ
    score = ndi.maximum(n_seen, labels, index=np.arange(1, n + 1))
    best = np.flatnonzero(score == score.max()) + 1
    return np.isin(labels, best)


def _footprint_px(camera: Camera, lo: np.ndarray, hi: np.ndarray, spacing: float) -> int:
    """Pixels covered by half a voxel diagonal at the box centre's depth (1..32)."""
    depth = float(np.linalg.norm((lo + hi) / 2 - camera.center))
    f = float(max(camera.K[0, 0], camera.K[1, 1]))
    return int(np.clip(np.ceil(f * 0.87 * spacing / max(depth, 1e-6)), 1, 32))


def _carve_pass(cameras, masks, lo, hi, resolution, min_views, *, dilate: bool):
    """Bounding box (lo, hi) of the best components of one carving, grown by two voxels (a
    narrow cap of the hull can fall between voxel centres) or three when ``dilate`` (what a
    coarse pass misses lies within reach of the next one)."""
    grid = VoxelGrid.from_volume(lo, hi, resolution)
    if dilate:  # thin parts between coarse voxel centres survive on masks grown by a footprint
        masks = [
            cv2.dilate(m.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)
            for m, r in ((m, _footprint_px(c, lo, hi, grid.spacing)) for m, c in zip(masks, cameras))
        ]
    occ = carve(cameras, masks, grid, CarvingConfig(min_views=min_views))
    if not occ.any():
        raise EmptyResultError(
            "volume of interest: no region lies inside the silhouettes of "
            f"{min_views} or more of the cameras {[c.name for c in cameras]}"
        )
    centres = grid.world_from_voxel(np.argwhere(occ).astype(np.float64))
    n_seen = np.zeros(grid.shape, dtype=np.int64)
    n_seen[occ] = sum(_seen(cam, centres).astype(np.int64) for cam in cameras)
    ijk = np.argwhere(_best_components(occ, n_seen)).astype(np.float64)
    grow = (3 if dilate else 2) * grid.spacing
    lo = grid.world_from_voxel(ijk.min(axis=0)[None])[0] - grow
    hi = grid.world_from_voxel(ijk.max(axis=0)[None])[0] + grow
    return lo, hi, grid.spacing


def volume_from_silhouettes(
    cameras: list[Camera],
    masks,
    *,
    resolution: int = 40,
    min_views: int = 2,
    margin: float = 0.0,
    floor_z: float | None = None,
    search: tuple | None = None,
    max_passes: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the silhouettes' visual hull, by coarse-to-fine carving passes.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C arrays, each (H, W) or (T, H, W) bool
        Silhouettes per camera (True = foreground); several frames are united.
    resolution : int
        Voxels along the longest side of the box carved at each coarse pass (32-48 is plenty:
        the box is refined by repeated passes).
    min_views : int
        Voxels fewer cameras see are dropped (2: a single cone has no depth). Of the connected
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
        Carving passes at most (the last one included); each coarse pass carves the previous
        pass's box, at least three of them, until no side moves by more than 3.5 voxels.

    Returns
    -------
    volume_min, volume_max : (3,) float64
        Metres, world: the bounding box of the voxel centres kept by carving (``recon.carve``
        rule, ``min_views``) a grid of ``2 * resolution`` voxels along the longest side of the
        converged coarse box, grown by two voxels plus ``margin`` on each side.

    Raises
    ------
    EmptyResultError
        No voxel survives (silhouettes empty or inconsistent with the cameras).
    """
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 4:
        raise ValueError(f"resolution: expected an integer >= 4, got {resolution!r}")
    if isinstance(max_passes, bool) or not isinstance(max_passes, int) or max_passes < 2:
        raise ValueError(f"max_passes: expected an integer >= 2, got {max_passes!r}")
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
    for n_pass in range(max_passes - 1):
        new_lo, new_hi, spacing = _carve_pass(cameras, united, lo, hi, resolution, min_views,
                                              dilate=True)
        new_lo, new_hi = np.maximum(new_lo, lo), np.minimum(new_hi, hi)
        # converged when no side moved by more than the three voxels the pass grows it by
        converged = max(np.abs(new_lo - lo).max(), np.abs(new_hi - hi).max()) <= 3.5 * spacing
        lo, hi = new_lo, new_hi
        if converged and n_pass >= 2:  # the first passes may keep far cone crossings
            break
    lo, hi, _ = _carve_pass(cameras, united, lo, hi, 2 * resolution, min_views, dilate=False)
    lo, hi = lo - margin, hi + margin
    if floor_z is not None:
        lo[2] = max(lo[2], floor_z)
    return lo, hi


def sample_frames(n_frames: int, count: int = 5) -> list[int]:
    """Up to ``count`` evenly spaced frame indices of ``0 .. n_frames - 1``, first and last
    included (a moving subject's volume is the union over the sequence)."""
    if n_frames < 1:
        raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
    return sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, min(count, n_frames))})
