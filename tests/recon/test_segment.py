import cv2
import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.config import SegmentationConfig
from mvtrack.recon.scene import Scene
from mvtrack.recon.segment import PlateModel, Segmenter, clean_mask, plate_foreground, refit_plate

from tests.recon.rigs import box, masks_of, plate_texture, ring, sphere, write_scene

LIGHT = np.array([0.5, 0.3, -1.0])  # direction of the light: shadows fall along it onto z = 0


def _shadow_mesh(v, f):
    """The object's shadow on the floor: vertices pushed along LIGHT down to z = 0."""
    s = v - LIGHT * (v[:, 2:3] / LIGHT[2])
    s[:, 2] = 0.001
    return s, f


def _render(cams, v, f, plates, rng):
    """Colour frames: textured subject over the plate, floor shadow darkened to 55%, noise."""
    subj = masks_of(cams, v, f)
    shadow = [m & ~s for m, s in zip(masks_of(cams, *_shadow_mesh(v, f)), subj, strict=True)]
    frames = []
    for c, cam in enumerate(cams):
        img = plates[c].astype(np.float64)
        img[shadow[c]] *= 0.55
        tex = plate_texture(cam.height, cam.width, seed=100 + c)[..., :1] / 255.0
        subject = np.array([170.0, 60.0, 90.0]) * (0.6 + 0.6 * tex)
        img[subj[c]] = subject[subj[c]]
        img += rng.normal(0, 2.0, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return frames, subj, shadow


@pytest.fixture(scope="module")
def shadowed(tmp_path_factory):
    """Three cameras, two frames of a moving sphere with a floor shadow, clean plates as videos."""
    rng = np.random.default_rng(0)
    cams = ring(3, 320, 240, z=1.2, target=(0, 0, 0.4))
    plates = [plate_texture(240, 320, seed=c) for c in range(3)]
    colour, gt, shadows = [], [], []
    for t in range(2):
        v, f = sphere(center=(0.1 * t, 0.0, 0.55), radius=0.3)
        frames, subj, shadow = _render(cams, v, f, plates, rng)
        colour.append(frames)
        gt.append(subj)
        shadows.append(shadow)
    noisy_plates = [
        np.stack(
            [np.clip(p + rng.normal(0, 2.0, p.shape), 0, 255).astype(np.uint8) for _ in range(6)]
        )
        for p in plates
    ]
    root = write_scene(
        tmp_path_factory.mktemp("shadowed"),
        cams,
        gt,
        colour=colour,
        videos=True,
        background=noisy_plates,
        gt_masks=True,
    )
    return root, gt, shadows


def _f1(pred, truth):
    tp = np.count_nonzero(pred & truth)
    return 2 * tp / (np.count_nonzero(pred) + np.count_nonzero(truth))


@pytest.mark.parametrize("method,min_f1", [("plate", 0.97), ("mog2", 0.96)])
def test_segmentation_of_shadowed_subject_from_videos_and_plates(shadowed, method, min_f1):
    root, gt, shadows = shadowed
    scene = Scene.open(root)
    seg = Segmenter(scene, SegmentationConfig(method=method))
    for t in range(2):
        for c, cam in enumerate(scene.cameras):
            mask = seg.mask(cam.name, t)
            assert np.array_equal(scene.gt_mask(cam.name, t), gt[t][c])
            # mp4v compression bleeds the subject's colour about a pixel past its contour: on a
            # 34-px-radius disc that ring is ~6% of the area, about a third of it crosses the
            # threshold (plate F1 0.984-0.991 measured; MOG2's frozen mixture 0.974-0.985)
            assert _f1(mask, gt[t][c]) >= min_f1, (method, t, cam.name)
            assert shadows[t][c].sum() > 300  # a real shadow in every view
            # the shadow region is background, but for the pixel or two along the subject's edge
            assert np.count_nonzero(mask & shadows[t][c]) < 0.03 * shadows[t][c].sum()


def test_shadow_rejection_is_what_removes_the_shadow(shadowed):
    root, gt, shadows = shadowed
    scene = Scene.open(root)
    model = PlateModel.from_frames(scene.background("cam00"))
    image = scene.frame("cam00", 0)
    fg, shadow = plate_foreground(image, model, SegmentationConfig())
    no_rejection = SegmentationConfig(shadow_chroma=0.0)
    fg_all, _ = plate_foreground(image, model, no_rejection)
    # without the ratio test most of the shadow is foreground; with it, almost none
    assert np.count_nonzero(fg_all & shadows[0][0]) > 0.8 * shadows[0][0].sum()
    assert np.count_nonzero(shadow & shadows[0][0]) > 0.9 * shadows[0][0].sum()
    assert np.count_nonzero(fg & shadows[0][0]) < 0.05 * shadows[0][0].sum()


def test_clean_mask_fills_small_holes_and_drops_small_blobs():
    m = np.zeros((100, 100), bool)
    m[20:80, 20:80] = True
    m[40:45, 40:45] = False  # small hole: filled
    m[25:50, 55:75] = False  # large hole (500 px): kept
    m[90:93, 5:8] = True  # speck: removed
    out = clean_mask(
        m, SegmentationConfig(open_radius=0, close_radius=0, max_hole_area=100, min_blob_area=20)
    )
    assert out[40:45, 40:45].all() and not out[30:45, 60:70].any() and not out[90:93, 5:8].any()
    assert out[20:80, 20:80].sum() == 3600 - 500


def test_given_masks_pass_through(tmp_path):
    cams = ring(2, 64, 48)
    v, f = sphere()
    masks = [masks_of(cams, v, f)]
    root = write_scene(tmp_path / "s", cams, masks, given_masks=True)
    scene = Scene.open(root)
    seg = Segmenter(scene, SegmentationConfig())  # auto -> given
    assert seg.method == "given"
    assert np.array_equal(seg.mask("cam01", 0), masks[0][1])
    with pytest.raises(InputError, match="background plates"):
        Segmenter(scene, SegmentationConfig(method="plate"))


def test_config_validation_names_the_parameter():
    with pytest.raises(ValueError, match="shadow_ratio"):
        SegmentationConfig(shadow_ratio=(0.9, 0.5))
    with pytest.raises(ValueError, match="method"):
        SegmentationConfig(method="grabcut")


def test_plate_model_statistics_are_the_per_pixel_mean_and_floored_deviation():
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 256, size=(7, 5, 6, 3), dtype=np.uint8)
    frames[:, 0, 0] = 128  # a pixel that never changes: deviation floored at min_std
    model = PlateModel.from_frames(frames, min_std=3.0)
    f = frames.astype(np.float64)
    # float32 storage of float64 sums: within 1e-4 grey levels of the exact statistics
    assert np.allclose(model.mean, f.mean(axis=0), atol=1e-4)
    assert np.allclose(model.std, np.maximum(f.std(axis=0), 3.0), atol=1e-4)
    assert np.all(model.std[0, 0] == 3.0)
    with pytest.raises(ValueError, match="plate frames"):
        PlateModel.from_frames(frames.astype(np.float32))


def test_refit_plate_takes_the_median_of_the_background_samples():
    """Per pixel: the median of the frames where it is background (a shadow in a minority of them
    does not move it), the deviation floored at the plate's; too few samples keep the plate."""
    plate = PlateModel(np.full((4, 4, 3), 100, np.float32), np.full((4, 4, 3), 3, np.float32))
    frames = np.full((5, 4, 4, 3), 130, np.uint8)  # the videos show 130 where the plate says 100
    frames[1, 0, 0] = 60  # a passing shadow in one of the five frames
    background = np.ones((5, 4, 4), bool)
    background[:3, 3, 3] = False  # pixel (3, 3): background in two frames only
    out = refit_plate(plate, frames, background)
    assert out.mean[0, 0, 0] == 130 and out.mean[1, 2, 0] == 130
    assert out.mean[3, 3, 0] == 100 and out.std[3, 3, 0] == 3  # too few samples: the plate's own
    assert np.all(out.std >= 3)


def test_plate_refit_removes_what_the_plate_gets_wrong(tmp_path):
    """Still plates that are not what the frames show of the empty scene (in two of the four
    cameras a band 40 grey levels brighter in every frame: a codec's stable error, a light that
    drifted) put it into those masks, more than the subject's area; refitted on the frames
    outside the reprojected hull, the masks lose it and keep the subject (both within 5% of the
    true silhouette area, a 2-pixel outline of the 50-px sphere is ~15%)."""
    rng = np.random.default_rng(1)
    cams = ring(4, 160, 120, z=1.2, target=(0, 0, 0.4))
    plates = [plate_texture(120, 160, seed=c) for c in range(4)]
    colour, gt = [], []
    for t in range(6):
        v, f = sphere(center=(0.25 * np.cos(t), 0.25 * np.sin(t), 0.5), radius=0.25)
        subj = masks_of(cams, v, f)
        frames = []
        for c in range(len(cams)):
            img = plates[c].astype(np.float64)
            if c < 2:  # what the still plates of two cameras do not show
                img[:, 0:30] += 40
            img[subj[c]] = (200, 40, 60)
            img += rng.normal(0, 2.0, img.shape)
            frames.append(np.clip(img, 0, 255).astype(np.uint8))
        colour.append(frames)
        gt.append(subj)
    root = write_scene(tmp_path, cams, gt, colour=colour, background=plates, gt_masks=True,
                       volume=((-0.7, -0.7, 0.0), (0.7, 0.7, 1.0)))
    scene = Scene.open(root)

    def errors(**changes):
        seg = Segmenter(scene, SegmentationConfig(method="plate", **changes))
        fn, fp = [], []
        for t in range(6):
            for c, cam in enumerate(cams):
                m, g = seg.mask(cam.name, t), gt[t][c]
                fn.append(np.count_nonzero(g & ~m) / g.sum())
                fp.append(np.count_nonzero(m & ~g) / g.sum())
        return 100 * np.mean(fn), 100 * np.mean(fp)

    fn0, fp0 = errors(plate_refit_frames=0)
    fn1, fp1 = errors()  # the default refits on min(8, 6) frames
    assert fp0 > 50  # the band: more false positives than the subject's area in two of four views
    assert fp1 < 5 and fn1 < 5


def test_plate_refit_does_not_learn_a_camouflaged_limb_as_background(tmp_path):
    """A limb the colour of the wall in two of eight views (7 grey levels off the plate per
    channel, 2.3 deviations: under ``color_threshold``, so the plate test misses it there) that
    holds still in every frame the refit samples: the exact hull of those masks carves it, and
    a refit from outside that hull would take its colour as the plate's (6.0 levels of shift at
    its pixels beyond the refit's 5-px footprint margin around the body, measured with the
    tolerance off). The refit's hull tolerates misses in a quarter of the views, so there the
    plate stays within 2 grey levels of the still plate, while a band the still plates do not
    show (40 levels brighter) is learned in the same views (within 3 levels of it)."""
    rng = np.random.default_rng(2)
    cams = ring(8, 160, 120, z=1.2, target=(0, 0, 0.4))
    plates = [plate_texture(120, 160, seed=c) for c in range(8)]
    body = masks_of(cams, *sphere(center=(0.0, 0.0, 0.5), radius=0.2))
    limb = masks_of(cams, *box(center=(0.4, 0.0, 0.55), extents=(0.45, 0.1, 0.1)))
    limb_only = [lm & ~b for lm, b in zip(limb, body, strict=True)]
    near_body = [cv2.dilate(b.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0 for b in body]
    # the two views that see most of the limb beside the body are the camouflaged ones
    hidden = sorted(np.argsort([-m.sum() for m in limb_only])[:2].tolist())
    band = np.zeros((120, 160), bool)
    band[:, :20] = True  # the left edge: away from the subject in every view
    assert not any((band & (b | lm)).any() for b, lm in zip(body, limb, strict=True))
    colour, gt = [], []
    for _ in range(6):
        frames = []
        for c in range(len(cams)):
            img = plates[c].astype(np.float64)
            img[band] += 40
            img[body[c] | limb[c]] = (200, 40, 60)
            if c in hidden:  # the limb drawn in the wall's own colour, slightly off
                img[limb_only[c]] = plates[c][limb_only[c]] + 7.0
            img += rng.normal(0, 2.0, img.shape)
            frames.append(np.clip(img, 0, 255).astype(np.uint8))
        colour.append(frames)
        gt.append([b | lm for b, lm in zip(body, limb, strict=True)])
    root = write_scene(tmp_path, cams, gt, colour=colour, background=plates, gt_masks=True,
                       volume=((-0.7, -0.7, 0.0), (0.7, 0.7, 1.0)))
    seg = Segmenter(Scene.open(root), SegmentationConfig(method="plate"))
    for c in hidden:
        m = seg.mask(cams[c].name, 0)  # refits on all six frames first
        assert np.count_nonzero(m & limb_only[c]) < 0.2 * limb_only[c].sum()  # the premise: missed
        model = seg._models[cams[c].name]
        far = limb_only[c] & ~near_body[c]  # beyond the body's grown footprint (5 px) in any case
        assert far.sum() > 100
        shift = model.mean[far] - plates[c][far].astype(np.float32)
        assert abs(float(shift.mean())) < 2.0, (c, float(shift.mean()))
        learned = model.mean[band] - plates[c][band].astype(np.float32)
        assert abs(float(learned.mean()) - 40.0) < 3.0, (c, float(learned.mean()))


def test_plate_refit_does_not_learn_a_moving_floor_shadow_as_plate(tmp_path):
    """The horse from the videos (docs/recon.md, the plate refit): the subject's cast shadow moves
    over the floor, so the pixels where a leg stands in frame 0 are, in the other sampled frames,
    background, lit in some and shadowed in others. The median and MAD of that mixture (here 3
    lit samples and 3 at 55%) put the mean between the two and the deviation near a third of
    the floor's brightness, and the leg of frame 0 passes as plate: the refit that sampled the
    shadowed pixels lost all of it (349 of 349 px in cam00, measured before the fix; the control
    below, ``refit_plate`` on those samples, loses more than half in every view). The refit
    takes no shadow-classified samples, so frame 0's leg misses what it misses without the
    refit (``plate_refit_frames=0``: 1-2 px) up to 5% of its area (its 1-px outline blurred by
    the noise is a third of a 7-px-wide leg; a few of those pixels may cross the threshold
    either way), and under 10% in all. The leg is dark green, not dimmed floor, so the shadow
    test itself does not take it."""
    rng = np.random.default_rng(4)
    cams = ring(4, 320, 240, z=1.2, target=(0, 0, 0.3))
    plates = [plate_texture(240, 320, seed=20 + c) for c in range(4)]
    leg_at = (0.25, 0.25)  # on a diagonal: no camera sees it in line with the other positions

    def subject(x, y):
        body = sphere(center=(x, y, 0.55), radius=0.15)
        leg = box(center=(x, y, 0.225), extents=(0.06, 0.06, 0.45))
        return masks_of(cams, *body), masks_of(cams, *leg)

    body0, leg0 = subject(*leg_at)
    spot = [cv2.dilate(lm.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0 for lm in leg0]
    # frames 1-6: the subject away on the other diagonal; the spot shadowed in frames 1, 3, 5
    positions = [leg_at] + [(-0.25 + 0.05 * np.cos(a), -0.25 + 0.05 * np.sin(a))
                            for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)]
    colour, gt = [], []
    for t, (x, y) in enumerate(positions):
        body, leg = subject(x, y)
        frames, truth = [], []
        for c in range(len(cams)):
            m = body[c] | leg[c]
            img = plates[c].astype(np.float64)
            if t % 2 == 1:
                assert not (m & spot[c]).any()  # the premise: the spot is background then
                img[spot[c]] *= 0.55
            img[body[c]] = (200, 40, 60)
            img[leg[c]] = (40, 110, 50)  # a dark green leg (not dimmed floor: no shadow)
            img += rng.normal(0, 2.0, img.shape)
            frames.append(np.clip(img, 0, 255).astype(np.uint8))
            truth.append(m)
        colour.append(frames)
        gt.append(truth)
    root = write_scene(tmp_path, cams, gt, colour=colour, background=plates, gt_masks=True,
                       volume=((-0.7, -0.7, 0.0), (0.7, 0.7, 1.0)))
    scene = Scene.open(root)
    plain = Segmenter(scene, SegmentationConfig(method="plate", plate_refit_frames=0))
    seg = Segmenter(scene, SegmentationConfig(method="plate"))  # refits on all seven frames
    cfg = SegmentationConfig(method="plate")
    for c, cam in enumerate(cams):
        leg_only = leg0[c] & ~body0[c]
        area = leg_only.sum()
        assert area > 150, (cam.name, area)
        miss0 = np.count_nonzero(leg_only & ~plain.mask(cam.name, 0))
        miss = np.count_nonzero(leg_only & ~seg.mask(cam.name, 0))
        assert miss < 0.1 * area and miss <= miss0 + 0.05 * area, (cam.name, miss0, miss, area)
        # control: the same samples with the shadowed ones kept learn the leg as plate
        plate = PlateModel.from_frames(scene.background(cam.name))
        images = np.stack([scene.frame(cam.name, t) for t in range(len(positions))])
        outside = np.stack([~cv2.dilate((g[c]).astype(np.uint8), np.ones((11, 11), np.uint8)).astype(bool)
                            for g in gt])
        with_shadow = refit_plate(plate, images, outside)
        lost = leg_only & ~clean_mask(plate_foreground(images[0], with_shadow, cfg)[0], cfg)
        assert np.count_nonzero(lost) > 0.5 * area, (cam.name, np.count_nonzero(lost), area)
