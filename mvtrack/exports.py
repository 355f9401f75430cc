"""Exports of a tracked sequence that other tools open: PC2 point cache and animated glTF.

- ``sequence.pc2`` + ``reference.obj``: Blender's Mesh Cache modifier (format PC2), Maya and
  Houdini read it. Little-endian: ``char[12] "POINTCACHE2\\0"``, ``int32 version = 1``,
  ``int32 n_points``, ``float32 start_frame``, ``float32 sample_rate``, ``int32 n_samples``,
  then ``n_samples * n_points * 3`` float32 positions, frame after frame.
- ``sequence.glb``: binary glTF 2.0, one mesh whose frame-0 vertices are the base and every later
  frame a morph target (position displacements); a STEP animation of the morph weights plays the
  frames at the sequence's fps. World z-up is rotated to glTF's y-up by the root node.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from mvtrack.checks import InputError, check_array
from mvtrack.recon.fileio import atomic_path

__all__ = ["write_pc2", "read_pc2", "write_glb", "read_glb_frames"]

_PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = struct.Struct("<12siiffi")


def write_pc2(path: str | Path, vertices: np.ndarray, *, start_frame: float = 0.0,
              sample_rate: float = 1.0) -> None:
    """Write a PC2 point cache, atomically.

    Parameters
    ----------
    vertices : (T, V, 3) float
        Vertex positions per frame, metres, world frame (z up, as Blender).
    start_frame, sample_rate : float
        PC2 header fields (frames; 1.0 = one sample per frame).
    """
    v = check_array(vertices, "vertices", shape=(None, None, 3)).astype("<f4")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(_PC2_HEADER.pack(_PC2_MAGIC, 1, v.shape[1], start_frame, sample_rate, v.shape[0]))
            fh.write(v.tobytes())


def read_pc2(path: str | Path) -> np.ndarray:
    """(T, V, 3) float32 positions of a PC2 file; errors name the file."""
    data = Path(path).read_bytes()
    if len(data) < _PC2_HEADER.size:
        raise InputError(f"{path}: too short for a PC2 header")
    magic, version, n_points, _, _, n_samples = _PC2_HEADER.unpack_from(data)
    if magic != _PC2_MAGIC or version != 1:
        raise InputError(f"{path}: not a PC2 version 1 file")
    expected = _PC2_HEADER.size + n_samples * n_points * 12
    if len(data) != expected or n_points < 0 or n_samples < 0:
        raise InputError(f"{path}: size {len(data)} bytes, header says {expected}")
    return np.frombuffer(data, "<f4", offset=_PC2_HEADER.size).reshape(n_samples, n_points, 3)


def _pad4(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * (-len(b) % 4)


def write_glb(path: str | Path, vertices: np.ndarray, faces: np.ndarray, *, fps: float = 25.0) -> None:
    """Write an animated binary glTF (morph target per frame), atomically.

    Parameters
    ----------
    vertices : (T, V, 3) float
        Positions per frame, metres, world frame z up.
    faces : (F, 3) int
        The fixed faces, counter-clockwise from outside.
    fps : float
        Playback rate of the animation.
    """
    v = check_array(vertices, "vertices", shape=(None, None, 3)).astype("<f4")
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    T, V, _ = v.shape
    if f.size and (f.min() < 0 or f.max() >= V):
        raise ValueError(f"faces: indices must lie in [0, {V})")
    chunks: list[bytes] = []
    views, accessors = [], []

    def add(arr: np.ndarray, *, target: int | None, comp: int, typ: str, minmax: bool = False) -> int:
        offset = sum(len(c) for c in chunks)
        raw = _pad4(arr.tobytes())
        chunks.append(raw)
        view = {"buffer": 0, "byteOffset": offset, "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        views.append(view)
        acc = {"bufferView": len(views) - 1, "componentType": comp, "count": int(arr.shape[0]), "type": typ}
        if minmax:
            acc["min"] = arr.min(axis=0).tolist() if arr.ndim > 1 else [float(arr.min())]
            acc["max"] = arr.max(axis=0).tolist() if arr.ndim > 1 else [float(arr.max())]
        accessors.append(acc)
        return len(accessors) - 1

    base = v[0]
    idx = add(f.astype("<u4").ravel(), target=34963, comp=5125, typ="SCALAR")
    pos = add(base, target=34962, comp=5126, typ="VEC3", minmax=True)
    targets = [{"POSITION": add((v[t] - base).astype("<f4"), target=34962, comp=5126, typ="VEC3", minmax=True)}
               for t in range(1, T)]
    primitive = {"attributes": {"POSITION": pos}, "indices": idx, "mode": 4}
    mesh: dict = {"primitives": [primitive], "name": "tracked"}
    doc: dict = {
        "asset": {"version": "2.0", "generator": "mvtrack"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        # z-up world -> glTF y-up: rotate -90 degrees about x
        "nodes": [{"name": "world_z_up", "rotation": [-0.7071067811865476, 0.0, 0.0, 0.7071067811865476],
                   "children": [1]}, {"name": "tracked", "mesh": 0}],
        "meshes": [mesh],
    }
    if T > 1:
        primitive["targets"] = targets
        mesh["weights"] = [0.0] * (T - 1)
        times = (np.arange(T, dtype="<f4") / np.float32(fps))
        weights = np.zeros((T, T - 1), dtype="<f4")
        weights[np.arange(1, T), np.arange(T - 1)] = 1.0
        t_acc = add(times, target=None, comp=5126, typ="SCALAR", minmax=True)
        w_acc = add(weights.ravel(), target=None, comp=5126, typ="SCALAR")
        doc["animations"] = [{"name": "sequence",
                              "samplers": [{"input": t_acc, "output": w_acc, "interpolation": "STEP"}],
                              "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}]
    binary = b"".join(chunks)
    doc["buffers"] = [{"byteLength": len(binary)}]
    doc["bufferViews"] = views
    doc["accessors"] = accessors
    js = _pad4(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    total = 12 + 8 + len(js) + 8 + len(binary)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(struct.pack("<4sII", b"glTF", 2, total))
            fh.write(struct.pack("<I4s", len(js), b"JSON") + js)
            fh.write(struct.pack("<I4s", len(binary), b"BIN\0") + binary)


def read_glb_frames(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Decode a ``write_glb`` file: per-frame positions ``(T, V, 3)`` float32 and faces ``(F, 3)``.

    A minimal reader for our own files (tests and round trips), following the glTF spec.
    """
    data = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data)
    if magic != b"glTF" or version != 2 or total != len(data):
        raise InputError(f"{path}: not a glTF 2.0 binary")
    jlen, _ = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20:20 + jlen])
    blen, _ = struct.unpack_from("<I4s", data, 20 + jlen)
    binary = data[28 + jlen:28 + jlen + blen]

    def get(i: int) -> np.ndarray:
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dt = {5126: "<f4", 5125: "<u4"}[acc["componentType"]]
        width = {"SCALAR": 1, "VEC3": 3}[acc["type"]]
        arr = np.frombuffer(binary, dt, count=acc["count"] * width, offset=view["byteOffset"])
        return arr.reshape(acc["count"], width) if width > 1 else arr

    prim = doc["meshes"][0]["primitives"][0]
    base = get(prim["attributes"]["POSITION"])
    frames = [base] + [base + get(t["POSITION"]) for t in prim.get("targets", [])]
    return np.stack(frames), get(prim["indices"]).reshape(-1, 3).astype(np.int64)
