"""A human skeleton: joints in rest pose, forward kinematics and keyframed poses.

World frame (docs/conventions.md): metres, +z up, floor at z = 0. The subject faces -y, so its
left hand is on +x. Rest pose is an A-pose (arms 45 degrees down, legs slightly apart), chosen so
that limbs do not touch the torso: frame 0 of every scene is close to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JOINTS", "PARENT", "REST_JOINTS", "JOINT_INDEX", "Pose", "rotation_xyz",
           "forward_kinematics", "interpolate_poses"]

_S45 = np.sqrt(0.5)

# name, parent, rest position (metres, world frame)
_TABLE: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("pelvis", None, (0.0, 0.0, 0.95)),
    ("spine", "pelvis", (0.0, 0.0, 1.10)),
    ("chest", "spine", (0.0, 0.0, 1.30)),
    ("neck", "chest", (0.0, 0.0, 1.50)),
    ("head", "neck", (0.0, -0.01, 1.63)),
    ("l_shoulder", "chest", (0.19, 0.0, 1.43)),
    ("l_elbow", "l_shoulder", (0.19 + 0.29 * _S45, 0.0, 1.43 - 0.29 * _S45)),
    ("l_wrist", "l_elbow", (0.19 + 0.55 * _S45, 0.0, 1.43 - 0.55 * _S45)),
    ("l_hand", "l_wrist", (0.19 + 0.64 * _S45, 0.0, 1.43 - 0.64 * _S45)),
    ("r_shoulder", "chest", (-0.19, 0.0, 1.43)),
    ("r_elbow", "r_shoulder", (-0.19 - 0.29 * _S45, 0.0, 1.43 - 0.29 * _S45)),
    ("r_wrist", "r_elbow", (-0.19 - 0.55 * _S45, 0.0, 1.43 - 0.55 * _S45)),
    ("r_hand", "r_wrist", (-0.19 - 0.64 * _S45, 0.0, 1.43 - 0.64 * _S45)),
    ("l_hip", "pelvis", (0.095, 0.0, 0.90)),
    ("l_knee", "l_hip", (0.115, 0.0, 0.50)),
    ("l_ankle", "l_knee", (0.125, 0.01, 0.085)),
    ("l_toe", "l_ankle", (0.13, -0.13, 0.03)),
    ("r_hip", "pelvis", (-0.095, 0.0, 0.90)),
    ("r_knee", "r_hip", (-0.115, 0.0, 0.50)),
    ("r_ankle", "r_knee", (-0.125, 0.01, 0.085)),
    ("r_toe", "r_ankle", (-0.13, -0.13, 0.03)),
)

JOINTS: tuple[str, ...] = tuple(r[0] for r in _TABLE)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINTS)}
PARENT: np.ndarray = np.array([-1 if p is None else JOINT_INDEX[p] for _, p, _ in _TABLE], dtype=np.int64)
REST_JOINTS: np.ndarray = np.array([r[2] for r in _TABLE], dtype=np.float64)  # (J, 3)
REST_JOINTS.setflags(write=False)


@dataclass(frozen=True)
class Pose:
    """One keyframe: local joint rotations and a root offset.

    Attributes
    ----------
    angles : dict[str, (3,) degrees]
        Rotation of each listed joint about the world axes x, y, z (applied x then y then z) in
        its parent's rest-aligned frame; unlisted joints keep the rest orientation.
    root : (3,) metres
        Translation of the pelvis added to its rest position (before the floor contact fix).
    """

    angles: dict
    root: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def as_array(self) -> np.ndarray:
        """(J + 1, 3) float64: per-joint angles in degrees, then the root offset."""
        out = np.zeros((len(JOINTS) + 1, 3))
        for name, a in self.angles.items():
            out[JOINT_INDEX[name]] = a
        out[-1] = self.root
        return out


def rotation_xyz(angles_deg: np.ndarray) -> np.ndarray:
    """(..., 3, 3) float64 rotation ``Rz @ Ry @ Rx`` of (..., 3) angles in degrees."""
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))
    cx, cy, cz = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sx, sy, sz = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    R = np.empty(a.shape[:-1] + (3, 3))
    R[..., 0, 0] = cz * cy
    R[..., 0, 1] = cz * sy * sx - sz * cx
    R[..., 0, 2] = cz * sy * cx + sz * sx
    R[..., 1, 0] = sz * cy
    R[..., 1, 1] = sz * sy * sx + cz * cx
    R[..., 1, 2] = sz * sy * cx - cz * sx
    R[..., 2, 0] = -sy
    R[..., 2, 1] = cy * sx
    R[..., 2, 2] = cy * cx
    return R


def forward_kinematics(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World transforms of every joint for a sequence of poses.

    Parameters
    ----------
    params : (T, J + 1, 3) float64
        Per frame: local joint angles in degrees (``Pose.as_array`` layout), then root offset (m).

    Returns
    -------
    rotations : (T, J, 3, 3) float64
        World rotation of each joint relative to the rest pose.
    translations : (T, J, 3) float64
        Such that a rest-pose point ``x`` rigidly attached to joint j moves to
        ``rotations[:, j] @ x + translations[:, j]`` (metres, world).
    """
    T = params.shape[0]
    J = len(JOINTS)
    local = rotation_xyz(params[:, :J])
    rot = np.empty((T, J, 3, 3))
    pos = np.empty((T, J, 3))  # posed joint positions
    for j in range(J):
        p = PARENT[j]
        if p < 0:
            rot[:, j] = local[:, j]
            pos[:, j] = REST_JOINTS[j] + params[:, -1]
        else:
            rot[:, j] = rot[:, p] @ local[:, j]
            pos[:, j] = pos[:, p] + np.einsum("tab,b->ta", rot[:, p], REST_JOINTS[j] - REST_JOINTS[p])
    trans = pos - np.einsum("tjab,jb->tja", rot, REST_JOINTS)
    return rot, trans


def interpolate_poses(keys: list[tuple[float, Pose]], times: np.ndarray) -> np.ndarray:
    """Smoothly interpolated pose parameters at ``times``.

    Parameters
    ----------
    keys : list of (time in seconds, Pose)
        Strictly increasing times; the sequence holds the last key beyond its end.
    times : (T,) float64
        Seconds.

    Returns
    -------
    (T, J + 1, 3) float64
        Eased interpolation between consecutive keys (smoothstep: zero velocity at each key,
        C1 continuous, never overshoots a key, so limbs posed apart stay apart in between).
    """
    kt = np.array([k[0] for k in keys], dtype=np.float64)
    if np.any(np.diff(kt) <= 0):
        raise ValueError("keys: times must be strictly increasing")
    kv = np.stack([k[1].as_array() for k in keys])
    t = np.clip(np.asarray(times, dtype=np.float64), kt[0], kt[-1])
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    s = ((t - kt[i]) / (kt[i + 1] - kt[i]))[:, None, None]
    w = s * s * (3.0 - 2.0 * s)
    return (1.0 - w) * kv[i] + w * kv[i + 1]
