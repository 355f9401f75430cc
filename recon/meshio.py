"""Mesh and oriented-point-cloud files (PLY/OBJ), read and written without reordering vertices.

trimesh is always called with ``process=False``: its default merges and reorders vertices,
which would break the fixed topology of a tracked sequence.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from mvtrack.checks import InputError, check_array
from mvtrack.recon.fileio import atomic_path

__all__ = ["read_mesh", "write_mesh", "read_points", "write_points"]


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, *,
               normals: np.ndarray | None = None) -> None:
    """Write a triangle mesh atomically (format from the suffix: .ply binary, .obj, .glb ...).

    Parameters
    ----------
    vertices : (V, 3) float64
        Positions in metres (world frame).
    faces : (F, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64, optional
        Unit vertex normals, stored as given.
    """
    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    mesh = trimesh.Trimesh(v, f, process=False, validate=False)
    if normals is not None:
        mesh.vertex_normals = check_array(normals, "normals", shape=(v.shape[0], 3))
    path = Path(path)
    with atomic_path(path) as tmp:
        kind = path.suffix.lstrip(".").lower()
        extra = {"vertex_normal": normals is not None} if kind == "ply" else {}
        data = mesh.export(file_type=kind, **extra)
        mode = "wb" if isinstance(data, bytes) else "w"
        with open(tmp, mode) as fh:
            fh.write(data)


def _load(path: Path) -> trimesh.Trimesh | trimesh.PointCloud:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        obj = trimesh.load(str(path), process=False, force=None)
    except Exception as exc:  # trimesh raises many kinds on malformed files
        raise InputError(f"{path}: cannot parse ({type(exc).__name__}: {exc})") from None
    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.geometry.values())
        if len(geoms) != 1:
            raise InputError(f"{path}: expected one mesh, found {len(geoms)} geometries")
        obj = geoms[0]
    return obj


def read_mesh(path: str | Path, *, with_normals: bool = False):
    """Read a triangle mesh, vertex order preserved.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    normals : (V, 3) float64
        Only with ``with_normals``: stored normals if the file has them, else computed.

    Raises
    ------
    InputError
        Missing or unparsable file, no faces, non-finite vertices, face indices out of range.
    """
    path = Path(path)
    mesh = _load(path)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: contains no triangles")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.all(np.isfinite(v)):
        raise InputError(f"{path}: vertices contain NaN or inf")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(f"{path}: face indices out of range [0, {len(v)})")
    if not with_normals:
        return v, f
    return v, f, np.asarray(mesh.vertex_normals, dtype=np.float64)


def write_points(path: str | Path, points: np.ndarray, normals: np.ndarray) -> None:
    """Write an oriented point cloud as binary PLY (x y z nx ny nz, float64), atomically.

    Parameters
    ----------
    points : (M, 3) float64
        Positions in metres (world frame).
    normals : (M, 3) float64
        Unit outward normals.
    """
    p = check_array(points, "points", shape=(None, 3))
    n = check_array(normals, "normals", shape=(p.shape[0], 3))
    rec = np.empty(p.shape[0], dtype=[(k, "<f8") for k in ("x", "y", "z", "nx", "ny", "nz")])
    for i, k in enumerate(("x", "y", "z")):
        rec[k] = p[:, i]
        rec["n" + k] = n[:, i]
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {p.shape[0]}\n"
              + "".join(f"property double {k}\n" for k in rec.dtype.names)
              + "end_header\n").encode("ascii")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(rec.tobytes())


_OUR_POINT_PROPS = [f"property double {k}" for k in ("x", "y", "z", "nx", "ny", "nz")]


def _read_our_points(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """Fast path for the layout ``write_points`` produces; None for any other PLY."""
    with open(path, "rb") as fh:
        head = fh.read(512)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        return None
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    if len(lines) != 9 or lines[1] != "format binary_little_endian 1.0" or lines[3:9] != _OUR_POINT_PROPS:
        return None
    try:
        n = int(lines[2].removeprefix("element vertex "))
    except ValueError:
        return None
    body = path.read_bytes()[end + len(b"end_header\n"):]
    if n < 0 or len(body) != n * 48:
        raise InputError(f"{path}: {len(body)} bytes of point data, header says {n} points ({n * 48} bytes)")
    data = np.frombuffer(body, "<f8").reshape(n, 6).astype(np.float64)
    return data[:, :3].copy(), data[:, 3:].copy()


def read_points(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read an oriented point cloud PLY: ``points (M, 3)``, ``normals (M, 3)`` float64.

    ``M`` may be 0 (a frame whose visual hull was empty).

    Raises
    ------
    InputError
        Missing or truncated file, no normals, non-finite values.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    ours = _read_our_points(path)
    if ours is not None:
        pts, nrm = ours
    else:
        obj = _load(path)
        pts = np.asarray(obj.vertices, dtype=np.float64)
        attrs = getattr(obj, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
        if attrs is not None and all(k in attrs.dtype.names for k in ("nx", "ny", "nz")):
            nrm = np.stack([attrs["nx"], attrs["ny"], attrs["nz"]], axis=1).astype(np.float64)
        elif isinstance(obj, trimesh.Trimesh) and "vertex_normals" in obj._cache:
            nrm = np.asarray(obj.vertex_normals, dtype=np.float64)
        else:
            raise InputError(f"{path}: point cloud has no normals (nx, ny, nz)")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(nrm))):
        raise InputError(f"{path}: points or normals contain NaN or inf")
    return pts, nrm
