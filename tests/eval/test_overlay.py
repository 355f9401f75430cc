import cv2
import numpy as np
import pytest
from mvtrack.eval.overlay import (
    FN_RGB,
    FP_RGB,
    OUTLINE_RGB,
    OverlayVideo,
    contact_sheet,
    crop_box,
    draw_caption,
    overlay_frame,
)
from mvtrack.eval.silhouette import compare_masks
from mvtrack.recon.raster import silhouette

from tests.conftest import make_camera, sphere


@pytest.fixture(scope="module")
def shifted():
    cam = make_camera((3.0, 0.0, 1.0), name="cam00", width=160, height=120, f=150.0, dist=(-0.2, 0.04, 0, 0, 0))
    v, f = sphere(0.4, center=(0.0, 0.0, 1.0), subdivisions=3)
    observed = silhouette(cam, v + [0.0, 0.08, 0.0], f)  # 8 cm sideways: ~4 px at this zoom
    image = np.full((120, 160, 3), 50, np.uint8)
    return cam, v, f, observed, image


def test_overlay_colours_false_positives_and_negatives(shifted):
    cam, v, f, observed, image = shifted
    out, score, rendered_out = overlay_frame(cam, v, f, observed, image=image, wireframe=False)
    rendered = silhouette(cam, v, f)
    np.testing.assert_array_equal(rendered_out, rendered)
    assert score == compare_masks(rendered, observed)  # same numbers as the metric
    fp, fn = rendered & ~observed, observed & ~rendered
    assert fp.sum() > 100 and fn.sum() > 100
    # disagreements are painted last with an 80% tint over whatever lies below (frame or outline)
    for sel, rgb in ((fp, FP_RGB), (fn, FN_RGB)):
        px = out[sel].astype(float)
        assert np.all(px >= 0.8 * np.array(rgb) - 1) and np.all(px <= 0.8 * np.array(rgb) + 0.2 * 255 + 1)
        # away from the outline the frame below is the 50 grey
        assert np.mean(np.all(np.abs(px - (0.8 * np.array(rgb) + 10)) <= 1, axis=1)) > 0.3
    # pixels far from the silhouettes keep the input frame
    far = cv2.dilate((rendered | observed).astype(np.uint8), np.ones((7, 7), np.uint8)) == 0
    assert np.all(out[far] == 50)
    # the rendered outline is drawn
    assert np.count_nonzero(np.all(np.abs(out.astype(int) - OUTLINE_RGB) < 40, axis=2)) > 50
    # geometry, not the rasteriser: the input is the sphere moved 8 cm along world +y; seen
    # from +x looking at -x with z up, image right (+u) is world +y. So the false negatives
    # (input only) lie on the +u side of the rendered disk and the false positives on its -u side
    uc = np.nonzero(rendered)[1].mean()
    assert np.nonzero(fn)[1].mean() > uc + 5 and np.nonzero(fp)[1].mean() < uc - 5


def test_wireframe_marks_the_inside_only(shifted):
    cam, v, f, observed, image = shifted
    plain, *_ = overlay_frame(cam, v, f, observed, image=image, wireframe=False)
    wired, *_ = overlay_frame(cam, v, f, observed, image=image, wireframe=True)
    rendered = silhouette(cam, v, f)
    inner = cv2.erode(rendered.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    changed = np.any(plain != wired, axis=2)
    assert changed[inner].mean() > 0.2  # the edges of an icosphere seen at ~45 px radius
    outside = cv2.dilate(rendered.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    assert not changed[outside].any()


def test_overlay_without_image_draws_on_the_mask(shifted):
    cam, v, f, observed, _ = shifted
    out, _, rendered = overlay_frame(cam, v, f, observed, wireframe=False)
    assert out.shape == (120, 160, 3) and out.dtype == np.uint8
    k = np.ones((7, 7), np.uint8)
    # the input silhouette in light grey (110), the rest dark (35), away from outline and tints
    far = cv2.dilate((rendered | observed).astype(np.uint8), k) == 0
    core = cv2.erode((rendered & observed).astype(np.uint8), k) > 0
    assert far.sum() > 1000 and core.sum() > 500
    assert np.all(out[far] == 35) and np.all(out[core] == 110)
    # the disagreements tinted over those greys (false negatives over 110, false positives over
    # 35) where the outline drawn along the rendered edge does not lie below them
    fp, fn = rendered & ~observed, observed & ~rendered
    tint = 0.8
    for sel, rgb, grey in ((fp, FP_RGB, 35), (fn, FN_RGB, 110)):
        want = (tint * np.array(rgb) + (1 - tint) * grey).astype(np.uint8)
        assert np.mean(np.all(np.abs(out[sel].astype(int) - want) <= 1, axis=1)) > 0.3


def test_video_round_trip_and_atomicity(tmp_path, shifted):
    cam, v, f, observed, image = shifted
    frame, *_ = overlay_frame(cam, v, f, observed, image=image)
    frame = draw_caption(frame, "cam00 frame 0")
    for fmt in ("mp4", "webm"):
        path = tmp_path / f"a.{fmt}"
        with OverlayVideo(path, fps=10, size=(160, 120), fmt=fmt) as w:
            for _ in range(4):
                w.write(frame)
        cap = cv2.VideoCapture(str(path))
        n = 0
        while cap.read()[0]:
            n += 1
        assert n == 4
    with pytest.raises(RuntimeError):
        with OverlayVideo(tmp_path / "b.mp4", fps=10, size=(160, 120), fmt="mp4") as w:
            w.write(frame)
            raise RuntimeError("killed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4", "a.webm"]  # no temp left


def test_contact_sheet_layout():
    # tiles of known flat colours: where each lands is the layout (row = camera, column = frame)
    value = {("a", 0): 60, ("a", 5): 120, ("b", 5): 200}  # ("b", 0) missing
    tiles = {k: np.full((60, 80, 3), g, np.uint8) for k, g in value.items()}
    sheet = contact_sheet(tiles, ["a", "b"], [0, 5], width=120, notes={("a", 5): "1.0%"})
    th, left, top, gap = 90, 90, 28, 4  # 60x80 scaled to width 120; the sheet's margins
    assert sheet.shape == (top + 2 * (th + gap), left + 2 * (120 + gap), 3)

    def tile(row, col):
        y, x = top + row * (th + gap), left + col * (120 + gap)
        return sheet[y:y + th, x:x + 120]

    assert np.all(tile(0, 0) == 60) and np.all(tile(1, 1) == 200)
    assert np.all(tile(1, 0) == 24)  # a missing pair stays the sheet's dark background
    noted = tile(0, 1)
    assert np.any(noted[-20:, :60] != 120) and np.all(noted[:60] == 120)  # the note, bottom left only
    with pytest.raises(ValueError, match="no overlay"):
        contact_sheet({}, ["a"], [0])


def test_crop_box_is_a_square_around_the_silhouettes():
    a = np.zeros((100, 200), bool)
    a[40:60, 50:70] = True  # 20 x 20
    b = np.zeros((100, 200), bool)
    b[45:55, 90:100] = True  # the union spans u 50..99, v 40..59
    u0, v0, u1, v1 = crop_box([a, b], margin=0.1)
    assert u1 - u0 == v1 - v0 == 60  # longest side 50 plus 10% margin each side
    assert u0 <= 50 and u1 >= 100 and v0 <= 40 and v1 >= 60
    # clipped to the image, and the whole image without any silhouette
    edge = np.zeros((100, 200), bool)
    edge[0:90, 0:10] = True
    assert crop_box([edge]) == (0, 0, 100, 100)
    assert crop_box([np.zeros((100, 200), bool)]) == (0, 0, 200, 100)
