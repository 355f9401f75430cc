"""Per-vertex colour from the videos (recon/colour.py): analytic visibility cases, and the
dancer rendered by data_synth compared with the renderer's own texture and shading."""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.recon import colour as col
from mvtrack.recon.raster import Fragments

from tests.conftest import make_camera, sphere


def test_weighted_median_known_values():
    x = np.array([[[1.0], [2.0], [10.0]], [[1.0], [2.0], [10.0]], [[5.0], [0.0], [7.0]]])
    w = np.array([[1.0, 1.0, 1.0], [0.1, 0.1, 5.0], [0.0, 0.0, 0.0]])
    m = col.weighted_median(x, w)
    assert m[0, 0] == 2.0  # plain median
    assert m[1, 0] == 10.0  # the heavy sample wins
    assert np.isnan(m[2, 0])  # no weight: undefined, not 0


def test_weighted_median_per_channel_independent():
    x = np.array([[[0.0, 9.0], [1.0, 8.0], [2.0, 7.0]]])
    m = col.weighted_median(x, np.ones((1, 3)))
    assert m.tolist() == [[1.0, 8.0]]


def test_occluded_and_back_facing_vertices_get_no_weight():
    cam = make_camera((3.0, 0.0, 1.0), target=(0.0, 0.0, 1.0), width=320, height=240, f=300.0)
    near_v, near_f = sphere(radius=0.3, center=(1.0, 0.0, 1.0), subdivisions=3)
    far_v, far_f = sphere(radius=0.3, center=(-1.0, 0.0, 1.0), subdivisions=3)
    v = np.concatenate([near_v, far_v])
    f = np.concatenate([near_f, far_f + len(near_v)])
    img = np.full((240, 320, 3), 200, np.uint8)
    s = col.view_samples(cam, img, v, f)
    near = np.arange(len(v)) < len(near_v)
    to_cam = cam.center - v
    normal = np.concatenate([near_v - (1.0, 0.0, 1.0), far_v - (-1.0, 0.0, 1.0)]) / 0.3
    cos = np.einsum("ij,ij->i", normal, to_cam) / np.linalg.norm(to_cam, axis=1)
    # the far sphere (radius 0.3 at 4 m) hides entirely behind the near one (0.3 at 2 m)
    assert np.all(s.weight[~near] == 0)
    # the near sphere: weight = cos of the viewing angle on the visible cap, 0 on the back
    front = near & (cos > 0.3)
    assert np.all(s.weight[front] > 0) and np.all(s.weight[near & (cos < 0)] == 0)
    # weight is the cosine (vertex normals of a level-3 sphere are within 2 degrees of radial)
    assert np.abs(s.weight[front] - cos[front]).max() < 0.03
    assert np.allclose(s.colour[front], 200 / 255, atol=1e-6)


def test_input_mask_limits_the_samples():
    cam = make_camera((3.0, 0.0, 1.0), target=(0.0, 0.0, 1.0), width=320, height=240, f=300.0)
    v, f = sphere(radius=0.3, center=(0.0, 0.0, 1.0), subdivisions=3)
    img = np.full((240, 320, 3), 200, np.uint8)
    mask = np.zeros((240, 320), bool)
    mask[:, :160] = True  # only the left half of the image was segmented as the subject
    s = col.view_samples(cam, img, v, f, mask=mask)
    u = cam.project(v)[:, 0]
    assert np.all(s.weight[u > 159] == 0) and np.any(s.weight[u < 157] > 0)


def test_fill_unseen_takes_neighbours():
    v, f = sphere(subdivisions=2)
    c = np.tile([0.2, 0.4, 0.6], (len(v), 1))
    c[v[:, 2] > 1.3] = np.nan  # the top cap unseen
    out = col.fill_unseen(c, f)
    assert np.all(np.isfinite(out)) and np.allclose(out, [0.2, 0.4, 0.6])


def test_srgb_to_linear_reference_points():
    lin = col.srgb_to_linear(np.array([0.0, 0.04045, 0.5, 1.0]))
    assert lin[0] == 0 and lin[3] == pytest.approx(1.0)
    assert lin[1] == pytest.approx(0.04045 / 12.92) and lin[2] == pytest.approx(0.21404, abs=1e-5)


# ---------------------------------------------------------------- synthetic dancer
@pytest.fixture(scope="module")
def dancer():
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene

    truth = make_scene("dancer", n_frames=3, seed=0)
    rig = ring_rig(8, width=320, height=240, volume=truth.volume)
    return truth, rig


def _renderer_colour(truth, cam, t):
    """What the renderer paints at each vertex in ``cam``: texture x shading, by its own code.

    ``shade_objects`` evaluated on a 1 x V fragment image whose pixel i lies exactly on vertex i
    (barycentric one-hot in a face that contains it).
    """
    from mvtrack.data_synth.render import Light, shade_objects

    F, V = truth.faces, truth.vertices.shape[1]
    face_of = np.zeros(V, np.int64)
    slot = np.zeros(V, np.int64)
    for k in range(3):
        face_of[F[:, k]] = np.arange(len(F))
        slot[F[:, k]] = k
    bary = np.zeros((1, V, 3))
    bary[0, np.arange(V), slot] = 1.0
    frags = Fragments(face_of[None], np.ones((1, V)), bary)
    rgb = shade_objects(cam, frags, truth.vertices[t], F, truth.vertices[0], truth.object_id,
                        light=Light(), bodies=truth.bodies, seed=0)
    return np.clip(rgb, 0.0, 1.0)  # the renderer clips when it writes uint8


def _render(truth, rig, t):
    from mvtrack.data_synth.render import render_view

    return [render_view(cam, truth.vertices[t], truth.faces, truth.vertices[0], truth.object_id,
                        np.full((cam.height, cam.width, 3), 90, np.uint8), bodies=truth.bodies, seed=0)[0]
            for cam in rig]


def test_dancer_colour_matches_renderer_texture(dancer):
    """Colour units are 8-bit sRGB levels (0-255). The renderer shades each face flatly and its
    texture has 3 cm noise cells and 11 cm stripes, while a 320x240 pixel covers about 1.5 cm
    here: a sample half a pixel off the vertex differs by a few levels, more across a shading
    edge. So: median error <= 4 levels, 90th percentile <= 16 over the seen vertices. The
    control (median over every camera the vertex projects into, no z-buffer or angle test)
    lands on arms in front of the torso and on grazing rims: it must be at least 2.5x worse."""
    truth, rig = dancer
    expected_frames, weights, ours = [], [], []
    for t in range(3):
        images = _render(truth, rig, t)
        v, f = truth.vertices[t], truth.faces
        fc = col.frame_colour(rig, images, v, f)
        w = np.stack([col.view_samples(c, im, v, f).weight for c, im in zip(rig, images)], axis=1)
        expected = col.weighted_median(np.stack([_renderer_colour(truth, c, t) for c in rig], axis=1), w)
        assert fc.seen.mean() > 0.9  # 8 cameras on a ring see >90% of the body
        err = 255 * np.abs(fc.colour[fc.seen] - expected[fc.seen]).max(axis=1)
        assert np.median(err) <= 4.0 and np.percentile(err, 90) <= 16.0, np.percentile(err, [50, 90])
        naive_c = np.zeros((v.shape[0], len(rig), 3))
        naive_w = np.zeros((v.shape[0], len(rig)))
        for i, (cam, im) in enumerate(zip(rig, images)):
            uv = cam.project(v)
            ok = cam.in_image(uv)
            p = np.rint(uv[ok]).astype(np.int64)
            naive_c[ok, i] = im[p[:, 1], p[:, 0]] / 255.0
            naive_w[ok, i] = 1.0
        naive = col.weighted_median(naive_c, naive_w)
        naive_err = 255 * np.abs(naive[fc.seen] - expected[fc.seen]).max(axis=1)
        assert np.median(naive_err) >= 2.5 * np.median(err), (np.median(naive_err), np.median(err))
        expected_frames.append(expected)
        weights.append(fc.weight)
        ours.append(fc)
    seq = col.sequence_colour(ours, truth.faces)
    # the texture moves with the surface, so the static colour is the frames' common colour
    exp_static = col.static_colour(np.stack(expected_frames), np.stack(weights))
    seen = np.isfinite(exp_static).all(axis=1)
    err = 255 * np.abs(seq.albedo[seen] - exp_static[seen]).max(axis=1)
    assert np.median(err) <= 4.0 and np.percentile(err, 90) <= 16.0
    assert seq.colours.shape == (3, truth.vertices.shape[1], 3) and np.all(np.isfinite(seq.colours))
    assert np.all(np.isfinite(seq.albedo))
