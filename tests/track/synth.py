"""Observations for the tracker tests and bench: ground-truth meshes sampled to noisy points
with normals, and point-level degradations (outliers, a floor slab, a vanished limb)."""

from __future__ import annotations

import numpy as np
import trimesh


def sample_points(vertices: np.ndarray, faces: np.ndarray, n: int, *, noise: float,
                  seed: int, keep_vertices: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform surface samples (M, 3) with Gaussian noise ``noise`` metres per axis,
    and their face normals (M, 3). With ``keep_vertices`` (V,) bool, samples on faces with any
    vertex outside it are dropped (a vanished limb)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    nrm = np.asarray(mesh.face_normals[face])
    if keep_vertices is not None:
        ok = np.all(keep_vertices[faces[face]], axis=1)
        pts, nrm = pts[ok], nrm[ok]
    rng = np.random.default_rng(seed + 7919)
    return np.asarray(pts) + rng.normal(0.0, noise, pts.shape), np.asarray(nrm)


def add_outliers(points: np.ndarray, normals: np.ndarray, fraction: float, *, seed: int,
                 floor_z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Append ``fraction * M`` outliers: half uniform in the points' box grown by 0.3 m (random
    normals), half a floor slab (like carved cast shadows) of 2 cm thickness around the
    subject's footprint grown by 0.4 m, normals up."""
    rng = np.random.default_rng(seed)
    n = int(round(fraction * len(points)))
    lo, hi = points.min(axis=0) - 0.3, points.max(axis=0) + 0.3
    n_u = n // 2
    u = rng.uniform(lo, hi, size=(n_u, 3))
    un = rng.normal(size=(n_u, 3))
    flo, fhi = points.min(axis=0)[:2] - 0.4, points.max(axis=0)[:2] + 0.4
    f = np.column_stack([rng.uniform(flo, fhi, size=(n - n_u, 2)),
                         floor_z + rng.uniform(0.0, 0.02, size=n - n_u)])
    fn = np.tile([0.0, 0.0, 1.0], (n - n_u, 1))
    return (np.concatenate([points, u, f]),
            np.concatenate([normals, un / np.linalg.norm(un, axis=1, keepdims=True), fn]))
