"""Keyframed motions of the skeleton (angles in degrees, see ``skeleton.Pose``).

Sign conventions for the subject facing -y (left = +x): a negative x rotation swings a hanging
limb forward; a negative y rotation lifts the left arm sideways (and a positive one the right);
a z rotation turns a horizontal limb in the horizontal plane.
Each motion is a cycle of keys, repeated to cover any duration; the seed jitters every key's
angles by a few degrees and the tempo by a few percent.
"""

from __future__ import annotations

import numpy as np
from mvtrack.data_synth.skeleton import JOINTS, Pose

__all__ = ["DANCE", "DRIBBLE", "DRIBBLE_PERIOD", "TWIRL", "motion_keys", "timed_keys"]

REST = Pose({})

# 0.8 s between keys (scenes.dancer): hand tips peak at ~0.14 m per frame at 25 fps; the arms are
# crossed from 1.6 s to 2.4 s, uncrossed by 3.2 s
DANCE = (
    Pose({"l_shoulder": (0, -100, 0), "r_shoulder": (0, 100, 0), "l_elbow": (0, -20, 0),
          "r_elbow": (0, 20, 0), "l_knee": (25, 0, 0), "r_knee": (25, 0, 0),
          "l_hip": (-15, 0, 0), "r_hip": (-15, 0, 0)}, root=(0.0, 0.0, -0.06)),
    # arms crossed in front of the chest: upper arms forward, forearms across, ~0.25 m in front
    # of the chest; the left arm is higher so the forearms pass ~0.1 m apart (angles solved
    # for those limb directions)
    Pose({"l_shoulder": (-49, -27, -49), "r_shoulder": (-46, 1, 46), "l_elbow": (-73, 24, -73),
          "r_elbow": (-81, -38, 81), "chest": (0, 0, 12), "l_hip": (0, -12, 0), "r_hip": (0, 12, 0)}),
    Pose({"l_shoulder": (-49, -27, -49), "r_shoulder": (-46, 1, 46), "l_elbow": (-73, 24, -73),
          "r_elbow": (-81, -38, 81), "chest": (0, 0, -12), "l_hip": (0, -20, 0),
          "l_knee": (10, 0, 0)}, root=(-0.05, 0.0, 0.0)),
    # uncross: the (higher) left arm goes up, the right one down, so they never pass through
    Pose({"l_shoulder": (-34, -81, -34), "r_shoulder": (-28, -2, 28), "l_elbow": (1, -17, 1),
          "chest": (0, 0, -5)}),
    Pose({"l_shoulder": (0, -50, -40), "r_shoulder": (0, 50, 40), "r_hip": (-55, 0, 0),
          "r_knee": (35, 0, 0), "spine": (0, 0, -10)}, root=(0.05, 0.0, 0.0)),
    Pose({"l_shoulder": (0, -45, 0), "r_shoulder": (0, 110, 0), "spine": (0, 10, 0),
          "l_hip": (0, -15, 0), "r_hip": (0, 15, 0)}, root=(0.0, 0.05, -0.04)),
    Pose({"l_shoulder": (-60, -20, 0), "r_shoulder": (0, 40, -20), "l_hip": (-55, 0, 0),
          "l_knee": (30, 0, 0), "spine": (0, 0, 12), "r_elbow": (0, 50, 0)}),
    Pose({"l_shoulder": (-49, -27, -49), "r_shoulder": (-46, 1, 46), "l_elbow": (-73, 24, -73),
          "r_elbow": (-81, -38, 81), "r_knee": (20, 0, 0), "l_knee": (20, 0, 0),
          "l_hip": (-10, 0, 0), "r_hip": (-10, 0, 0)}, root=(0.0, -0.05, -0.05)),
    REST,
)

# basketball (times in seconds within a 3.2 s cycle): dribble with the right hand, cross the ball
# between the legs to the left hand, lift it and hold it against the chest, back to the right
_STANCE = {"l_hip": (0, -25, 0), "r_hip": (0, 25, 0), "l_knee": (20, 0, 0), "r_knee": (20, 0, 0)}
_DRIB_UP = {"r_shoulder": (-33, -9, 33), "r_elbow": (-8, -8, 8)}
_DRIB_DOWN = {"r_shoulder": (-29, -15, 29), "r_elbow": (1, -13, -1)}
_RECEIVE = {"l_shoulder": (-29, 15, -29), "l_elbow": (1, 13, 1)}
_HOLD = {"l_shoulder": (-11, 32, -11), "r_shoulder": (-11, -32, 11), "l_elbow": (-61, -9, -61),
         "r_elbow": (-61, 9, 61)}
DRIBBLE = (
    (0.4, Pose({**_STANCE, **_DRIB_DOWN}, root=(0.0, 0.0, -0.05))),
    (0.8, Pose({**_STANCE, **_DRIB_UP}, root=(0.0, 0.0, -0.04))),
    (1.2, Pose({**_STANCE, **_DRIB_DOWN, **_RECEIVE, "spine": (-12, 0, 0)}, root=(0.0, 0.0, -0.08))),
    (1.6, Pose({**_STANCE, **_RECEIVE}, root=(0.0, 0.0, -0.05))),
    (1.9, Pose({**_HOLD}, root=(0.0, 0.0, 0.0))),
    (2.7, Pose({**_HOLD, "chest": (0, 0, 10)}, root=(0.0, 0.0, 0.0))),
    (3.2, Pose({**_STANCE, **_DRIB_UP}, root=(0.0, 0.0, -0.04))),
)
DRIBBLE_PERIOD = 3.2

# skirt scene: the body turns about its vertical axis and sways, arms out for balance
TWIRL = (
    Pose({"l_shoulder": (0, -30, 0), "r_shoulder": (0, 30, 0), "pelvis": (0, 0, 50)}),
    Pose({"l_shoulder": (0, -50, 0), "r_shoulder": (0, 50, 0), "pelvis": (0, 0, 110),
          "spine": (0, 8, 0)}, root=(0.05, 0.0, 0.0)),
    Pose({"l_shoulder": (0, -40, 0), "r_shoulder": (0, 40, 0), "pelvis": (0, 0, 40),
          "spine": (0, -8, 0)}, root=(-0.05, 0.03, 0.0)),
    Pose({"l_shoulder": (0, -20, 0), "r_shoulder": (0, 20, 0), "pelvis": (0, 0, -30)}),
)


def motion_keys(cycle: tuple[Pose, ...], duration: float, *, step: float, seed: int,
                jitter_deg: float = 3.0) -> list[tuple[float, Pose]]:
    """Keys covering ``[0, duration]`` seconds: rest pose at t = 0, then ``cycle`` repeated.

    Parameters
    ----------
    cycle : tuple of Pose
    duration : float
        Seconds to cover.
    step : float
        Nominal seconds between keys (scaled by a seeded tempo factor of 1 +- ~3%).
    seed : int
        Seeds the tempo and the per-key angle jitter (``jitter_deg`` degrees standard deviation).
    """
    rng = np.random.default_rng(seed)
    step = step * (1.0 + 0.03 * rng.standard_normal())
    keys = [(0.0, REST)]
    i = 0
    while keys[-1][0] < duration + step:
        base = cycle[i % len(cycle)]
        angles = {}
        for name in JOINTS:
            a = np.asarray(base.angles.get(name, (0.0, 0.0, 0.0)), dtype=np.float64)
            if name in base.angles or name.endswith(("shoulder", "hip")):
                a = a + jitter_deg * rng.standard_normal(3)
            angles[name] = tuple(a)
        keys.append((keys[-1][0] + step, Pose(angles, base.root)))
        i += 1
    return keys


def timed_keys(cycle: tuple[tuple[float, Pose], ...], period: float, duration: float, *, seed: int,
               jitter_deg: float = 2.0) -> list[tuple[float, Pose]]:
    """Keys covering ``[0, duration]``: rest at t = 0, then ``cycle`` (times within ``period``)
    repeated every ``period`` seconds; angles jittered by the seed as in ``motion_keys``."""
    rng = np.random.default_rng(seed)
    keys = [(0.0, REST)]
    start = 0.0
    while keys[-1][0] < duration:
        for t, base in cycle:
            angles = {n: tuple(np.asarray(a, dtype=np.float64) + jitter_deg * rng.standard_normal(3))
                      for n, a in base.angles.items()}
            keys.append((start + t, Pose(angles, base.root)))
        start += period
    return keys
