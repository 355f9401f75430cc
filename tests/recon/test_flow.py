"""Visibility and projection Jacobians of the flow rows (recon.flow) on analytic planes."""

from __future__ import annotations

import cv2
import numpy as np
from mvtrack.recon.camera import Camera, look_at_rotation
from mvtrack.recon.flow import projection_jacobian, visible_vertices

W, H = 320, 240


def texture(seed=0, size=(H, W)):
    """A band-limited random texture (blobs of a few pixels, as a cloth print), uint8 RGB."""
    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.random(size).astype(np.float32), (0, 0), 1.5)
    g = (g - g.min()) / (g.max() - g.min())
    return np.repeat((255 * g).astype(np.uint8)[:, :, None], 3, axis=2)


def shifted(img, du, dv):
    """The image content moved by (du, dv) pixels (sub-pixel: bilinear)."""
    m = np.array([[1.0, 0.0, du], [0.0, 1.0, dv]])
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def down_camera(name="cam00", height=2.0):
    """A camera above the origin looking down (-z), f = 300 px: 1 px = 6.7 mm at 2 m."""
    eye = np.array([0.0, 0.0, height])
    r = look_at_rotation(eye, np.zeros(3), up=(0.0, 1.0, 0.0))
    k = np.array([[300.0, 0, (W - 1) / 2], [0, 300.0, (H - 1) / 2], [0, 0, 1]])
    return Camera(name, W, H, k, np.zeros(5), r, -r @ eye)


def square(half, z, n=21):
    """A square grid mesh at height z facing +z (towards the camera above)."""
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    v = np.column_stack([x.ravel(), y.ravel(), np.full(n * n, z)])
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    f = np.concatenate([np.column_stack([a, a + n, a + 1]), np.column_stack([a + 1, a + n, a + n + 1])])
    return v, f.astype(np.int64)


def test_projection_jacobian_matches_the_pinhole_derivative():
    cam = down_camera()
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.3, 0.3, (50, 3))
    j = projection_jacobian(cam, p)
    q = cam.to_camera(p)
    z = q[:, 2]
    fx = cam.K[0, 0]
    analytic = np.zeros((50, 2, 3))
    analytic[:, 0, 0] = analytic[:, 1, 1] = fx / z
    analytic[:, :, 2] = -fx * q[:, :2] / z[:, None] ** 2
    assert np.allclose(j, analytic @ cam.R, atol=1e-3)  # px/m, against ~150


def test_occluded_and_border_vertices_are_not_visible():
    cam = down_camera()
    far_v, far_f = square(0.4, 0.0, n=41)
    near_v, near_f = square(0.1, 0.5, n=11)
    v = np.concatenate([far_v, near_v])
    f = np.concatenate([far_f, near_f + len(far_v)])
    seen = visible_vertices(cam, v, f)
    uv = cam.project(v)
    near_uv = cam.project(near_v)
    lo, hi = near_uv.min(axis=0), near_uv.max(axis=0)
    far_seen, far_uv = seen[:len(far_v)], uv[:len(far_v)]
    behind = np.all((far_uv > lo + 1) & (far_uv < hi - 1), axis=1)
    clear = np.all((far_uv < lo - 4) | (far_uv > hi + 4), axis=1) & \
        np.all(np.abs(far_v[:, :2]) < 0.37, axis=1)  # 4+ px from the outline of either square
    assert behind.sum() > 10 and not far_seen[behind].any()
    assert clear.sum() > 100 and far_seen[clear].all()
    assert seen[len(far_v):][np.all(np.abs(near_v[:, :2]) < 0.08, axis=1)].all()
    # the outline of the far square is within 2 px of its silhouette: left out
    outline = np.any(np.abs(far_v[:, :2]) > 0.399, axis=1)
    assert not far_seen[outline].any()
    # seen from below (normals up, the camera looking at their back): grazing/back faces left out
    assert not visible_vertices(cam, v, f, normals=np.tile([0.0, 0.0, -1.0], (len(v), 1))).any()


def test_vertices_just_outside_an_occluder_are_not_visible():
    cam = down_camera()
    far_v, far_f = square(0.4, 0.0, n=81)  # 1 cm spacing: 1.5 px at 2 m (0.5 m nearer: 2 px)
    near_v, near_f = square(0.1, 0.5, n=11)
    v = np.concatenate([far_v, near_v])
    f = np.concatenate([far_f, near_f + len(far_v)])
    near_uv = cam.project(near_v)
    lo, hi = near_uv.min(axis=0), near_uv.max(axis=0)
    uv = cam.project(far_v)
    gap = np.maximum(np.max(lo - uv, axis=1), np.max(uv - hi, axis=1))  # px outside the occluder
    seen = visible_vertices(cam, v, f)[:len(far_v)]
    close = (gap > 0) & (gap < 2.5)
    assert close.sum() > 20 and not seen[close].any()  # within the 4 px margin (2 low-res cells)
    assert seen[(gap > 7) & np.all(np.abs(far_v[:, :2]) < 0.37, axis=1)].all()
    # without the margin some of them are seen (the control: the margin is what hides them)
    assert visible_vertices(cam, v, f, occlusion_px=0)[:len(far_v)][(gap > 1.5) & (gap < 4)].sum() > 10


def test_vertices_on_the_near_side_of_an_outline_are_left_out_with_edge_px():
    """A small square 0.5 m in front of a large one: near its outline a 7x7 flow window mixes
    the two surfaces; ``edge_px`` leaves those vertices out, the rest stay."""
    cam = down_camera()
    far_v, far_f = square(0.4, 0.0, n=41)
    near_v, near_f = square(0.1, 0.5, n=41)  # 5 mm spacing: 1 px at 1.5 m
    v = np.concatenate([far_v, near_v])
    f = np.concatenate([far_f, near_f + len(far_v)])
    uv = cam.project(near_v)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    inside = np.minimum(np.min(uv - lo, axis=1), np.min(hi - uv, axis=1))  # px from its outline
    plain = visible_vertices(cam, v, f)[len(far_v):]
    edged = visible_vertices(cam, v, f, edge_px=4.0)[len(far_v):]
    band = inside < 2.5
    # without it the near side of the outline is seen (the control); with it, not
    assert plain[band].sum() > 50 and not edged[band].any()
    assert edged[inside > 7].all()
