"""Optical flow at visible vertices (recon.flow) on synthetic images with a known shift."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from mvtrack.recon.camera import Camera, look_at_rotation
from mvtrack.recon.flow import (
    FlowAnchorSource,
    PointTracks,
    dense_flow,
    projection_jacobian,
    vertex_flow,
    visible_vertices,
)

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


def test_dense_flow_recovers_a_subpixel_shift():
    img = texture()
    flow = dense_flow(img, shifted(img, 2.3, -1.7))
    inner = flow[20:-20, 20:-20].reshape(-1, 2)
    # DIS on a well-textured image: the median within 0.05 px of the true shift
    assert np.allclose(np.median(inner, axis=0), [2.3, -1.7], atol=0.05)
    assert np.percentile(np.linalg.norm(inner - [2.3, -1.7], axis=1), 90) < 0.2


def test_vertex_flow_measures_the_shift_at_the_visible_vertices():
    cam = down_camera()
    v, f = square(0.25, 0.0)  # 0.5 m square: about 75 px across at 2 m
    img = texture(1)
    fl = vertex_flow([cam], [img], [shifted(img, 3.0, 2.0)], v, f,
                     normals=np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    assert len(fl) > 0.6 * len(v)  # all but the border rows (within 2 px of the outline)
    assert np.all(fl.camera == 0)
    err = np.linalg.norm(fl.flow - [3.0, 2.0], axis=1)
    assert np.median(err) < 0.1 and err.max() < 0.5  # pixels
    assert np.median(fl.confidence) > 0.8
    assert np.allclose(fl.pixel, cam.project(v[fl.vertex]))
    # Jacobian of a camera looking straight down at 2 m: |du/dx| = |dv/dy| = f / z = 150 px/m
    j = fl.jacobian[np.argmin(np.linalg.norm(v[fl.vertex, :2], axis=1))]
    assert np.allclose(np.abs(j[:, :2]), [[150.0, 0.0], [0.0, 150.0]], atol=0.5)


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


def test_forward_backward_check_drops_or_discounts_inconsistent_flow():
    cam = down_camera()
    v, f = square(0.25, 0.0)
    img = texture(2)
    after = shifted(img, 2.0, 0.0)
    # the right half of the square's image is replaced by an unrelated texture (disocclusion)
    after[:, W // 2 + 5:] = texture(3)[:, W // 2 + 5:]
    fl = vertex_flow([cam], [img], [after], v, f)
    right = fl.pixel[:, 0] > W // 2 + 15
    left = fl.pixel[:, 0] < W // 2 - 15
    assert left.sum() > 50
    assert np.median(fl.confidence[left]) > 0.8
    # rows that survive on the right have low confidence on the whole (most are dropped)
    kept_right = right.sum()
    total_right = np.sum(cam.project(v)[:, 0] > W // 2 + 15)
    assert kept_right < 0.5 * total_right or np.median(fl.confidence[right]) < 0.3


def test_bad_input_names_the_camera_and_parameter():
    cam = down_camera("side")
    v, f = square(0.25, 0.0)
    img = texture()
    with pytest.raises(ValueError, match="one image per camera"):
        vertex_flow([cam], [img, img], [img], v, f)
    with pytest.raises(ValueError, match="'side'"):
        vertex_flow([cam], [img[:100]], [img[:100]], v, f)
    with pytest.raises(ValueError, match="method"):
        vertex_flow([cam], [img], [img], v, f, method="slow")
    with pytest.raises(ValueError, match="masks1"):
        vertex_flow([cam], [img], [img], v, f, masks0=[np.ones((H, W), bool)])
    with pytest.raises(ValueError, match="'side'"):
        vertex_flow([cam], [img], [img], v, f, masks0=[np.ones((H, W))], masks1=[np.ones((H, W))])
    with pytest.raises(ValueError, match="image0"):
        dense_flow(img.astype(np.float32), img)


def test_point_tracks_follow_the_content_and_resume_exactly():
    """Tracks carry their point through a 3-frame shift (absolute targets), restart when the
    chain breaks, and round-trip through the saved arrays."""
    cam = down_camera()
    v, f = square(0.25, 0.0)
    base = texture(4)
    frames = {t: shifted(base, 1.5 * t, -1.0 * t) for t in range(4)}
    src = FlowAnchorSource([cam], f, len(v), images=lambda t: [frames[t]])
    origin = v.copy()
    assert src.rows(0, None, v, origin) is None and not src.tracks.age.any()
    r1 = src.rows(1, 0, v, origin)
    # the mesh does not move (v passed again): the targets still move with the image content,
    # 1.5 px, -1 px per frame, from where each track started (not from the mesh's projection)
    r2 = src.rows(2, 1, v, origin)
    assert len(r1["vertex"]) > 200 and len(r2["vertex"]) > 200
    common = np.intersect1d(r1["vertex"], r2["vertex"])
    t2 = r2["target"][np.searchsorted(r2["vertex"], common)]
    assert np.median(np.linalg.norm(t2 - [3.0, -2.0], axis=1)) < 0.15  # pixels, 2 frames
    assert src.tracks.age.max() == 2
    # resume: a fresh source loaded with the saved arrays continues identically
    saved = src.to_arrays()
    other = FlowAnchorSource([cam], f, len(v), images=lambda t: [frames[t]])
    other.load_arrays(saved)
    a, b = src.rows(3, 2, v, origin), other.rows(3, 2, v, origin)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    # a broken chain (frame 3 -> 1, or no good previous frame) restarts the tracks
    assert src.rows(1, 3, v, origin) is None and not src.tracks.age.any()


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


def test_template_tracks_do_not_accumulate_the_per_frame_error():
    """A sharp print (blobs under a pixel) moving a quarter pixel a frame along both axes, each
    frame integrated over the pixels as a camera does (box filter of a 4x finer image).
    Frame-to-frame Lucas-Kanade errs a little at every sub-pixel step, and chained over 12
    frames (max_age 1) the errors add up; tracks matched against their first frame carry one
    match's error."""
    cam = down_camera()
    v, f = square(0.25, 0.0)
    s = 4
    fine = cv2.GaussianBlur(np.random.default_rng(0).random((H * s + 64, W * s + 64)).astype(np.float32),
                            (0, 0), 0.7 * s)
    fine = (fine - fine.min()) / (fine.max() - fine.min())

    def frame(t):  # the content moved by (t / 4, t / 4) px
        crop = fine[32 - t:32 - t + H * s, 32 - t:32 - t + W * s]
        g = (255 * crop.reshape(H, s, W, s).mean(axis=(1, 3))).round().astype(np.uint8)
        return np.repeat(g[:, :, None], 3, axis=2)

    frames = [frame(t) for t in range(13)]
    err = {}
    for max_age in (1, 12):
        tracks = PointTracks(1, len(v), max_age=max_age)
        for t in range(1, 13):
            fl = tracks.step([cam], [frames[t - 1]], [frames[t]], v, f)
        assert len(fl) > 200 and tracks.age.max() == 12
        err[max_age] = np.linalg.norm(fl.pixel + fl.flow - (cam.project(v[fl.vertex]) + 3.0), axis=1)
    # measured: 0.04 px chained, 0.001 px from the template (the chain is the control)
    assert np.median(err[1]) > 0.02
    assert np.median(err[12]) < 0.01


def test_template_is_renewed_after_max_age_frames():
    cam = down_camera()
    v, f = square(0.25, 0.0)
    base = texture(6)
    frames = [shifted(base, 0.5 * t, 0.0) for t in range(6)]
    tracks = PointTracks(1, len(v), max_age=2)
    ages = []
    for t in range(1, 6):
        fl = tracks.step([cam], [frames[t - 1]], [frames[t]], v, f)
        ages.append(int(tracks.template_age[0, fl.vertex].max()))
    assert ages == [1, 2, 1, 2, 1]
    err = np.linalg.norm(fl.pixel + fl.flow - (cam.project(v[fl.vertex]) + [2.5, 0.0]), axis=1)
    assert np.median(err) < 0.1  # pixels after 5 frames, through two renewals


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
