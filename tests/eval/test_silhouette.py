"""eval.silhouette against references that do not come from the rasteriser it scores with:
analytic sphere outlines (the rim circle projected through the lens model and filled by
OpenCV), and meshes filled triangle by triangle by OpenCV."""

import cv2
import numpy as np
import pytest
from mvtrack.eval.silhouette import SilhouetteTable, compare_masks, frame_scores

from tests.conftest import make_camera, sphere

DIST = (-0.25, 0.06, 0.001, -0.0015, 0.0)  # a strong barrel distortion, as wide lenses have


def _ring(n=4, dist=DIST, size=(160, 120), f=160.0):
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [
        make_camera(
            (2.5 * np.cos(a), 2.5 * np.sin(a), 1.4),
            name=f"cam{i:02d}",
            width=size[0],
            height=size[1],
            f=f,
            dist=dist if i % 2 else (0, 0, 0, 0, 0),
        )
        for i, a in enumerate(angles)
    ]


def test_compare_masks_counts_squares():
    # two 10x10 squares overlapping in a 10x5 strip: 50 px each side of the overlap
    r = np.zeros((40, 40), bool)
    o = np.zeros((40, 40), bool)
    r[10:20, 10:20] = True
    o[10:20, 15:25] = True
    s = compare_masks(r, o)
    assert (s.fp_px, s.fn_px, s.input_px, s.rendered_px) == (50, 50, 100, 100)
    assert s.error == pytest.approx(1.0)
    assert s.iou == pytest.approx(50 / 150)


def test_compare_masks_empty_input_is_undefined_not_zero():
    r = np.zeros((8, 8), bool)
    r[2, 2] = True
    s = compare_masks(r, np.zeros((8, 8), bool))
    assert np.isnan(s.error) and s.fp_px == 1 and s.iou == 0.0
    both_empty = compare_masks(np.zeros((8, 8), bool), np.zeros((8, 8), bool))
    assert np.isnan(both_empty.error) and both_empty.iou == 1.0


def test_compare_masks_rejects_mismatched_shape():
    with pytest.raises(ValueError, match="input mask"):
        compare_masks(np.zeros((8, 8), bool), np.zeros((8, 9), bool))


SHIFT = 4  # cv2.fillPoly fixed-point bits: 1/16 px vertex precision


def _fill(cam, polygons):
    """(H, W) bool: OpenCV's fill of pixel-coordinate polygons (a rasteriser that is not ours).
    OpenCV puts integer coordinates at pixel centres, as our convention does."""
    img = np.zeros((cam.height, cam.width), np.uint8)
    pts = [np.round(np.asarray(p) * (1 << SHIFT)).astype(np.int32) for p in polygons]
    cv2.fillPoly(img, pts, 1, lineType=cv2.LINE_8, shift=SHIFT)
    return img.astype(bool)


def _inside(cam, outline):
    """(H, W) bool: pixel centres inside a closed outline (matplotlib's exact point-in-polygon
    test, a code path independent of ours)."""
    from matplotlib.path import Path

    vv, uu = np.mgrid[0:cam.height, 0:cam.width]
    centres = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)
    return Path(outline).contains_points(centres).reshape(cam.height, cam.width)


def _sphere_outline(cam, centre, radius, n=720):
    """(n, 2) pixels of a sphere's outline: its rim circle (where the view rays graze it)
    through the camera's lens model. The distortion maps the image one to one, so the
    distorted outline is the outline of the distorted silhouette."""
    o = cam.center
    d = o - centre
    dist = np.linalg.norm(d)
    axis = d / dist
    c_rim = centre + (radius**2 / dist**2) * d
    r_rim = radius * np.sqrt(dist**2 - radius**2) / dist
    e1 = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)[:, None]
    return cam.project(c_rim + r_rim * (np.cos(a) * e1 + np.sin(a) * e2))


def _band_fraction(mask):
    """Pixels within one pixel of the mask's outline, as a fraction of the mask: where two
    correct rasterisations (pixel-centre rules, polygon vs circle) may disagree."""
    k = np.ones((3, 3), np.uint8)
    m = mask.astype(np.uint8)
    band = cv2.dilate(m, k) != cv2.erode(m, k)
    return band.sum() / mask.sum()


def test_sphere_against_its_analytic_outline_through_distorted_lenses():
    # the input masks: pixel centres inside the sphere's analytic outline (distortion in half
    # the cameras). The rendered icosphere is inscribed in the sphere (chord sag at 4
    # subdivisions: 0.2% of the radius, ~0.05 px here) and both test pixel centres, so they may
    # differ only at the pixels whose centres fall in that thin ring: bounded by a tenth of the
    # one-pixel outline band (0.3 px of ring width), and nearly all misses, not extras
    cams = _ring()
    centre, rho = np.array([0.1, -0.05, 1.0]), 0.4
    v, f = sphere(rho, center=tuple(centre), subdivisions=4)
    masks = [_inside(c, _sphere_outline(c, centre, rho)) for c in cams]
    for c, m, s in zip(cams, masks, frame_scores(cams, v, f, masks)):
        assert s.input_px > 1000  # the subject is well inside every view
        assert s.error <= 0.1 * _band_fraction(m), (c.name, s.error, _band_fraction(m))
        assert s.fp_px <= 2  # the inscribed polygon is smaller: misses, not extras


@pytest.mark.parametrize("r2_over_r", [0.8, 0.9, 1.1, 1.25])
def test_sphere_against_drawn_circle_gives_analytic_error(r2_over_r):
    # A camera looking at the sphere's centre sees a disk of radius r = f rho / sqrt(D^2 - rho^2).
    # The drawn input is a disk of radius r2 about the same centre, so
    # error = |r^2 - r2^2| / r2^2. Tolerance: counting pixel centres misplaces at most the
    # pixels in a half-pixel band along each circle, (pi r + pi r2) px, i.e. (r + r2) / r2^2 in
    # the ratio; the icosphere's polygon shrinks r by < 0.02 px at 5 subdivisions.
    f, D, rho = 400.0, 3.0, 0.4
    cam = make_camera((D, 0.0, 1.0), target=(0.0, 0.0, 1.0), width=201, height=201, f=f)
    v, faces = sphere(rho, center=(0.0, 0.0, 1.0), subdivisions=5)
    r = f * rho / np.sqrt(D**2 - rho**2)
    r2 = r2_over_r * r
    vv, uu = np.mgrid[0:201, 0:201]
    drawn = (uu - 100.0) ** 2 + (vv - 100.0) ** 2 <= r2**2
    (score,) = frame_scores([cam], v, faces, [drawn])
    expected = abs(r**2 - r2**2) / r2**2
    assert score.error == pytest.approx(expected, abs=(r + r2) / r2**2)
    # and it is the right kind of error: a bigger drawn circle is all false negatives
    if r2 > r:
        assert score.fp_px <= 2 * np.pi * r and score.fn_px > 0
    else:
        assert score.fn_px <= 2 * np.pi * r2 and score.fp_px > 0


def test_error_grows_with_translation():
    cams = _ring()
    centre, rho = np.array([0.0, 0.0, 1.0]), 0.4
    v, f = sphere(rho, center=tuple(centre), subdivisions=4)
    masks = [_inside(c, _sphere_outline(c, centre, rho)) for c in cams]
    direction = np.array([1.0, 0.5, 0.3]) / np.linalg.norm([1.0, 0.5, 0.3])
    shifts = [0.0, 0.02, 0.04, 0.08, 0.16]  # metres; 2 cm is ~1.3 px at this scale
    errors = np.array([[s.error for s in frame_scores(cams, v + d * direction, f, masks)] for d in shifts])
    assert errors[0].max() < 0.01  # the chord-sag ring alone (see the test above)
    # every camera sees a non-decreasing error (up to that ring), the mean grows strictly
    assert np.all(np.diff(errors, axis=0) >= -0.01)
    assert np.all(np.diff(errors.mean(axis=1)) > 0)
    # a shift by the sphere's whole radius leaves about a third of the disk uncovered or more
    assert errors[-1].mean() > 0.25


def test_table_summary_names_worst_pair_and_skips_undefined():
    from mvtrack.eval.silhouette import MaskScore

    def sc(e):
        return MaskScore(e, 1, 1, 0.5, 0 if np.isnan(e) else 10, 10)

    table = SilhouetteTable.from_scores([3, 4], ["a", "b"], [[sc(0.1), sc(0.3)], [sc(float("nan")), sc(0.2)]])
    s = table.summary(percentile=95.0)
    assert s["worst"] == {"frame": 3, "camera": "b", "error": 0.3}
    assert s["error"]["n"] == 3 and s["error"]["n_undefined"] == 1
    assert s["error"]["mean"] == pytest.approx(0.2)
    assert s["undefined"] == [{"frame": 4, "camera": "a"}]
    assert s["per_camera"]["b"]["worst_frame"] == 3
    assert s["per_frame_mean"] == pytest.approx([0.2, 0.2])
    assert len(list(table.rows())) == 4


def test_dancer_against_opencv_filled_triangles_through_png_files(tmp_path):
    # the synthetic dancer (5k vertices, arms and legs a few pixels thick at this size) against
    # masks made by another rasteriser, OpenCV filling every projected triangle, stored as PNG
    # and read back. Triangles here are ~1 px, so their straight edges follow the distorted
    # outline to well under a pixel: the two may disagree only in the one-pixel outline band,
    # never in a limb's interior or by a missing part
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.recon.fileio import read_mask, write_png

    truth = make_scene("dancer", n_frames=2)
    cams = _ring(n=4, size=(200, 150), f=150.0)
    k = np.ones((3, 3), np.uint8)
    for t in range(truth.n_frames):
        v = truth.vertices[t]
        masks = []
        for c in cams:
            path = tmp_path / f"{c.name}_{t}.png"
            write_png(path, _fill(c, list(c.project(v)[truth.faces])))
            masks.append(read_mask(path, shape=(c.height, c.width)))
        for c, m, s in zip(cams, masks, frame_scores(cams, v, truth.faces, masks)):
            assert s.input_px > 500
            assert s.error <= _band_fraction(m), (c.name, s.error)
            # every disagreeing pixel lies on the reference's outline band
            band = cv2.dilate(m.astype(np.uint8), k) != cv2.erode(m.astype(np.uint8), k)
            from mvtrack.recon.raster import silhouette  # only to locate the disagreeing pixels

            rendered = silhouette(c, v, truth.faces)
            assert not np.any((rendered ^ m) & ~band), c.name
