"""One frame's reconstruction on arrays: silhouettes -> carved voxels -> mesh -> oriented points.

``FrameReconstructor`` is what ``mvtrack recon`` computes for a frame (``recon/frames.py`` only
reads the silhouettes, calls it and writes its result): the frame's policy — a camera whose
silhouette is empty while others see the subject carves nothing, and the multi-view
consistency step (``recon.consistency``) drops the mask components the hull does not explain
and carves again when they had made volume. ``reconstruct`` is its single step: the hull of
the masks as given.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from mvtrack.checks import EmptyResultError
from mvtrack.geometry import vertex_normals
from mvtrack.recon.camera import Camera
from mvtrack.recon.carve import VoxelLUT, carve
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig
from mvtrack.recon.consistency import ConsistencyReport, consistent_masks
from mvtrack.recon.fusion import repaired_masks
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.mesh import (
    clean_mesh,
    dilate_silhouettes,
    hull_surface,
    sample_points,
    simplify,
)

__all__ = ["Hull", "reconstruct", "FrameReconstruction", "FrameReconstructor"]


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
    )
    v, f = clean_mesh(v, f, min_component_faces=meshing.min_component_faces)
    v, f = simplify(v, f, meshing)
    n = vertex_normals(v, f)
    t2 = time.perf_counter()
    rng = np.random.default_rng([meshing.seed, frame])
    pts, pn = sample_points(v, f, n, meshing.n_points, rng)
    t3 = time.perf_counter()
    return Hull(v, f, n, pts, pn, occ, grid, {"carve": t1 - t0, "mesh": t2 - t1, "points": t3 - t2})


@dataclass(frozen=True, eq=False)
class FrameReconstruction:
    """What ``FrameReconstructor`` made of one frame.

    Attributes
    ----------
    hull : Hull
        The final hull (after the consistency re-carve, when there was one).
    masks : list of C (H_c, W_c) bool
        The frame's silhouettes after the consistency step (the run's ``silhouettes/``).
    empty_cameras : tuple of str
        Cameras whose input silhouette was empty (they carved nothing this frame).
    dropped : dict
        Camera name -> ``ConsistencyReport`` of what the consistency step removed.
    recarved : bool
        The hull was carved again from the cleaned masks.
    carved_masks : list of C (H_c, W_c) bool
        What the hull was carved from: ``masks`` with empty cameras all foreground, and with
        ``carving.method = "probabilistic"`` the pixels the occupancy posterior repaired.
    seconds : dict
        Wall time of each step (``carve``, ``mesh``, ``points``, summed over both carves;
        ``consistency``).
    """

    hull: Hull
    masks: list
    empty_cameras: tuple
    dropped: dict
    recarved: bool
    carved_masks: list
    seconds: dict = field(default_factory=dict)


def empty_cameras(cameras: list[Camera], masks) -> tuple[str, ...]:
    """Names of the cameras whose silhouette has no foreground pixel."""
    if len(masks) != len(cameras):
        raise ValueError(f"masks: expected one per camera ({len(cameras)}), got {len(masks)}")
    return tuple(c.name for c, m in zip(cameras, masks, strict=True) if not np.any(m))


class FrameReconstructor:
    """Silhouettes of a frame in, hull mesh and oriented points out: what ``mvtrack recon`` computes.

    Policy (docs/recon.md): a camera whose silhouette is empty while others see something has
    lost the subject (segmentation failure, occlusion) and carves nothing this frame; with
    ``carving.method = "probabilistic"`` the masks are first repaired by the occupancy
    posterior of the foreground probabilities (``recon.fusion``); with
    ``segmentation.consistency`` the mask components the hull does not explain are dropped
    (``recon.consistency.consistent_masks``) and, when a dropped component had supported some
    voxels, the frame is carved and meshed again from the cleaned masks (if nothing is left
    then, the first hull and the masks as given are kept).

    Parameters
    ----------
    cameras : list of C Camera
    grid : VoxelGrid
        Volume of interest and voxel size (``recon.frames.make_grid`` for a scene).
    segmentation : SegmentationConfig, optional
        Only the ``consistency*`` options are used here (segmenting is ``recon.segment``'s).
    carving, meshing : configs, optional
        With ``carving.lookup_table`` the table is built on the first frame and reused.
    """

    def __init__(
        self,
        cameras: list[Camera],
        grid: VoxelGrid,
        *,
        segmentation: SegmentationConfig | None = None,
        carving: CarvingConfig | None = None,
        meshing: MeshingConfig | None = None,
    ):
        if not isinstance(grid, VoxelGrid):
            raise TypeError(f"grid: expected a VoxelGrid, got {type(grid).__name__}")
        self.cameras = list(cameras)
        self.grid = grid
        self.segmentation = segmentation or SegmentationConfig()
        self.carving = carving or CarvingConfig()
        self.meshing = meshing or MeshingConfig()
        self._lut: VoxelLUT | None = None

    @property
    def lut(self) -> VoxelLUT | None:
        """The rig's lookup table (built on first use) when ``carving.lookup_table``, else None."""
        if self.carving.lookup_table and self._lut is None:
            self._lut = VoxelLUT(self.cameras, self.grid)
        return self._lut

    def _hull(self, masks, frame: int) -> Hull:
        return reconstruct(self.cameras, masks, self.grid, carving=self.carving, meshing=self.meshing,
                           frame=frame, lut=self.lut)

    def __call__(self, masks, *, probabilities=None, frame: int = 0) -> FrameReconstruction:
        """Reconstruct one frame.

        Parameters
        ----------
        masks : sequence of C (H_c, W_c) bool
            The frame's silhouettes, in camera order.
        probabilities : sequence of C (H_c, W_c) float, optional
            Foreground probabilities in [0, 1] (``recon.foreground``), used by
            ``carving.method = "probabilistic"``; without them the masks count as 0/1
            probabilities (and the result is the exact hull's).
        frame : int
            Frame index (seeds the point sampling with ``meshing.seed``).

        Returns
        -------
        FrameReconstruction

        Raises
        ------
        EmptyResultError
            The hull is empty (every silhouette empty, or nothing inside all of them).
        """
        masks = [np.asarray(m) for m in masks]
        empty = empty_cameras(self.cameras, masks)
        # every camera empty: nothing is replaced, and the carve finds the hull empty
        lost = frozenset(empty) if len(empty) < len(masks) else frozenset()

        # without probabilities the masks are 0/1 ones, and the fusion's result is the exact hull
        probabilistic = self.carving.method == "probabilistic" and probabilities is not None
        seconds: dict[str, float] = {}

        def carving_masks(ms, probs):
            if probabilistic:
                t0 = time.perf_counter()
                ones = [np.ones(m.shape, np.float32) if c.name in lost else p
                        for c, m, p in zip(self.cameras, ms, probs, strict=True)]
                ms = repaired_masks(self.cameras, ms, ones, self.grid, self.carving, lut=self.lut)[0]
                seconds["fusion"] = seconds.get("fusion", 0.0) + time.perf_counter() - t0
            return [np.ones_like(m) if c.name in lost else m for c, m in zip(self.cameras, ms, strict=True)]

        carved = carving_masks(masks, probabilities)
        hull = self._hull(carved, frame)
        seconds.update(hull.seconds)
        dropped: dict[str, ConsistencyReport] = {}
        recarved, final = False, masks
        if self.segmentation.consistency:
            t0 = time.perf_counter()
            cleaned, dropped = consistent_masks(
                self.cameras, masks, hull.occupancy, self.grid,
                min_coverage=self.segmentation.consistency_min_coverage,
                min_share=self.segmentation.consistency_min_share, skip=frozenset(empty),
            )
            seconds["consistency"] = time.perf_counter() - t0
            final = cleaned
            if any(r.supported for r in dropped.values()):
                probs = probabilities
                if probabilistic:  # what the step dropped is not foreground for the fusion either
                    probs = [np.where(m & ~c, 0.0, p).astype(np.float32)
                             for m, c, p in zip(masks, cleaned, probabilities, strict=True)]
                try:
                    again_masks = carving_masks(cleaned, probs)
                    again = self._hull(again_masks, frame)
                except EmptyResultError:
                    # the dropped parts were all the hull had: keep the first hull and its masks
                    final, dropped = masks, {}
                else:
                    hull, recarved, carved = again, True, again_masks
                    for k, v in again.seconds.items():
                        seconds[k] += v
        return FrameReconstruction(hull, final, empty, dropped, recarved, carved, seconds)
