"""Keyframed motions of the skeleton (angles in degrees, see ``skeleton.Pose``).

Sign conventions for the subject facing -y (left = +x): a negative x rotation swings a hanging
limb forward; a negative y rotation lifts the left arm sideways (and a positive one the right);
a z rotation turns a horizontal limb in the horizontal plane.
Each motion is a cycle of keys, repeated to cover any duration; the seed jitters every key's
angles by a few degrees and the tempo by a few percent.
"""

from __future__ import annotations

import numpy as np

from data_synth.skeleton import JOINTS, Pose

__all__ = ["DANCE", "DRIBBLE", "TWIRL", "motion_keys"]

REST = Pose({})

# 0.8 s between keys (scenes.dancer): hand tips peak at ~0.15 m per frame at 25 fps; the arms are
# crossed from 1.6 s to 3.2 s
DANCE = (
    Pose({"l_shoulder": (0, -120, 0), "r_shoulder": (0, 120, 0), "l_elbow": (0, -20, 0),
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

# basketball: wide stance, the right hand pumps up and down over the ball
DRIBBLE = (
    Pose({"l_hip": (0, -18, 0), "r_hip": (0, 18, 0), "l_knee": (20, 0, 0), "r_knee": (20, 0, 0),
          "r_shoulder": (-40, 25, 0), "r_elbow": (-30, 0, 0), "l_shoulder": (0, -20, 0)},
         root=(0.0, 0.0, -0.05)),
    Pose({"l_hip": (0, -18, 0), "r_hip": (0, 18, 0), "l_knee": (25, 0, 0), "r_knee": (25, 0, 0),
          "r_shoulder": (-30, 30, 0), "r_elbow": (-10, 0, 0), "l_shoulder": (0, -20, 0),
          "spine": (-10, 0, 0)}, root=(0.0, 0.0, -0.08)),
)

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
