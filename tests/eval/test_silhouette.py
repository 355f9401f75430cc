import numpy as np
import pytest
from mvtrack.eval.silhouette import SilhouetteTable, compare_masks, frame_scores
from mvtrack.recon.raster import silhouette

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


def test_truth_against_its_own_exact_masks_is_below_half_a_percent():
    # the input masks are the exact silhouettes of the same mesh (distortion in half the
    # cameras): the only possible difference is rasterisation, so 0.5% is generous
    cams = _ring()
    v, f = sphere(0.4, center=(0.1, -0.05, 1.0), subdivisions=3)
    masks = [silhouette(c, v, f) for c in cams]
    scores = frame_scores(cams, v, f, masks)
    assert all(s.input_px > 1000 for s in scores)  # the subject is well inside every view
    assert max(s.error for s in scores) <= 0.005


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
    v, f = sphere(0.4, center=(0.0, 0.0, 1.0), subdivisions=3)
    masks = [silhouette(c, v, f) for c in cams]
    direction = np.array([1.0, 0.5, 0.3]) / np.linalg.norm([1.0, 0.5, 0.3])
    shifts = [0.0, 0.01, 0.02, 0.04, 0.08, 0.16]  # metres
    errors = np.array([[s.error for s in frame_scores(cams, v + d * direction, f, masks)] for d in shifts])
    assert errors[0].max() == 0.0
    # every camera sees a non-decreasing error, the mean over cameras grows strictly
    assert np.all(np.diff(errors, axis=0) >= 0)
    assert np.all(np.diff(errors.mean(axis=1)) > 0)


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


def test_dancer_against_its_own_masks_through_png_files(tmp_path):
    # the synthetic dancer (5k vertices, arms and legs thinner than a few pixels at this size)
    # against its exact masks stored as PNG and read back: rasterisation and file I/O only
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.recon.fileio import read_mask, write_png

    truth = make_scene("dancer", n_frames=2)
    cams = _ring(n=4, size=(200, 150), f=150.0)
    for t in range(truth.n_frames):
        masks = []
        for c in cams:
            path = tmp_path / f"{c.name}_{t}.png"
            write_png(path, silhouette(c, truth.vertices[t], truth.faces))
            masks.append(read_mask(path, shape=(c.height, c.width)))
        scores = frame_scores(cams, truth.vertices[t], truth.faces, masks)
        assert all(s.input_px > 500 for s in scores)
        assert max(s.error for s in scores) <= 0.005
