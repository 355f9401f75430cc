"""Closed template surfaces for the non-human objects: spheres, superellipsoids, a skirt shell.

All returned meshes are watertight with faces counter-clockwise seen from outside.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

__all__ = ["icosphere", "superellipsoid", "skirt_shell"]


@functools.lru_cache(maxsize=8)
def _unit_icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(s.vertices, dtype=np.float64)
    f = np.asarray(s.faces, dtype=np.int64)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def icosphere(radius: float, *, subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centred at the origin: ``vertices (V, 3) float64`` metres, ``faces (F, 3) int64``."""
    v, f = _unit_icosphere(subdivisions)
    return v * radius, f.copy()


def superellipsoid(radii: tuple[float, float, float], *, exponent: float = 0.35,
                   subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A rounded box: icosphere directions pushed out towards the box of half-sizes ``radii``.

    ``exponent`` < 1 squares the shape off (1 gives the ellipsoid). Same topology as the sphere,
    so it stays watertight; the map is radial, so the winding stays outward.
    """
    v, f = _unit_icosphere(subdivisions)
    # scale each direction so that (|x|^p + |y|^p + |z|^p) = 1 with p = 2 / exponent
    p = 2.0 / exponent
    norm = np.sum(np.abs(v) ** p, axis=1) ** (1.0 / p)
    return (v / norm[:, None]) * np.asarray(radii), f.copy()


def skirt_shell(*, n_around: int = 72, n_down: int = 14, thickness: float = 0.012
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed thin-shell tube in parameter space, to be placed by the skirt animation.

    Returns
    -------
    params : (V, 3) float64
        Per vertex ``(theta in radians, s in [0, 1] from waist to hem, side)``, ``side`` -1 for
        the inner wall and +1 for the outer wall.
    faces : (F, 3) int64
        Outward-wound once ``skirt`` places the outer wall at radius + thickness/2 and the inner
        wall at radius - thickness/2 (the rims join the two walls, so the shell is closed).
    thickness : float
        Wall thickness in metres (echoed for the placement).
    """
    theta = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    s = np.linspace(0.0, 1.0, n_down)
    T, S = np.meshgrid(theta, s, indexing="ij")  # (n_around, n_down)
    outer = np.stack([T.ravel(), S.ravel(), np.ones(T.size)], axis=1)
    inner = np.stack([T.ravel(), S.ravel(), -np.ones(T.size)], axis=1)
    params = np.concatenate([outer, inner])
    n_wall = T.size

    def idx(i, j, wall):
        return wall * n_wall + (i % n_around) * n_down + j

    faces = []
    for i in range(n_around):
        for j in range(n_down - 1):
            a, b = idx(i, j, 0), idx(i, j + 1, 0)
            c, d = idx(i + 1, j, 0), idx(i + 1, j + 1, 0)
            # outer wall seen from outside: theta grows counter-clockwise about +z, s grows
            # downward, so (a, b, d) is counter-clockwise seen from outside
            faces += [(a, b, d), (a, d, c)]
            a2, b2, c2, d2 = a + n_wall, b + n_wall, c + n_wall, d + n_wall
            faces += [(a2, d2, b2), (a2, c2, d2)]
        for j, flip in ((0, False), (n_down - 1, True)):
            # rims: join outer and inner walls
            o0, o1 = idx(i, j, 0), idx(i + 1, j, 0)
            i0, i1 = idx(i, j, 1), idx(i + 1, j, 1)
            quad = [(o0, o1, i1), (o0, i1, i0)]
            if flip:
                quad = [(x, z, y) for x, y, z in quad]
            faces += quad
    return params, np.asarray(faces, dtype=np.int64), thickness
