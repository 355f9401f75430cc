"""Point tracks (bench/point_tracks.py, the appearance anchors' source measured and left out) on
synthetic images with a known shift: kept because bench/bench_appearance.py compares them with
the product's synthesized rows.

Keyed tracks (``PointTracks.set_keys``): the tracker's mesh drifts along the surface (here: it
follows the image content at 60% of its speed). Unkeyed tracks end when the drift takes them
more than ``max_offset`` from the mesh's projection and are reborn there, so the drift becomes
part of their targets; keyed tracks are re-identified from the reference frame's image, so their
targets stay on the material point.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from mvtrack.recon.flow import projection_jacobian

from bench.point_tracks import PointTracks, dense_flow, vertex_flow
from tests.recon.test_flow import H, W, down_camera, shifted, square, texture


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


SPEED = 1.0  # px per frame: the content's motion
LAG = 0.4  # px per frame the mesh falls behind it (after 15 frames 6 px: within key_radius 8)
N = 16


def _world_shift_per_px(cam, v):
    """(3,) metres that move the projection of ``v`` by +1 px in u (the plane z = 0)."""
    j = projection_jacobian(cam, v[:1])[0][:, :2]  # d(u, v) / d(x, y)
    return np.append(np.linalg.solve(j, [1.0, 0.0]), 0.0)


def _run(keyed: bool):
    cam = down_camera()
    v, f = square(0.25, 0.0)
    base = texture(7)
    frames = [shifted(base, SPEED * t, 0.0) for t in range(N)]
    step = _world_shift_per_px(cam, v)
    mesh = [v + (SPEED - LAG) * t * step for t in range(N)]  # the drifting tracker
    tracks = PointTracks(1, len(v))
    if keyed:
        tracks.set_keys([cam], [frames[0]], v, f)
    for t in range(1, N):
        fl = tracks.step([cam], [frames[t - 1]], [frames[t]], mesh[t - 1], f)
    truth = cam.project(v[fl.vertex]) + [SPEED * (N - 1), 0.0]  # where the material point is
    return fl, np.linalg.norm(fl.pixel + fl.flow - truth, axis=1), tracks


def test_keyed_tracks_stay_on_the_material_point_while_the_mesh_drifts():
    fl_plain, err_plain, _ = _run(False)
    fl_key, err_key, tracks = _run(True)
    assert len(fl_plain) > 200 and len(fl_key) > 200
    # control: the unkeyed tracks were reborn at the drifted projection and carry the drift they
    # had then (measured: median 4.0 px)
    assert np.median(err_plain) > 3.0
    # keyed: one match from the reference frame's image (measured 0.001 px on this lossless
    # shift; 0.05 px is a quarter of the flow's median noise on the dancer's video)
    assert np.median(err_key) < 0.05
    assert tracks.keyed[0, fl_key.vertex].all()


def test_without_a_key_a_vertex_gets_no_track():
    """Vertices the reference frame did not see in a camera are never born at the projection."""
    cam = down_camera()
    v, f = square(0.25, 0.0)
    frames = [shifted(texture(8), 0.5 * t, 0.0) for t in range(3)]
    tracks = PointTracks(1, len(v))
    tracks.set_keys([cam], [frames[0]], v, f)
    tracks.key_points[0, : len(v) // 2] = np.nan  # as if unseen in the reference frame
    for t in range(1, 3):
        fl = tracks.step([cam], [frames[t - 1]], [frames[t]], v, f)
    assert len(fl) > 100 and fl.vertex.min() >= len(v) // 2
    assert not tracks.age[0, : len(v) // 2].any()


def test_bad_keys_are_refused():
    cam = down_camera()
    v, f = square(0.25, 0.0)
    tracks = PointTracks(1, len(v))
    with pytest.raises(ValueError, match="one per camera"):
        tracks.set_keys([cam], [], v, f)
    with pytest.raises(ValueError, match="key_radius"):
        PointTracks(1, len(v), key_radius=0.0)
