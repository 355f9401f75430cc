"""Multi-view consistency of silhouettes: drop the mask components the visual hull does not explain.

A blob that one camera's segmentation finds but no other camera confirms (an object missing
from that camera's clean plate, lights that differ between the plate and the video) carves
nothing away and adds nothing to the hull: the intersection of the cones ignores it. It still
counts in every silhouette comparison. After carving, each camera's mask is split into
8-connected components; a component is kept when the hull's footprint (the occupied voxel
centres projected into the camera, each splatted over the disk its voxel can cover) covers at
least ``min_coverage`` of its pixels, or when it holds at least ``min_share`` of the footprint.
A true silhouette part is covered almost entirely (the hull contains the object) — unless
another camera missed part of the subject (an occluder, a segmentation hole) and the hull lost
it, but then the footprint still falls inside that component, which the share test keeps. A
junk blob is not covered at all, or only by the thin phantom volume its cone leaves where it
happens to cross the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import NEAR, project_points
from mvtrack.recon.grid import VoxelGrid

__all__ = ["ConsistencyReport", "hull_footprint", "points_footprint", "consistent_masks"]


@dataclass(frozen=True)
class ConsistencyReport:
    """What ``consistent_masks`` removed from one camera's mask.

    Attributes
    ----------
    components : int
        Components dropped.
    pixels : int
        Pixels dropped.
    supported : bool
        Some dropped pixel was inside the hull's footprint (the hull had voxels there, so
        re-carving without it changes the hull).
    """

    components: int
    pixels: int
    supported: bool


def _surface(occ: np.ndarray) -> np.ndarray:
    """Occupied voxels with an empty (or out-of-grid) 6-neighbour: a solid projects as its surface."""
    inner = np.zeros(occ.shape, dtype=bool)
    inner[1:-1, 1:-1, 1:-1] = occ[1:-1, 1:-1, 1:-1]
    for a in range(3):
        for step in (1, -1):
            inner[1:-1, 1:-1, 1:-1] &= np.roll(occ, step, axis=a)[1:-1, 1:-1, 1:-1]
    return occ & ~inner


def hull_footprint(camera: Camera, occupancy: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    """Pixels of ``camera`` the occupied voxels can cover.

    Every occupied voxel centre on the hull's surface (the interior projects inside it) is
    projected (lens distortion applied) and the hit pixels are dilated by the largest projected
    half-diagonal of a voxel (``sqrt(3) / 2`` voxel edges at the nearest occupied depth), so the
    footprint contains the projection of the voxel union.

    Parameters
    ----------
    camera : Camera
    occupancy : (nx, ny, nz) bool
        Carved voxels on ``grid``.
    grid : VoxelGrid

    Returns
    -------
    (H, W) bool
    """
    occ = check_array(occupancy, "occupancy", shape=grid.shape, dtype=bool)
    return points_footprint(camera, _surface_centres(occ, grid), grid.spacing)


def _surface_centres(occ: np.ndarray, grid: VoxelGrid) -> tuple[np.ndarray, ...]:
    ijk = np.nonzero(_surface(occ))
    return tuple(grid.origin[a] + grid.spacing * ijk[a] for a in range(3))


def points_footprint(camera: Camera, xyz: tuple[np.ndarray, ...], spacing: float, *,
                     tight: bool = False) -> np.ndarray:
    """(H, W) bool the pixels covered by voxels of size ``spacing`` centred at ``xyz`` (three
    (N,) arrays, world frame, metres): each projected centre dilated by the voxel's largest
    image radius at the nearest depth (conservative); with ``tight``, by half the voxel's edge
    at the median depth (its own image size: what the voxels show, not what they may touch)."""
    foot = np.zeros((camera.height, camera.width), dtype=np.uint8)
    u, v, depth = project_points(camera, *xyz)
    with np.errstate(invalid="ignore"):
        ui, vi = np.rint(u), np.rint(v)
        ok = (depth > NEAR) & (ui >= 0) & (ui < camera.width) & (vi >= 0) & (vi < camera.height)
    if not ok.any():
        return foot > 0
    foot[vi[ok].astype(np.int64), ui[ok].astype(np.int64)] = 1
    focal = max(camera.K[0, 0], camera.K[1, 1])
    if tight:
        radius = int(np.rint(0.5 * spacing * focal / np.median(depth[ok])))
    else:
        radius = int(np.ceil(0.5 * np.sqrt(3.0) * spacing * focal / depth[ok].min()))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.dilate(foot, disk) > 0


def consistent_masks(
    cameras: list[Camera],
    masks,
    occupancy: np.ndarray,
    grid: VoxelGrid,
    *,
    min_coverage: float = 0.5,
    min_share: float = 0.05,
    skip: frozenset[str] = frozenset(),
) -> tuple[list[np.ndarray], dict[str, ConsistencyReport]]:
    """Remove from each mask the connected components the visual hull does not explain.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C (H_c, W_c) bool
        The silhouettes the hull was carved from.
    occupancy : (nx, ny, nz) bool
        The carved voxels on ``grid`` (non-empty for anything to be kept).
    grid : VoxelGrid
    min_coverage : float
        A component is kept when at least this fraction (0, 1] of its pixels lies in the
        hull's footprint (``hull_footprint``) ...
    min_share : float
        ... or when it holds at least this fraction [0, 1] of the footprint's pixels inside the
        mask. The component holding the largest share is always kept.
    skip : frozenset of str
        Names of cameras whose masks pass through unchanged (e.g. ones that carved nothing).

    Returns
    -------
    masks : list of C (H_c, W_c) bool
        The cleaned masks (new arrays; the inputs are not modified).
    reports : dict
        Camera name -> ``ConsistencyReport`` for the cameras that lost something.
    """
    if len(masks) != len(cameras):
        raise ValueError(f"masks: expected one per camera ({len(cameras)}), got {len(masks)}")
    if not 0 < min_coverage <= 1:
        raise ValueError(f"min_coverage: expected a number in (0, 1], got {min_coverage!r}")
    if not 0 <= min_share <= 1:
        raise ValueError(f"min_share: expected a number in [0, 1], got {min_share!r}")
    occ = check_array(occupancy, "occupancy", shape=grid.shape, dtype=bool)
    xyz = _surface_centres(occ, grid)
    out, reports = [], {}
    for cam, mask in zip(cameras, masks, strict=True):
        m = check_array(mask, f"masks[{cam.name}]", shape=(cam.height, cam.width), dtype=bool)
        if cam.name in skip or not m.any():
            out.append(m.copy())
            continue
        n, labels = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)
        foot = points_footprint(cam, xyz, grid.spacing)
        area = np.bincount(labels.ravel(), minlength=n)
        covered = np.bincount(labels[foot], minlength=n)
        covered[0] = 0  # label 0 is the background
        # unexplained: little of the component is covered, and it holds little of the hull's
        # projection (a hull that lost parts, because another camera missed them, covers the
        # true silhouette only partly, but all of its projection falls there)
        drop = (covered < min_coverage * area) & (covered < min_share * covered.sum())
        drop[0] = False
        if covered.any():
            drop[np.argmax(covered)] = False  # the component most of the hull projects into stays
        if not drop.any():
            out.append(m.copy())
            continue
        gone = drop[labels]
        out.append(m & ~gone)
        reports[cam.name] = ConsistencyReport(
            components=int(drop.sum()),
            pixels=int(area[drop].sum()),
            supported=bool(covered[drop].any()),
        )
    return out, reports
