"""bench_error_modes' split of a tracking error on analytic shapes: a cylinder tracked with a
wrong twist about its own axis, and one tracked with a wrong tilt."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_error_modes as bem  # noqa: E402
from mvtrack.geometry import rotations_from_axis_angle  # noqa: E402


def _cylinder(n_ring=24, n_len=20, radius=0.05, length=0.4):
    """(V, 3) points on a cylinder along z and their outward normals (V, 3)."""
    a = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    z = np.linspace(0, length, n_len)
    aa, zz = np.meshgrid(a, z)
    normals = np.stack([np.cos(aa), np.sin(aa), 0 * aa], axis=-1).reshape(-1, 3)
    return np.concatenate([radius * normals[:, :2], zz.reshape(-1, 1)], axis=1), normals


def _sequence(rot_axis, degrees, frames=5):
    """Truth: the cylinder translating along x; tracked: the same turned by ``degrees`` x
    frame/frames about ``rot_axis`` through its centre (frame 0 exact)."""
    x, n = _cylinder()
    centre = x.mean(axis=0)
    truth = np.stack([x + [0.02 * t, 0, 0] for t in range(frames)])
    tracked = np.stack([bem.rotate_about(truth[t], centre + [0.02 * t, 0, 0], np.asarray(rot_axis, float),
                                         np.radians(degrees) * t / (frames - 1)) for t in range(frames)])
    return tracked, truth, np.broadcast_to(n, truth.shape)


def _rot(degrees):
    return rotations_from_axis_angle(np.radians([degrees]))


def test_twist_about_reads_the_twist_and_ignores_the_swing():
    z = np.array([[0.0, 0.0, 1.0]])
    assert np.degrees(bem.twist_about(_rot([0, 0, 40.0]), z)) == pytest.approx([40.0])
    assert np.degrees(bem.twist_about(_rot([25.0, 0, 0]), z)) == pytest.approx([0.0], abs=1e-9)
    # a swing after a twist: the twist is still read (swing-twist decomposition r = swing * twist)
    assert np.degrees(bem.twist_about(_rot([30.0, 0, 0]) @ _rot([0, 0, -50.0]), z)) == pytest.approx([-50.0], abs=1e-6)


def test_a_wrong_twist_is_split_out_and_a_wrong_tilt_is_not():
    height = 0.4
    # 40 degrees of spurious twist about the cylinder's axis: all of the error is twist, along the surface
    rec = bem.decompose(*_sequence([0, 0, 1], 40.0), 0, 1, height)
    part = rec["parts"][0]
    assert part["rotation_error_max_deg"] == pytest.approx(40.0, abs=0.1)
    assert part["axis_alignment_at_worst"] == pytest.approx(1.0, abs=1e-3)
    assert part["twist_track_at_worst_deg"] - part["twist_truth_at_worst_deg"] == pytest.approx(40.0, abs=0.1)
    # 1e-4 of the height = 0.04 mm: numerical noise of the Kabsch fits, far below the 3.4% the twist makes
    assert rec["vertex_error_mean_pct_height"] > 2.0
    assert rec["vertex_error_without_twist_mean_pct_height"] < 1e-2
    # a turn by theta on the circle moves a point r sin(theta) along the surface and r (1 - cos(theta))
    # off it: at most 0.36x as much off as along for theta <= 40 degrees
    assert rec["normal_error_mean_pct_height"] < 0.37 * rec["tangential_error_mean_pct_height"]
    # 10 degrees of tilt about x: no twist to remove, but the part's rigid fit takes it all
    rec = bem.decompose(*_sequence([1, 0, 0], 10.0), 0, 1, height)
    assert rec["parts"][0]["axis_alignment_at_worst"] < 1e-3
    assert rec["vertex_error_without_twist_mean_pct_height"] == pytest.approx(
        rec["vertex_error_mean_pct_height"], rel=1e-3)
    assert rec["vertex_error_within_parts_mean_pct_height"] < 1e-2
