"""Rotations on analytic cases: Rodrigues against scipy, quarter turns, the nearest rotation of
a drifted matrix and of a reflection, and the damping diagonal of a known point set."""

import numpy as np
import pytest
from mvtrack.geometry import axis_angle_from_rotations, nearest_rotation, rigid_damping, rotations_from_axis_angle, skew
from mvtrack.geometry.rigid import rigid_fits
from scipy.spatial.transform import Rotation


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(1)
    w, a = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    assert np.allclose(np.einsum("nij,nj->ni", skew(w), a), np.cross(w, a), atol=1e-15)


def test_axis_angle_matches_scipy_and_its_small_angle_limit():
    rng = np.random.default_rng(2)
    w = np.concatenate([rng.normal(size=(20, 3)), 1e-10 * rng.normal(size=(5, 3)), np.zeros((1, 3))])
    assert np.allclose(rotations_from_axis_angle(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    quarter = rotations_from_axis_angle(np.array([[0.0, 0.0, np.pi / 2]]))[0]
    assert np.allclose(quarter @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-15)


def test_nearest_rotation_removes_drift_and_never_returns_a_reflection():
    """The two old copies differed on reflections (the M-step's flipped one singular direction,
    the refinement's returned U V^T as it came): the shared one always returns det +1."""
    rng = np.random.default_rng(3)
    r = Rotation.random(50, random_state=4).as_matrix()
    drifted = r + 1e-6 * rng.normal(size=r.shape)
    out = nearest_rotation(drifted)
    assert np.allclose(out @ np.swapaxes(out, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(out), 1.0, atol=1e-12)
    assert np.abs(out - r).max() < 1e-5  # within the drift of the truth
    reflection = np.diag([1.0, 1.0, -1.0]) + 1e-3 * rng.normal(size=(3, 3))
    fixed = nearest_rotation(reflection)
    assert np.linalg.det(fixed) == pytest.approx(1.0, abs=1e-12)
    assert nearest_rotation(np.eye(3)) == pytest.approx(np.eye(3), abs=1e-15)


def test_rigid_damping_of_a_known_group():
    """Group 0: four points at 1 m from the centre (rms^2 = 1 m^2, n = 4); group 1: two at 2 m."""
    offsets = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 2], [0, 0, -2]])
    labels = np.array([0, 0, 0, 0, 1, 1])
    d = rigid_damping(offsets, labels, 2, scale=0.5)
    assert np.allclose(d[0], 0.5 * 4 * np.array([1, 1, 1, 1, 1, 1.0]))
    assert np.allclose(d[1], 0.5 * 2 * np.array([4, 4, 4, 1, 1, 1.0]))


def test_axis_angle_from_rotations_inverts_rodrigues_below_a_half_turn():
    # against scipy's Rotation (a second code path), including tiny and near-pi angles
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, 3.1, 197), [0.0, 1e-10, 3.14]])
    w = axes * angles[:, None]
    r = Rotation.from_rotvec(w).as_matrix()
    assert np.allclose(axis_angle_from_rotations(r), w, atol=1e-6)  # radians: arccos near pi loses digits
    assert np.allclose(axis_angle_from_rotations(rotations_from_axis_angle(w[:197])), w[:197], atol=1e-9)


def test_rigid_fits_recover_each_groups_motion():
    """Three groups, each turned and moved its own way (one by a half turn: the covariance's
    sign ambiguity), plus 0.1 mm noise on 40 points 0.1 m about their mean: each group's rotation
    within 0.05 degrees (the noise alone turns it by about 1e-4 / (0.1 * sqrt(40)) rad = 0.01
    degrees; measured 0.012-0.018), its points mapped back within 0.5 mm (5 x the noise)."""
    rng = np.random.default_rng(7)
    labels = np.repeat(np.arange(3), 40)
    x = rng.normal(scale=0.1, size=(120, 3)) + np.repeat([[0, 0, 0], [1.0, 0, 0], [0, 2.0, 0]], 40, axis=0)
    rot = Rotation.from_rotvec([[0.1, 0.2, -0.3], [0.0, 0.0, np.pi], [1.0, -0.5, 0.2]]).as_matrix()
    move = np.array([[0.01, 0.0, 0.0], [0.0, -0.3, 0.1], [2.0, 1.0, -1.0]])
    y = np.einsum("vij,vj->vi", rot[labels], x) + move[labels] + rng.normal(scale=1e-4, size=x.shape)
    r, m_from, m_to = rigid_fits(labels, 3, x, y)
    angle = np.linalg.norm(Rotation.from_matrix(r @ rot.transpose(0, 2, 1)).as_rotvec(), axis=1)
    assert np.degrees(angle).max() < 0.05
    back = np.einsum("vij,vj->vi", r[labels], x - m_from[labels]) + m_to[labels]
    assert np.linalg.norm(back - y, axis=1).max() < 5e-4
    assert np.allclose(np.linalg.det(r), 1.0)
