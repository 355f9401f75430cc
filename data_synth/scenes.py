"""Ground-truth scenes: animated meshes of fixed topology, as pure functions of (frames, seed).

``make_scene(name, n_frames=60, seed=0, fps=25.0)`` returns a :class:`SceneTruth`. World frame:
metres, +z up, floor at z = 0; every object rests on or above the floor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from mvtrack.checks import check_array, check_positive
from mvtrack.data_synth import motions, shapes
from mvtrack.data_synth.body import body_mesh, skin
from mvtrack.data_synth.skeleton import JOINT_INDEX, REST_JOINTS, forward_kinematics, interpolate_poses, rotation_xyz

__all__ = ["SceneTruth", "make_scene", "SCENES", "scene_from_sequence"]

_VOLUME_MARGIN = 0.10  # metres around the union of every frame's bounding box


@dataclass(frozen=True, eq=False)
class SceneTruth:
    """The ground truth of a synthetic scene.

    Attributes
    ----------
    name : str
    vertices : (T, V, 3) float64
        Vertex positions per frame, metres, world frame (z up, floor z = 0).
    faces : (F, 3) int64
        Fixed over frames, counter-clockwise seen from outside.
    object_id : (V,) int64
        Object label of each vertex (0, 1, ...); each object is one connected component.
    fps : float
        Frames per second.
    height : float
        Vertical extent of frame 0 in metres (the subject's height, for relative errors).
    volume : ((3,), (3,)) float64
        ``(min, max)`` corners of an axis-aligned box containing every frame, with a margin.
    seed : int
    bodies : tuple of int
        Object ids that are human bodies (rendered with skin and clothes).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    object_id: np.ndarray
    fps: float
    height: float
    volume: tuple[np.ndarray, np.ndarray]
    seed: int = 0
    bodies: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        v = check_array(self.vertices, "vertices", shape=(None, None, 3))
        f = check_array(self.faces, "faces", shape=(None, 3), dtype=np.int64)
        o = check_array(self.object_id, "object_id", shape=(v.shape[1],), dtype=np.int64)
        if f.size and (f.min() < 0 or f.max() >= v.shape[1]):
            raise ValueError(f"faces: indices must lie in [0, {v.shape[1]})")
        lo = check_array(self.volume[0], "volume min", shape=(3,), copy=True)
        hi = check_array(self.volume[1], "volume max", shape=(3,), copy=True)
        for a in (v, f, o, lo, hi):
            a.setflags(write=False)
        object.__setattr__(self, "volume", (lo, hi))
        object.__setattr__(self, "bodies", tuple(int(b) for b in self.bodies))
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "object_id", o)

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_objects(self) -> int:
        return int(self.object_id.max()) + 1


def _finish(name: str, vertices: np.ndarray, faces: np.ndarray, object_id: np.ndarray,
            fps: float, seed: int, bodies: tuple[int, ...] = ()) -> SceneTruth:
    lo = vertices.reshape(-1, 3).min(axis=0) - _VOLUME_MARGIN
    hi = vertices.reshape(-1, 3).max(axis=0) + _VOLUME_MARGIN
    height = float(np.ptp(vertices[0, :, 2]))
    return SceneTruth(name, vertices, faces, object_id, float(fps), height, (lo, hi), int(seed), bodies)


def _times(n_frames: int, fps: float) -> np.ndarray:
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames: expected an integer >= 1, got {n_frames!r}")
    check_positive(fps, "fps")
    return np.arange(n_frames) / fps


def _animate_body(keys, times: np.ndarray):
    """Posed body vertices (T, V, 3) on the floor, joint transforms (rot, trans), and the
    per-frame vertical lift (T,) that put the lowest point on the floor."""
    rot, trans = forward_kinematics(interpolate_poses(keys, times))
    verts = skin(body_mesh(), rot, trans)
    lift = -verts[:, :, 2].min(axis=1)
    verts[:, :, 2] += lift[:, None]
    trans[:, :, 2] += lift[:, None]
    return verts, rot, trans, lift


def _joint_positions(rot: np.ndarray, trans: np.ndarray, name: str) -> np.ndarray:
    """(T, 3) posed position of joint ``name``."""
    j = JOINT_INDEX[name]
    return rot[:, j] @ REST_JOINTS[j] + trans[:, j]


# ---------------------------------------------------------------------------------- scenes
def dancer(n_frames: int = 60, *, seed: int = 0, fps: float = 25.0) -> SceneTruth:
    """One watertight body (~5k vertices) dancing fast; arms cross in front of the torso."""
    times = _times(n_frames, fps)
    keys = motions.motion_keys(motions.DANCE, float(times[-1]), step=0.8, seed=seed)
    verts, _, _, _ = _animate_body(keys, times)
    return _finish("dancer", verts, body_mesh().faces.copy(), np.zeros(verts.shape[1], np.int64), fps, seed,
                   bodies=(0,))


def balls(n_frames: int = 60, *, seed: int = 0, fps: float = 25.0) -> SceneTruth:
    """A bouncing ball, a deforming blob and a tumbling rounded box, apart in frame 0."""
    t = _times(n_frames, fps)[:, None]
    rng = np.random.default_rng(seed)
    ph = rng.uniform(-0.05, 0.05, size=4)

    # bouncing ball: |cos| bounce of 0.6 m every 0.8 s, squashed vertically near the floor
    r = 0.15
    sv, sf = shapes.icosphere(r, subdivisions=3)
    bounce = np.abs(np.cos(np.pi * (t + 0.4 + ph[0]) / 0.8))  # 1 at the top, 0 at contact
    squash = 1.0 - 0.2 * np.exp(-bounce / 0.08)  # vertical scale, 0.8 at contact
    scale = np.stack([1 / np.sqrt(squash), 1 / np.sqrt(squash), squash], axis=-1)  # (T, 1, 3)
    ball = sv[None] * scale
    ball[..., 2] += r * squash + 0.6 * bounce  # bottom touches the floor at contact
    ball[..., 0] += -0.6 + 0.25 * np.sin(1.3 * t + ph[1])
    ball[..., 1] += 0.15

    # deforming blob: star-shaped radial waves on a sphere
    bv, bf = shapes.icosphere(1.0, subdivisions=3)
    d = bv / np.linalg.norm(bv, axis=1, keepdims=True)
    wave = (0.18 * np.sin(3 * d[:, 0] + 5.0 * t + ph[2]) * np.cos(2 * d[:, 2] - 3.0 * t)
            + 0.12 * np.sin(4 * d[:, 1] + 7.0 * t))
    blob = d[None] * (0.2 * (1.0 + wave))[..., None] + np.array([0.55, 0.35, 0.55])
    blob[..., 2] += 0.1 * np.sin(2.0 * t + ph[3])

    # tumbling rounded box: its x, y, z rotation angles grow at 170, 110, 60 degrees per second
    xv, xf = shapes.superellipsoid((0.16, 0.11, 0.07), subdivisions=3)
    angles = np.concatenate([170.0 * t, 110.0 * t, 60.0 * t], axis=1)
    R = rotation_xyz(angles)
    centre = np.concatenate([0.05 + 0.2 * np.sin(0.9 * t), -0.55 + 0.1 * np.cos(0.9 * t),
                             0.75 + 0.1 * np.sin(1.7 * t)], axis=1)
    box = np.einsum("tab,vb->tva", R, xv) + centre[:, None]

    return _combine("balls", [(ball, sf), (blob, bf), (box, xf)], fps, seed)


def _combine(name: str, parts, fps: float, seed: int, bodies: tuple[int, ...] = ()) -> SceneTruth:
    """One scene from objects ``[(vertices (T, V_k, 3), faces (F_k, 3)), ...]``, labelled 0, 1, ..."""
    verts, faces, oid, off = [], [], [], 0
    for k, (v, f) in enumerate(parts):
        verts.append(v)
        faces.append(f + off)
        oid.append(np.full(v.shape[1], k, np.int64))
        off += v.shape[1]
    return _finish(name, np.concatenate(verts, axis=1), np.concatenate(faces), np.concatenate(oid), fps, seed,
                   bodies)


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def basketball(n_frames: int = 60, *, seed: int = 0, fps: float = 25.0) -> SceneTruth:
    """The dancer dribbling a ball: between the legs, then held against the chest."""
    times = _times(n_frames, fps)
    keys = motions.timed_keys(motions.DRIBBLE, motions.DRIBBLE_PERIOD, float(times[-1]), seed=seed)
    body, rot, trans, _ = _animate_body(keys, times)
    r = 0.12
    bv, bf = shapes.icosphere(r, subdivisions=3)
    # anchors: just under each hand (hand radius ~0.03 plus a 1 cm gap), and against the chest
    below = np.array([0.0, 0.0, r + 0.04])
    right = _joint_positions(rot, trans, "r_hand") - below
    left = _joint_positions(rot, trans, "l_hand") - below
    j = JOINT_INDEX["chest"]
    chest = rot[:, j] @ (REST_JOINTS[j] + np.array([0.0, -0.26, -0.12])) + trans[:, j]
    tc = np.mod(times, motions.DRIBBLE_PERIOD)[:, None]
    centre = np.empty((times.size, 3))
    # A: dribble under the right hand (bounce at 0.4 s)
    u = tc / 0.8
    z = r + (right[:, 2:] - r) * np.abs(np.cos(np.pi * u))
    a = np.concatenate([right[:, :2], z], axis=1)
    # B: crossover, bouncing on the floor between the feet (just in front of the ankles)
    u = (tc - 0.8) / 0.8
    mid = 0.5 * (right + left)
    # the bump is sharp (sin^8) so the ball stays in front of the knees until it is low
    bump = np.sin(np.pi * np.clip(u, 0, 1)) ** 8
    xy = (1 - u) * right[:, :2] + u * left[:, :2] + (np.array([0.0, -0.12]) - mid[:, :2]) * bump
    z = r + ((1 - u) * right[:, 2:] + u * left[:, 2:] - r) * np.abs(np.cos(np.pi * u))
    b = np.concatenate([xy, z], axis=1)
    # C: lift to the chest; D: held; E: back to the right hand
    # (along arcs 0.15 m further forward, clear of the arms)
    forward = np.array([0.0, -0.15, 0.0])
    u = (tc - 1.6) / 0.3
    c = left + _smoothstep(u) * (chest - left) + forward * np.sin(np.pi * np.clip(u, 0, 1))
    u = (tc - 2.7) / 0.5
    e = chest + _smoothstep(u) * (right - chest) + forward * np.sin(np.pi * np.clip(u, 0, 1))
    phase = np.searchsorted([0.8, 1.6, 1.9, 2.7], tc[:, 0], side="right")
    for k, p in enumerate((a, b, c, chest, e)):
        centre[phase == k] = p[phase == k]
    ball = bv[None] + centre[:, None]
    return _combine("basketball", [(body, body_mesh().faces.copy()), (ball, bf)], fps, seed, bodies=(0,))


def skirt(n_frames: int = 60, *, seed: int = 0, fps: float = 25.0) -> SceneTruth:
    """A body turning in a skirt that lags, flares and ripples (non-articulated motion)."""
    times = _times(n_frames, fps)
    keys = motions.motion_keys(motions.TWIRL, float(times[-1]), step=0.6, seed=seed)
    body, _, _, lift = _animate_body(keys, times)
    params, sfaces, thick = shapes.skirt_shell()
    theta, s, side = params[:, 0], params[:, 1], params[:, 2]
    length, waist_z = 0.55, 1.02
    # the waist ring follows the pelvis; lower rings follow it with a delay of up to 0.25 s
    rings = np.unique(s)
    ring_of = np.searchsorted(rings, s)
    j = JOINT_INDEX["pelvis"]
    yaw = np.empty((times.size, rings.size))
    centre = np.empty((times.size, rings.size, 3))
    for i, sv in enumerate(rings):
        pose = interpolate_poses(keys, np.maximum(times - 0.25 * sv, 0.0))
        yaw[:, i] = pose[:, j, 2]
        centre[:, i] = REST_JOINTS[j] + pose[:, -1]
    centre[:, :, 2] += lift[:, None]
    # angular speed of the lagged pelvis (rad/s) flares the hem (spinning skirts open up)
    omega = np.gradient(np.radians(yaw), times, axis=0) if times.size > 1 else np.zeros_like(yaw)
    top = 1.0 / np.sqrt((np.cos(theta) / 0.168) ** 2 + (np.sin(theta) / 0.125) ** 2)
    base = top * (1 - s) + 0.34 * s + 0.04 * np.sin(np.pi * s)
    flare = (s ** 2)[None] * 0.12 * np.tanh(np.abs(omega[:, ring_of]) / 3.0)
    ripple = (s ** 2)[None] * 0.025 * np.sin(5 * theta[None] - 4.0 * times[:, None] - 2.0 * s[None])
    radius = base[None] + flare + ripple + side[None] * thick / 2
    ang = theta[None] + np.radians(yaw[:, ring_of])
    local_z = waist_z - length * s - REST_JOINTS[j, 2]
    sk = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.broadcast_to(local_z, radius.shape)], axis=-1)
    sk += centre[:, ring_of]
    return _combine("skirt", [(body, body_mesh().faces.copy()), (sk, sfaces)], fps, seed, bodies=(0,))


SCENES: dict[str, tuple[Callable[..., SceneTruth], str]] = {
    "dancer": (dancer, dancer.__doc__.splitlines()[0]),
    "balls": (balls, balls.__doc__.splitlines()[0]),
    "basketball": (basketball, basketball.__doc__.splitlines()[0]),
    "skirt": (skirt, skirt.__doc__.splitlines()[0]),
}


def make_scene(name: str, *, n_frames: int = 60, seed: int = 0, fps: float = 25.0) -> SceneTruth:
    """The ground truth of scene ``name`` (see ``SCENES``).

    Parameters
    ----------
    name : str
        One of ``SCENES``.
    n_frames : int
        Number of frames T.
    seed : int
        Varies the motion slightly (phases, tempo); same seed, same output.
    fps : float
        Frames per second (motion speeds are defined in seconds).

    Raises
    ------
    ValueError
        Unknown scene name (the message lists the known ones) or bad parameter.
    """
    if name not in SCENES:
        raise ValueError(f"scene: unknown scene {name!r}; known: {sorted(SCENES)}")
    return SCENES[name][0](n_frames, seed=seed, fps=fps)


def _components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    _, labels = connected_components(A, directed=False)
    # number the components in order of first vertex, so labels are stable
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(np.argsort(first))
    return order[labels].astype(np.int64)


def scene_from_sequence(vertices: np.ndarray, faces: np.ndarray, *, name: str = "sequence",
                        fps: float = 25.0, up: str = "z", scale: float = 1.0,
                        n_frames: int | None = None) -> SceneTruth:
    """A scene from any fixed-topology mesh sequence (e.g. a motion-capture animation).

    Parameters
    ----------
    vertices : (T, V, 3) float64
        Positions per frame, in the sequence's own frame and units.
    faces : (F, 3) int64
        Shared by every frame.
    up : {"z", "y"}
        The sequence's up axis; y-up data are rotated so that +y becomes +z (right-handed).
    scale : float
        Multiplies positions into metres (e.g. 0.001 for millimetres).
    n_frames : int, optional
        Keep only the first ``n_frames`` frames.

    Returns
    -------
    SceneTruth
        Centred over the world origin at frame 0 (x, y), the lowest point of the sequence on the
        floor z = 0; ``object_id`` numbers the connected components.
    """
    v = check_array(vertices, "vertices", shape=(None, None, 3), copy=True)
    f = check_array(faces, "faces", shape=(None, 3), dtype=np.int64)
    if n_frames is not None:
        if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
            raise ValueError(f"n_frames: expected an integer >= 1, got {n_frames!r}")
        v = v[:n_frames]
    if v.shape[0] < 1 or v.shape[1] < 3 or f.shape[0] < 1:
        raise ValueError(f"vertices/faces: need at least one frame and one triangle, got {v.shape}, {f.shape}")
    if f.min() < 0 or f.max() >= v.shape[1]:
        raise ValueError(f"faces: indices must lie in [0, {v.shape[1]}), got [{f.min()}, {f.max()}]")
    check_positive(scale, "scale")
    check_positive(fps, "fps")
    if up == "y":
        v = np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)
    elif up != "z":
        raise ValueError(f"up: expected 'y' or 'z', got {up!r}")
    v *= scale
    centre = v[0].mean(axis=0)
    v[..., 0] -= centre[0]
    v[..., 1] -= centre[1]
    v[..., 2] -= v[..., 2].min()
    return _finish(name, v, f.copy(), _components(f, v.shape[1]), fps, 0)
