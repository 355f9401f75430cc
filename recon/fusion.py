"""Occupancy fusion of per-pixel foreground probabilities (Franco & Boyer, ICCV 2005).

A visual hull is an intersection: a part of the subject that one camera's binary mask misses is
carved away for every camera. Here each camera votes with the foreground probability ``p_c`` of
the pixel a voxel centre projects to (``recon.foreground``), through a sensor model with a
false-negative prior ``fn`` (the subject's pixel reads as background) and a false-positive prior
``fp`` (an empty voxel's pixel reads as foreground — near the subject mostly because another
voxel on the same ray is occupied, so foreground votes weigh little). The voxel's log-odds of
occupancy (equal priors) is the sum over the cameras that see it of

    l_c = log[(p_c (1 - fn) + (1 - p_c) fn) / (p_c fp + (1 - p_c)(1 - fp))],

and the voxel is occupied when it is > 0 (posterior 0.5). A camera whose pixel is confident
background (``p_c`` below ``veto_level``) carves whatever the others say; an ambiguous pixel
(a camouflaged patch: the plate and the subject's colours both explain it) is outvoted.

**The priors per view** (``rig_false_positive``): ``fp`` = 0.5 (a foreground pixel at most
doubles a voxel's odds) on rigs up to 8 views, raised on larger rigs so that all the other views'
certain foreground weighs at most ``7 log 2`` (a certain background pixel vetoes on any rig).
A view's weight does not grow as the rig shrinks: on 4 views the 1-of-n hull (three cones) is
loose, and a weight raised to make three views outvote what seven do on 8 (fp = 0.20) kept the
real studio's backdrop near the outline (pixels of ``p`` 0.6-6%). The cost: on a 4-camera render
a camouflaged subject's misses read the same ``p`` and are repaired less (hull error 3.65%
against 1.66% with fp = 0.20 and the exact hull's 5.17%; docs/recon.md, "The prior on small rigs").

**One view's miss, not two.** A voxel outside the binary masks of two or more cameras is carved
whatever the probabilities say: the fusion repairs a miss of one view that all the others
contradict (the 1-of-n hull of the binary masks bounds the posterior's support). Without that
bound a band of confident false foreground around the outline in every view — the codec's smear
of the moving outline in mp4 videos, a plate that does not model the backdrop — is kept, since
no view vetoes it (the mp4 dancer's fused hull: 69% silhouette error on frames 0-3 without the
bound, 22% with it, the exact hull 9.8%; docs/recon.md). Restricting the repair further to the
holes and notches of the disagreeing view's mask (its morphological closing) was measured and
left out: the camouflage misses are mostly not holes (2% of the missed pixels) and a closing of
16 px covers only 69% of them, while 46% of the mp4 smear inside the 1-of-n hull lies within
an 8 px closing of the view's mask (the concavities between limbs).

**The plate check** (``recon.foreground.plate_check``, ``[carving] plate_check``): a view whose
plate model fails on the frame near its mask votes with its binary mask (``p`` = 0/1), which
vetoes everything outside it, as in the exact hull; when every view votes so (and a background
pixel vetoes) the posterior is the exact hull and the fusion is skipped (the mp4 dancer: 9.6%
silhouette error against the exact hull's 9.5%, unchecked 19.9%; docs/recon.md).

Octree-accelerated as the exact hull: no voxel whose pixel is below the veto level in some
camera can be occupied, so the exact octree carve of the masks ``p >= veto_level`` (or the
binary mask), within the 1-of-n hull of the binary masks, bounds the posterior's support, and
the log-odds is evaluated on those voxels only.

Surface at posterior 0.5 through the existing meshing: each camera's mask is *repaired* with the
ambiguous pixels onto which occupied voxels that camera outvoted project (each voxel centre grown
by the voxel's own image size, half its edge at the voxels' median depth), and the exact hull of
the repaired masks is meshed as usual (fused signed distance, marching cubes). Where no pixel is
ambiguous the repaired masks are the masks and the hull is the exact one. (The conservative
footprint of ``recon.consistency``, half a diagonal at the nearest depth, less one-pixel slivers,
lost what the posterior had kept: on the camouflaged dancer 55% of the fused hull's missed voxels
had posterior > 0.5; docs/recon.md.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from mvtrack.checks import check_array
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import NEAR, VoxelLUT, carve, project_points
from mvtrack.recon.config import CarvingConfig
from mvtrack.recon.consistency import points_footprint
from mvtrack.recon.grid import VoxelGrid

__all__ = ["log_likelihood_ratio", "veto_level", "rig_false_positive", "occupancy_log_odds", "repaired_masks"]

VIEW_WEIGHT = np.log(2.0)  # nats of one view's certain foreground at most (fp = 0.5: it doubles the odds)
FOREGROUND_WEIGHT = 7 * np.log(2.0)  # nats of certain foreground in all other views at most (8 views at fp = 0.5)


def rig_false_positive(n_cameras: int, *, false_negative: float) -> float:
    """The default false-positive prior: one view's certain foreground weighs at most
    ``VIEW_WEIGHT`` (``log 2``, fp = 0.5: a sensor prior, the same on any rig up to 8 views) and
    the other ``n_cameras - 1`` views' together at most ``FOREGROUND_WEIGHT`` (``7 log 2``, so a
    view's certain background vetoes on any rig: 0.72 for 16 views, 0.86 for 32).

    The foreground weight of a view is ``log((1 - fn) / fp)``; on rigs of 8 views or fewer
    fp = ``(1 - fn) / 2`` and a pixel below ``2^-C`` vetoes (1/16 on 4 views). The former rule
    (the total ``7 log 2`` on every rig, fp = 0.20 on 4 views) let three loose cones outvote
    pixels of ``p`` 0.6-6%, which on the real 4-camera studio are mostly the backdrop near the
    outline (hull IoU 0.806 against the exact hull's 0.828; now 0.834; docs/recon.md)."""
    n = max(int(n_cameras) - 1, 1)
    return float((1 - false_negative) * np.exp(-min(VIEW_WEIGHT, FOREGROUND_WEIGHT / n)))


def log_likelihood_ratio(p: np.ndarray, *, false_negative: float, false_positive: float) -> np.ndarray:
    """Per-view log-likelihood ratio ``l_c`` of occupied vs empty for foreground probability ``p``.

    Parameters
    ----------
    p : array of float in [0, 1]
    false_negative, false_positive : float
        Sensor priors in (0, 1), ``false_negative + false_positive < 1``.

    Returns
    -------
    array of float64, the shape of ``p``
    """
    p = np.asarray(p, dtype=np.float64)
    fn, fp = float(false_negative), float(false_positive)
    return np.log((p * (1 - fn) + (1 - p) * fn) / (p * fp + (1 - p) * (1 - fp)))


def veto_level(n_cameras: int, *, false_negative: float, false_positive: float) -> float:
    """The probability below which one camera's vote makes a voxel empty even when the
    ``n_cameras - 1`` others are certain of foreground (``p = 1``): the root of
    ``l(p) = -(n_cameras - 1) l(1)``; 0 when no probability vetoes."""
    fn, fp = float(false_negative), float(false_positive)
    a = np.exp(-(n_cameras - 1) * np.log((1 - fn) / fp))
    den = (1 - 2 * fn) - a * (2 * fp - 1)
    p = (a * (1 - fp) - fn) / den if den > 0 else 0.0
    return float(np.clip(p, 0.0, 1.0))


def _pixels(camera: Camera, xyz) -> np.ndarray:
    u, v, d = project_points(camera, *xyz)
    with np.errstate(invalid="ignore"):
        ui, vi = np.rint(u), np.rint(v)
        seen = (d > NEAR) & (ui >= 0) & (ui < camera.width) & (vi >= 0) & (vi < camera.height)
    flat = np.full(u.shape, -1, dtype=np.int64)
    flat[seen] = vi[seen].astype(np.int64) * camera.width + ui[seen].astype(np.int64)
    return flat


def occupancy_log_odds(cameras: list[Camera], probabilities, grid: VoxelGrid, ijk: np.ndarray, *,
                       false_negative, false_positive) -> np.ndarray:
    """(N,) float64 log-odds of occupancy of the voxels ``ijk`` (N, 3) int64 (module doc).

    ``false_negative`` and ``false_positive`` are scalars or one value per camera. Cameras that
    do not see a voxel centre do not vote.
    """
    n = len(cameras)
    fns = np.broadcast_to(np.asarray(false_negative, dtype=np.float64), (n,))
    fps = np.broadcast_to(np.asarray(false_positive, dtype=np.float64), (n,))
    xyz = tuple(grid.origin[a] + grid.spacing * ijk[:, a].astype(np.float64) for a in range(3))
    total = np.zeros(len(ijk))
    for cam, prob, fn, fp in zip(cameras, probabilities, fns, fps, strict=True):
        flat = _pixels(cam, xyz)
        seen = flat >= 0
        total[seen] += log_likelihood_ratio(np.asarray(prob).ravel()[flat[seen]], false_negative=fn,
                                            false_positive=fp)
    return total


def repaired_masks(cameras: list[Camera], masks, probabilities, grid: VoxelGrid, carving: CarvingConfig, *,
                   lut: VoxelLUT | None = None):
    """Masks repaired by the occupancy posterior, and the posterior's occupied voxels.

    Parameters
    ----------
    cameras : list of C Camera
    masks : sequence of C (H_c, W_c) bool
        Binary silhouettes (the thresholded segmentation).
    probabilities : sequence of C (H_c, W_c) float
        Foreground probabilities in [0, 1] (``recon.foreground``).
    grid : VoxelGrid
    carving : CarvingConfig
        ``false_negative``, ``false_positive`` (None: ``rig_false_positive``), ``min_views``,
        ``max_memory_gb``.
    lut : VoxelLUT, optional

    Returns
    -------
    masks : list of C (H_c, W_c) bool
        Each mask with the ambiguous pixels its camera was outvoted on.
    occupied : (nx, ny, nz) bool
        Voxels of posterior > 0.5.
    """
    if not (len(masks) == len(probabilities) == len(cameras)):
        raise ValueError(f"masks, probabilities: expected one per camera ({len(cameras)}), "
                         f"got {len(masks)} and {len(probabilities)}")
    fn, fp = carving.false_negative, carving.false_positive
    if fp is None:
        fp = rig_false_positive(len(cameras), false_negative=fn)
    level = veto_level(len(cameras), false_negative=fn, false_positive=fp)
    ms, ps = [], []
    for cam, m, p in zip(cameras, masks, probabilities, strict=True):
        ms.append(check_array(m, f"masks[{cam.name}]", shape=(cam.height, cam.width), dtype=bool))
        ps.append(check_array(p, f"probabilities[{cam.name}]", shape=(cam.height, cam.width)))
    bound = CarvingConfig(min_views=carving.min_views, max_memory_gb=carving.max_memory_gb)
    if level > 0 and all(np.array_equal(p, m) for m, p in zip(ms, ps, strict=True)):
        # every view votes with its binary mask (given masks, or no view passed the plate
        # check) and a background pixel vetoes: the posterior is the exact hull, nothing to repair
        return [m.copy() for m in ms], carve(cameras, ms, grid, bound, lut=lut)
    support = [m | (p >= level) for m, p in zip(ms, ps, strict=True)]
    loose = carve(cameras, support, grid, bound, lut=lut)
    # one view's miss is repairable, not two: outside the binary masks of two or more views a
    # voxel is carved (the 1-of-n hull of the masks bounds the posterior's support)
    loose &= carve(cameras, ms, grid, replace(bound, max_outside=1), lut=lut)
    ijk = np.argwhere(loose)
    occupied = np.zeros(grid.shape, dtype=bool)
    if ijk.size == 0:
        return [m.copy() for m in ms], occupied
    odds = occupancy_log_odds(cameras, ps, grid, ijk, false_negative=fn, false_positive=fp)
    keep = ijk[odds > 0]
    occupied[keep[:, 0], keep[:, 1], keep[:, 2]] = True
    xyz_all = tuple(grid.origin[a] + grid.spacing * keep[:, a].astype(np.float64) for a in range(3))
    out = []
    for cam, m, sup in zip(cameras, ms, support, strict=True):
        flat = _pixels(cam, xyz_all)
        outvoted = (flat >= 0) & ~m.ravel()[np.maximum(flat, 0)]
        if not outvoted.any():
            out.append(m.copy())
            continue
        xyz = tuple(c[outvoted] for c in xyz_all)
        out.append(m | (points_footprint(cam, xyz, grid.spacing, tight=True) & sup))
    return out, occupied
