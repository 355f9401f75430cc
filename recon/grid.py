"""The voxel grid of a reconstruction and the volume of interest it covers.

Convention (docs/recon.md): voxel ``(i, j, k)`` (array index order = world x, y, z) is the cube
``[min + (i, j, k) * spacing, min + (i, j, k + 1) * spacing]`` of the volume; its **centre**
``world_from_voxel((i, j, k)) = origin + spacing * (i, j, k)`` with
``origin = volume_min + spacing / 2`` is where it is tested against the silhouettes, and
fractional indices (marching cubes vertices) map to world points by the same affine formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from mvtrack.checks import InputError, MvtrackError, check_array
from mvtrack.recon.camera import Camera

__all__ = ["VoxelGrid", "volume_from_cameras", "check_memory"]


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """A regular grid of cubic voxels.

    Attributes
    ----------
    origin : (3,) float64
        World position (metres) of the centre of voxel ``(0, 0, 0)``.
    spacing : float
        Voxel edge length in metres.
    shape : (int, int, int)
        Voxels along world x, y, z.
    """

    origin: np.ndarray
    spacing: float
    shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        origin = check_array(self.origin, "origin", shape=(3,), copy=True)
        origin.setflags(write=False)
        object.__setattr__(self, "origin", origin)
        if not (math.isfinite(self.spacing) and self.spacing > 0):
            raise ValueError(f"spacing: expected a finite number > 0, got {self.spacing!r}")
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise ValueError(f"shape: expected three positive integers, got {self.shape!r}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "spacing", float(self.spacing))

    @classmethod
    def from_volume(cls, volume_min, volume_max, resolution: int) -> VoxelGrid:
        """Cubic voxels covering the box, ``resolution`` of them along its longest side.

        Parameters
        ----------
        volume_min, volume_max : (3,) float64
            Corners of the axis-aligned volume of interest (metres, world).
        resolution : int
        """
        lo = check_array(volume_min, "volume_min", shape=(3,))
        hi = check_array(volume_max, "volume_max", shape=(3,))
        extent = hi - lo
        if np.any(extent <= 0):
            raise ValueError(
                "volume: max must exceed min on every axis, "
                f"got min={lo.tolist()} max={hi.tolist()}"
            )
        spacing = float(extent.max()) / resolution
        shape = tuple(int(s) for s in np.maximum(np.ceil(extent / spacing - 1e-9), 1))
        return cls(lo + spacing / 2, spacing, shape)

    @property
    def n_voxels(self) -> int:
        return int(np.prod(self.shape))

    @property
    def volume_min(self) -> np.ndarray:
        """(3,) float64 lower corner of the covered box (metres)."""
        return self.origin - self.spacing / 2

    @property
    def volume_max(self) -> np.ndarray:
        """(3,) float64 upper corner of the covered box (metres)."""
        return self.origin + self.spacing * (np.asarray(self.shape) - 0.5)

    def world_from_voxel(self, ijk: np.ndarray) -> np.ndarray:
        """(N, 3) float64 world points (metres) of (N, 3) voxel indices, integer or fractional."""
        ijk = check_array(ijk, "ijk", shape=(None, 3))
        return self.origin + self.spacing * ijk

    def axis_centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World x, y, z coordinates of the voxel centres along each axis, (n_a,) float64."""
        return tuple(
            self.origin[a] + self.spacing * np.arange(self.shape[a], dtype=np.float64)
            for a in range(3)
        )

    def to_dict(self) -> dict:
        return {"origin": self.origin.tolist(), "spacing": self.spacing, "shape": list(self.shape)}


def volume_from_cameras(
    cameras: list[Camera], *, floor_z: float | None = 0.0, samples: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the region every camera sees (above the floor).

    Samples a box around the rig (the camera centres' bounding box, extended by its size) on a
    ``samples``-per-axis lattice, keeps the lattice points in front of and inside the image of
    every camera and above ``floor_z``, and returns their bounding box grown by one lattice step.

    Returns
    -------
    volume_min, volume_max : (3,) float64
        Metres, world.

    Raises
    ------
    InputError
        No point is seen by every camera (cameras do not share a view).
    """
    centres = np.array([c.center for c in cameras])
    lo, hi = centres.min(axis=0), centres.max(axis=0)
    size = max(float((hi - lo).max()), 1e-3)
    lo, hi = lo - size, hi + size
    if floor_z is not None:
        lo[2] = floor_z
    axes = [np.linspace(lo[a], hi[a], samples) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    keep = np.ones(len(pts), dtype=bool)
    for cam in cameras:
        uv, z = cam.project_with_depth(pts)
        keep &= (z > 0) & cam.in_image(np.nan_to_num(uv, nan=-1.0, posinf=-1.0, neginf=-1.0))
    if not keep.any():
        raise InputError(
            "volume of interest: no point is seen by all cameras "
            f"({[c.name for c in cameras]}); give 'volume' in scene.json"
        )
    step = (hi - lo) / (samples - 1)
    seen = pts[keep]
    vmin = np.maximum(seen.min(axis=0) - step, lo)
    vmax = seen.max(axis=0) + step
    return vmin, vmax


def check_memory(what: str, n_bytes: float, budget_gb: float) -> None:
    """Raise ``MvtrackError`` naming ``what`` when ``n_bytes`` exceeds ``budget_gb`` GiB."""
    if n_bytes > budget_gb * 2**30:
        raise MvtrackError(
            f"{what} needs about {n_bytes / 2**30:.2f} GiB, over the budget of "
            f"{budget_gb:.2f} GiB (CarvingConfig.max_memory_gb); lower the resolution "
            "or raise the budget"
        )


def check_volume_seen(cameras: list[Camera], lo: np.ndarray, hi: np.ndarray, *, min_views: int = 2,
                      where: str = "volume of interest") -> None:
    """Refuse a volume of interest that fewer than ``min_views`` cameras see anywhere.

    A 9x9x9 lattice over the box is projected into every camera; a point counts as seen by a
    camera when it is in front of it and inside its image.

    Raises
    ------
    InputError
        Naming the box and how many cameras see its best point.
    """
    lo = check_array(lo, "lo", shape=(3,))
    hi = check_array(hi, "hi", shape=(3,))
    axes = [np.linspace(lo[i], hi[i], 9) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    seen = np.zeros(len(pts), dtype=np.int64)
    for cam in cameras:
        uv, z = cam.project_with_depth(pts)
        with np.errstate(invalid="ignore"):
            seen += (z > 0) & np.all(np.isfinite(uv), axis=1) & cam.in_image(np.nan_to_num(uv, nan=-1.0))
    best = int(seen.max(initial=0))
    if best < min(min_views, len(cameras)):
        raise InputError(f"{where} [{lo.round(3).tolist()}, {hi.round(3).tolist()}] m is seen by at most {best} "
                         f"camera(s), {min_views} needed: check scene.json 'volume' against calibration.json")
