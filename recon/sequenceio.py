"""Animated mesh sequence files that other tools open: PC2 point cache, animated glTF, USD, PLY.

All take a fixed-topology sequence as arrays and write atomically; the readers exist for tests
and round trips. ``mvtrack export`` and the track stage call them.

- ``sequence.pc2`` + ``reference.obj``: Blender's Mesh Cache modifier (format PC2), Maya and
  Houdini read it. Little-endian: ``char[12] "POINTCACHE2\\0"``, ``int32 version = 1``,
  ``int32 n_points``, ``float32 start_frame``, ``float32 sample_rate``, ``int32 n_samples``,
  then ``n_samples * n_points * 3`` float32 positions, frame after frame.
- ``sequence.glb``: binary glTF 2.0, one mesh whose frame-0 vertices are the base and every later
  frame a morph target (position displacements); a STEP animation of the morph weights plays the
  frames at the sequence's fps. World z-up is rotated to glTF's y-up by the root node. With
  colours, a ``COLOR_0`` vertex attribute (linear RGB, as glTF specifies).
- ``sequence.usdc`` (``write_usd``, needs ``usd-core``): one ``UsdGeomMesh`` with the fixed faces
  and time-sampled points (time code = frame number, ``timeCodesPerSecond`` = fps), the cameras
  as ``UsdGeomCamera`` (OpenCV axes converted to USD's: looking down -z, +y up), metres
  (``metersPerUnit = 1``) and ``upAxis = "Z"`` in the stage metadata; colours as
  ``primvars:displayColor`` (static) and ``primvars:mvtrack:frameColor`` (time-sampled), linear.
- ``write_colour_ply``: one mesh with uint8 sRGB vertex colours (``red green blue alpha``).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
from mvtrack.checks import InputError, check_array, check_positive
from mvtrack.recon.fileio import atomic_path

__all__ = ["write_pc2", "read_pc2", "write_glb", "read_glb_frames", "read_glb_colours", "write_usd",
           "usd_camera_attributes", "write_colour_ply", "USD_SENSOR_WIDTH"]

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


def write_glb(path: str | Path, vertices: np.ndarray, faces: np.ndarray, *, fps: float = 25.0,
              colours: np.ndarray | None = None) -> None:
    """Write an animated binary glTF (morph target per frame), atomically.

    Parameters
    ----------
    vertices : (T, V, 3) float
        Positions per frame, metres, world frame z up.
    faces : (F, 3) int
        The fixed faces, counter-clockwise from outside.
    fps : float
        Playback rate of the animation.
    colours : (V, 3) float, optional
        Linear RGB in [0, 1] per vertex (``COLOR_0``), the same in every frame.
    """
    v = check_array(vertices, "vertices", shape=(None, None, 3)).astype("<f4")
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    T, V, _ = v.shape
    if colours is not None:
        colours = np.clip(check_array(colours, "colours", shape=(V, 3)), 0.0, 1.0).astype("<f4")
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
    if colours is not None:
        primitive["attributes"]["COLOR_0"] = add(colours, target=34962, comp=5126, typ="VEC3")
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


def _read_glb(path: str | Path):
    """The JSON document of a ``write_glb`` file and an accessor decoder."""
    data = Path(path).read_bytes()
    if len(data) < 28:
        raise InputError(f"{path}: not a glTF 2.0 binary")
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

    return doc, get


def read_glb_frames(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Decode a ``write_glb`` file: per-frame positions ``(T, V, 3)`` float32 and faces ``(F, 3)``.

    A minimal reader for our own files (tests and round trips), following the glTF spec.
    """
    doc, get = _read_glb(path)
    prim = doc["meshes"][0]["primitives"][0]
    base = get(prim["attributes"]["POSITION"])
    frames = [base] + [base + get(t["POSITION"]) for t in prim.get("targets", [])]
    return np.stack(frames), get(prim["indices"]).reshape(-1, 3).astype(np.int64)


def read_glb_colours(path: str | Path) -> np.ndarray | None:
    """``(V, 3)`` float32 linear ``COLOR_0`` of a ``write_glb`` file, or None without colours."""
    doc, get = _read_glb(path)
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    return get(attrs["COLOR_0"]) if "COLOR_0" in attrs else None


def write_colour_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, colours: np.ndarray) -> None:
    """Write one mesh with per-vertex colours as binary PLY, atomically, vertex order kept.

    Parameters
    ----------
    vertices : (V, 3) float
        Metres, world frame (stored float32).
    faces : (F, 3) int64
    colours : (V, 3) uint8
        sRGB, stored as ``red green blue`` (+ ``alpha`` = 255) uchar properties.
    """
    import trimesh

    v = check_array(vertices, "vertices", shape=(None, 3))
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    c = check_array(colours, "colours", shape=(v.shape[0], 3), dtype=None)
    if c.dtype != np.uint8:
        raise ValueError(f"colours: expected uint8 sRGB, got {c.dtype}")
    mesh = trimesh.Trimesh(v, f, process=False, validate=False,
                           vertex_colors=np.concatenate([c, np.full((len(c), 1), 255, np.uint8)], axis=1))
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(mesh.export(file_type="ply"))


# ------------------------------------------------------------------------------------------ USD
USD_SENSOR_WIDTH = 0.36  # a 36 mm filmback, in USD's tenths of a scene unit (metres here)
_USD_FROM_OPENCV = np.diag([1.0, -1.0, -1.0])  # x right; y down -> up; z forward -> back


def usd_camera_attributes(camera) -> dict:
    """The ``UsdGeomCamera`` attributes and pose of a ``recon.camera.Camera``.

    USD's camera has square-pixel pinhole intrinsics: the filmback is ``USD_SENSOR_WIDTH`` wide,
    ``focalLength = fx * width_px_pitch``, the vertical aperture carries ``fy`` (non-square
    pixels), and the aperture offsets the principal point relative to the image centre
    (``(W - 1) / 2``, since our integer pixel coordinates are pixel centres). USD looks down -z
    with +y up, OpenCV down +z with +y down: ``world_from_usd = world_from_opencv @ diag(1, -1, -1)``.
    Distortion has no USD attribute: ``mvtrack:distortion`` keeps the OpenCV coefficients.

    Returns
    -------
    dict
        ``focalLength, horizontalAperture, verticalAperture, horizontalApertureOffset,
        verticalApertureOffset`` (floats) and ``world_from_camera`` (4, 4) float64 (column vectors).
    """
    K = camera.K
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    pitch = USD_SENSOR_WIDTH / camera.width  # filmback units per pixel, horizontally
    focal = fx * pitch
    v_pitch = focal / fy  # vertical filmback units per pixel
    m = np.eye(4)
    m[:3, :3] = camera.R.T @ _USD_FROM_OPENCV
    m[:3, 3] = camera.center
    return {
        "focalLength": float(focal),
        "horizontalAperture": float(USD_SENSOR_WIDTH),
        "verticalAperture": float(camera.height * v_pitch),
        # the window centre sits at -offset of the optical axis: u right, v down -> film y up
        "horizontalApertureOffset": float(-(cx - (camera.width - 1) / 2) * pitch),
        "verticalApertureOffset": float((cy - (camera.height - 1) / 2) * v_pitch),
        "world_from_camera": m,
    }


def _usd_name(name: str) -> str:
    from pxr import Tf

    return Tf.MakeValidIdentifier(name)


def write_usd(path: str | Path, vertices: np.ndarray, faces: np.ndarray, *, frames: np.ndarray, fps: float,
              cameras: list | None = None, albedo: np.ndarray | None = None,
              colours: np.ndarray | None = None) -> None:
    """Write the tracked sequence as a USD stage, atomically (``.usdc`` binary or ``.usda`` text).

    Parameters
    ----------
    vertices : (T, V, 3) float
        Positions per frame, metres, world frame z up (stored float32, as USD points are).
    faces : (F, 3) int64
        The fixed faces, counter-clockwise from outside (USD's rightHanded orientation).
    frames : (T,) int
        Frame numbers: the time codes of the samples.
    fps : float
        ``timeCodesPerSecond`` and ``framesPerSecond`` of the stage.
    cameras : list of Camera, optional
        Written as ``/World/cameras/<name>`` (see ``usd_camera_attributes``).
    albedo : (V, 3) float, optional
        Static linear RGB in [0, 1]: ``primvars:displayColor`` (vertex interpolation).
    colours : (T, V, 3) float, optional
        Per-frame linear RGB: ``primvars:mvtrack:frameColor``, time-sampled.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    v = check_array(vertices, "vertices", shape=(None, None, 3)).astype(np.float32)
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    fr = check_array(frames, "frames", shape=(v.shape[0],), dtype=np.int64)
    check_positive(fps, "fps")
    T, V, _ = v.shape
    if T == 0:
        raise ValueError("vertices: no frames")
    if f.size and (f.min() < 0 or f.max() >= V):
        raise ValueError(f"faces: indices must lie in [0, {V})")
    path = Path(path)
    if path.suffix not in (".usd", ".usdc", ".usda"):
        raise ValueError(f"path: expected a .usd, .usdc or .usda file, got {path.name!r}")
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))  # the temp name keeps the suffix: USD picks the same format
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(float(fps))
        stage.SetFramesPerSecond(float(fps))
        stage.SetStartTimeCode(float(fr[0]))
        stage.SetEndTimeCode(float(fr[-1]))
        world = UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        mesh = UsdGeom.Mesh.Define(stage, "/World/tracked")
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).ravel()))
        points, extent = mesh.CreatePointsAttr(), mesh.CreateExtentAttr()
        for t in range(T):
            code = Usd.TimeCode(float(fr[t]))
            points.Set(Vt.Vec3fArray.FromNumpy(v[t]), code)
            extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([v[t].min(axis=0), v[t].max(axis=0)])), code)
        if albedo is not None:
            a = np.clip(check_array(albedo, "albedo", shape=(V, 3)), 0, 1).astype(np.float32)
            mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(a))
        if colours is not None:
            c = np.clip(check_array(colours, "colours", shape=(T, V, 3)), 0, 1).astype(np.float32)
            pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("mvtrack:frameColor", Sdf.ValueTypeNames.Color3fArray,
                                                         UsdGeom.Tokens.vertex)
            for t in range(T):
                pv.Set(Vt.Vec3fArray.FromNumpy(c[t]), Usd.TimeCode(float(fr[t])))
        if cameras:
            UsdGeom.Scope.Define(stage, "/World/cameras")
            for cam in cameras:
                a = usd_camera_attributes(cam)
                ucam = UsdGeom.Camera.Define(stage, f"/World/cameras/{_usd_name(cam.name)}")
                ucam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
                for key in ("focalLength", "horizontalAperture", "verticalAperture", "horizontalApertureOffset",
                            "verticalApertureOffset"):
                    ucam.GetPrim().GetAttribute(key).Set(a[key])
                ucam.CreateClippingRangeAttr(Gf.Vec2f(0.01, 1000.0))
                # Gf matrices act on row vectors: store the transpose of our column-vector matrix
                ucam.AddTransformOp().Set(Gf.Matrix4d(a["world_from_camera"].T.tolist()))
                prim = ucam.GetPrim()
                prim.CreateAttribute("mvtrack:distortion", Sdf.ValueTypeNames.DoubleArray).Set(
                    Vt.DoubleArray([float(x) for x in cam.dist]))
                prim.CreateAttribute("mvtrack:imageSize", Sdf.ValueTypeNames.Int2).Set(
                    Gf.Vec2i(cam.width, cam.height))
                prim.CreateAttribute("mvtrack:name", Sdf.ValueTypeNames.String).Set(cam.name)
        stage.GetRootLayer().Save()
        del stage
