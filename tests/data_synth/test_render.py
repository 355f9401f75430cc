"""Rendering: exact silhouettes, occlusion, compositing over the clean plate."""

from __future__ import annotations

import numpy as np
from mvtrack.data_synth.render import background_plate, render_view, studio
from mvtrack.data_synth.shapes import icosphere
from mvtrack.recon.raster import silhouette

from tests.conftest import make_camera


def _two_spheres():
    v, f = icosphere(0.3, subdivisions=3)
    front = v + np.array([0.0, -0.5, 1.0])  # nearer to a camera on the -y side
    back = v + np.array([0.25, 0.5, 1.1])
    verts = np.concatenate([front, back])
    faces = np.concatenate([f, f + len(v)])
    oid = np.repeat(np.array([1, 2], np.int64), len(v))
    return verts, faces, oid, len(v), f


def test_sphere_behind_is_hidden_where_they_overlap():
    cam = make_camera((0.0, -4.0, 1.0), (0.0, 0.0, 1.0), width=160, height=120, f=200.0)
    verts, faces, oid, n, f1 = _two_spheres()
    plate = background_plate(cam)
    both, mask_both = render_view(cam, verts, faces, verts, oid, plate)
    front, mask_front = render_view(cam, verts[:n], f1, verts[:n], oid[:n], plate)
    back_only = silhouette(cam, verts[n:], f1)
    overlap = mask_front & back_only
    assert overlap.sum() > 200  # the test needs a real overlap (pixels)
    # where the front sphere covers the back one, the pixels are the front sphere's, exactly
    assert np.array_equal(both[mask_front], front[mask_front])
    # and the back sphere shows where it is alone (it differs from the front sphere's colour)
    alone = back_only & ~mask_front
    assert np.abs(both[alone].astype(int) - plate[alone].astype(int)).sum(axis=1).mean() > 20
    assert np.array_equal(mask_both, mask_front | back_only)


def test_mask_is_exact_silhouette_and_plate_untouched_outside():
    cam = make_camera((2.5, -2.5, 1.5), (0.0, 0.0, 1.0), width=160, height=120, f=180.0,
                      dist=(-0.1, 0.02, 0.0, 0.0, 0.0))
    verts, faces, oid, _, _ = _two_spheres()
    plate = background_plate(cam, seed=3)
    img, mask = render_view(cam, verts, faces, verts, oid, plate)
    assert np.array_equal(mask, silhouette(cam, verts, faces))
    assert np.array_equal(img[~mask], plate[~mask])


def test_studio_floor_and_wall_and_determinism():
    cam = make_camera((0.0, -4.0, 1.6), (0.0, 0.0, 1.0), width=160, height=120, f=150.0)
    plate, floor = studio(cam, seed=1)
    assert np.array_equal(plate, studio(cam, seed=1)[0])
    assert not np.array_equal(plate, studio(cam, seed=2)[0])
    # a floor point and a wall point project where the floor mask says floor / not floor
    uv_floor = np.rint(cam.project(np.array([[0.3, 0.5, 0.0]]))[0]).astype(int)
    uv_wall = np.rint(cam.project(np.array([[0.0, 6.0, 2.5]]))[0]).astype(int)
    assert floor[uv_floor[1], uv_floor[0]] and not floor[uv_wall[1], uv_wall[0]]
    # textured, not flat: the plate has contrast in both regions (std of grey > 5 levels)
    grey = plate.mean(axis=2)
    assert grey[floor].std() > 5 and grey[~floor].std() > 5
