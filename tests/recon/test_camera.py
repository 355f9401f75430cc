import cv2
import numpy as np
import pytest
from mvtrack.recon.camera import Camera, look_at_rotation

from tests.conftest import make_camera


def _cv_project(cam, X):
    rvec, _ = cv2.Rodrigues(cam.R)
    uv, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, cam.t, cam.K, cam.dist)
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.42, 0.2, 0.001, -0.002, -0.05), (0.1, -0.03, 0, 0, 0.01)])
def test_projection_equals_opencv(dist):
    # 1e-9 px: both evaluate the same closed-form model in float64; only rounding differs.
    cam = make_camera((2.5, -1.0, 1.4), dist=dist, width=644, height=486, f=420.0)
    rng = np.random.default_rng(0)
    X = rng.uniform([-0.6, -0.6, 0.2], [0.6, 0.6, 1.8], size=(500, 3))
    assert np.abs(cam.project(X) - _cv_project(cam, X)).max() < 1e-9


def test_center_and_depth(cam):
    uv, z = cam.project_with_depth(cam.center[None] + cam.R[2][None] * 2.0)
    # a point 2 m along the optical axis projects onto the principal point at depth 2 m
    assert np.allclose(uv[0], cam.K[:2, 2], atol=1e-9)
    assert z[0] == pytest.approx(2.0, abs=1e-12)


def test_pixel_rays_hit_projected_points():
    cam = make_camera((2.0, 1.0, 1.0), dist=(-0.3, 0.1, 0.001, 0.001, 0.0))
    rng = np.random.default_rng(1)
    X = rng.uniform(-0.4, 0.4, size=(200, 3)) + [0, 0, 1.0]
    origins, dirs = cam.pixel_rays(cam.project(X))
    # distance of each point from its back-projected ray; 1e-7 m = iterative undistortion tolerance
    v = X - origins
    perp = v - (v * dirs).sum(1, keepdims=True) * dirs
    assert np.linalg.norm(perp, axis=1).max() < 1e-7
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)


def test_look_at_points_camera_at_target():
    eye, target = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 1.0])
    R = look_at_rotation(eye, target)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    d = target - eye
    assert np.allclose(R[2], d / np.linalg.norm(d))
    # world up (+z) appears upward in the image, i.e. along -y of the camera
    assert (R @ np.array([0, 0, 1.0]))[1] < 0


def _kwargs(**over):
    base = dict(name="c", width=10, height=10, K=np.diag([5.0, 5.0, 1.0]), dist=np.zeros(5), R=np.eye(3), t=np.zeros(3))
    base.update(over)
    return base


@pytest.mark.parametrize(
    "over, match",
    [
        (dict(K=np.eye(2)), "K: expected shape"),
        (dict(K=np.diag([0.0, 5.0, 1.0])), "K is not invertible"),
        (dict(R=np.diag([1.0, 1.0, -1.0])), "R is not a rotation"),
        (dict(R=np.eye(3) * 1.1), "R is not a rotation"),
        (dict(t=[0.0, np.nan, 0.0]), "t: contains 1 non-finite"),
        (dict(dist=np.zeros(3)), "dist: expected 5 coefficients"),
        (dict(width=0), "width must be a positive integer"),
        (dict(name=""), "name must be a non-empty"),
    ],
)
def test_bad_camera_fields_name_the_field(over, match):
    with pytest.raises(ValueError, match=match):
        Camera(**_kwargs(**over))


def test_camera_is_immutable(cam):
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
