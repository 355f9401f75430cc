import numpy as np
import pytest
from mvtrack.recon.raster import rasterize, silhouette

from tests.conftest import make_camera, sphere


def _sphere_cone_function(cam, center, radius):
    """g(u, v) >= 0 exactly where the pixel centre's ray meets the sphere (analytic conic)."""
    H, W = cam.height, cam.width
    vv, uu = np.mgrid[0:H, 0:W]
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    xy = cam.undistort_pixels(uv)
    d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    C = cam.R @ center + cam.t
    g = (d @ C) ** 2 - (d * d).sum(1) * (C @ C - radius**2)
    return g.reshape(H, W) / (C @ C)


@pytest.mark.parametrize("dist", [(0, 0, 0, 0, 0), (-0.3, 0.08, 0.001, -0.001, 0.0)])
def test_sphere_silhouette_matches_projected_conic(dist):
    cam = make_camera((2.2, 0.4, 1.3), dist=dist, width=320, height=240, f=280.0)
    center, radius = np.array([0.05, -0.02, 1.0]), 0.45
    v, f = sphere(radius, center, subdivisions=6)
    mask = silhouette(cam, v, f)
    g = _sphere_cone_function(cam, center, radius)
    gy, gx = np.gradient(g)
    dist_px = np.abs(g) / np.maximum(np.hypot(gx, gy), 1e-12)  # first-order distance to the conic
    wrong = mask != (g >= 0)
    assert mask.sum() > 5000
    # every disagreement lies within 1 px of the analytic boundary (pixel-centre sampling of an
    # inscribed polyhedron whose faces are < 0.1 px from the sphere at this subdivision)
    assert dist_px[wrong].max(initial=0.0) <= 1.0


def test_nearer_sphere_hides_farther_one():
    cam = make_camera((3.0, 0.0, 1.0), width=200, height=160, f=200.0)
    v1, f1 = sphere(0.3, (1.0, 0.0, 1.0))  # nearer the camera
    v2, f2 = sphere(0.3, (-1.0, 0.1, 1.0))  # behind, overlapping in the image
    v = np.concatenate([v1, v2])
    f = np.concatenate([f1, f2 + len(v1)])
    fr = rasterize(cam, v, f)
    m1, m2 = silhouette(cam, v1, f1), silhouette(cam, v2, f2)
    overlap = m1 & m2
    assert overlap.sum() > 100
    assert np.all(fr.face[overlap] < len(f1))  # the near sphere wins wherever both cover
    only_far = m2 & ~m1
    assert np.all(fr.face[only_far] >= len(f1))
    assert np.array_equal(fr.mask, m1 | m2)
    # depth: the near sphere's front point is 3 - 1 - 0.3 = 1.7 m away (1 mm polygon tolerance)
    assert fr.depth[overlap].min() == pytest.approx(1.7, abs=1e-3)


def test_barycentrics_reconstruct_surface_points():
    cam = make_camera((2.0, 1.0, 1.5), width=160, height=120, f=150.0)
    v, f = sphere(0.5, (0, 0, 1.0), subdivisions=3)
    fr = rasterize(cam, v, f)
    sel = fr.mask
    pts = (fr.bary[sel][:, :, None] * v[f[fr.face[sel]]]).sum(1)
    uv = cam.project(pts)
    vv, uu = np.nonzero(sel)
    # perspective-correct barycentrics put the 3D point on the pixel centre's ray
    assert np.abs(uv - np.stack([uu, vv], 1)).max() < 1e-6
    assert np.allclose(fr.bary[sel].sum(1), 1.0)


def test_points_behind_camera_are_not_drawn():
    cam = make_camera((3.0, 0.0, 1.0))
    v, f = sphere(0.4, (5.0, 0.0, 1.0))  # behind the camera
    assert not silhouette(cam, v, f).any()


def test_bad_faces_rejected(cam):
    v, f = sphere()
    with pytest.raises(ValueError, match="faces: indices must lie"):
        silhouette(cam, v, f + len(v))
