"""recon.auto: each data-chosen setting on analytic rigs whose right answer is known by construction."""

from types import SimpleNamespace

import numpy as np
import pytest
from mvtrack.recon.auto import (
    AUTO_OPTIONS,
    TOLERANCE_PX,
    choose_floor_z,
    choose_lookup_table,
    choose_recon_settings,
    choose_segmentation,
    choose_tolerance_px,
    probe_tolerance,
    world_up_from_cameras,
)
from mvtrack.recon.camera import Camera
from mvtrack.recon.config import CarvingConfig, SegmentationConfig
from mvtrack.recon.scene import Scene

from tests.conftest import make_camera
from tests.recon.rigs import masks_of, write_scene
from tests.recon.rigs import ring as rig_ring
from tests.recon.rigs import sphere as rig_sphere

IMPORTED = {"provenance": {"generator": "mvtrack import"}}
SYNTH = {"up": "z", "provenance": {"generator": "mvtrack synth"}}


def ring(dist=(0.0, 0.0, 0.0, 0.0, 0.0), height=1.5):
    """Four upright cameras 3 m from the z axis at ``height``, looking at (0, 0, 1): a z-up studio."""
    return [make_camera((3 * np.cos(a), 3 * np.sin(a), height), name=f"cam{i}", dist=dist)
            for i, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))]


def rotate_world(cams, Q):
    """The same rig in a world rotated by Q (x' = Q x): R' = R Q^T, t unchanged."""
    return [Camera(c.name, c.width, c.height, c.K, c.dist, c.R @ Q.T, c.t) for c in cams]


Z_TO_Y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # rotation about x by -90 deg: +z -> +y


def test_world_up_is_plus_z_for_upright_cameras_and_follows_a_rotated_world():
    assert np.allclose(world_up_from_cameras(ring()), [0, 0, 1], atol=0.3)  # they look 9 deg down
    assert world_up_from_cameras(ring())[2] > 0.95
    assert world_up_from_cameras(rotate_world(ring(), Z_TO_Y))[1] > 0.95


def test_floor_from_scene_json_or_from_the_calibration():
    assert choose_floor_z(ring(), {"up": "z"}).value == 0.0
    assert choose_floor_z(ring(), {}).value == 0.0  # z-up rig, every camera above z = 0
    y_up = choose_floor_z(rotate_world(ring(), Z_TO_Y), {})
    assert y_up.value is None and "closest axis y" in y_up.reason
    # cameras below the origin: the origin is not on the floor, no clip
    assert choose_floor_z(ring(height=-0.5), {}).value is None


def test_lookup_table_for_distorted_rigs_over_many_frames_within_memory():
    cfg = CarvingConfig(resolution=128)
    assert choose_lookup_table(ring(), 400, cfg).value is False  # no distortion
    distorted = ring(dist=(-0.42, 0.2, 0.0, 0.0, 0.0))
    assert choose_lookup_table(distorted, 400, cfg).value is True
    assert choose_lookup_table(distorted, 3, cfg).value is False  # one projection never pays off
    # 4 cameras x 512^3 x 4 bytes = 2 GiB: over the 1 GiB cap
    assert choose_lookup_table(distorted, 400, CarvingConfig(resolution=512)).value is False


def counts(missed_0, missed_1, outside_0, outside_1, silhouette=10_000):
    return {"silhouette": silhouette, "missed_0": missed_0, "missed_1": missed_1,
            "outside_0": outside_0, "outside_1": outside_1}


def test_tolerance_when_enough_of_what_it_changes_is_recovered_silhouette():
    # the dino's totals per 10k silhouette pixels (bench_auto_tolerance.json): 78 recovered, 95 added
    dino = choose_tolerance_px({"a": counts(132, 54, 17, 112)})
    assert dino.value == TOLERANCE_PX and "45% of what it changes" in dino.reason
    # the demo scene's (our segmentation keeps floor shadows no hull explains): 345 for 921 (27%)
    assert choose_tolerance_px({"a": counts(748, 403, 100, 1021)}).value == 0.0
    # the studio's: 87 recovered for 629 added (12%)
    assert choose_tolerance_px({"a": counts(194, 107, 21, 650)}).value == 0.0
    # summed over cameras: one camera's gain does not outweigh every other camera's rim
    one = {"a": counts(300, 0, 0, 300), **{k: counts(0, 0, 0, 300) for k in "bcd"}}
    assert choose_tolerance_px(one).value == 0.0  # 300 of 1500: 20%
    assert choose_tolerance_px({"a": counts(0, 0, 0, 0)}).value == 0.0
    assert choose_tolerance_px({}).value == 0.0


def turned(cam, right_px, down_px=0.0):
    """``cam`` turned about its own axes so that its image moves by (``right_px``, ``down_px``)."""
    a, b = np.arctan(right_px / cam.K[0, 0]), np.arctan(down_px / cam.K[1, 1])
    qy = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    qx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    q = qx @ qy
    return cam.replace(R=q @ cam.R, t=q @ cam.t)


VOLUME = ([-0.6, -0.6, 0.3], [0.6, 0.6, 1.3])
CARVING = CarvingConfig(resolution=64)  # 1.9 cm voxels: 4-6 px at the sphere's distance
GIVEN = SegmentationConfig(method="given")


def sphere_scene(root, *, fov_deg, off_px, which=None):
    """Eight cameras (320x240, ``fov_deg``) around a 0.4 m sphere, its exact rendered masks as the
    given masks; the calibration written has each camera in ``which`` (default: all) turned by
    ``off_px`` in a direction of its own (the renders used the true cameras: masks and
    calibration disagree by ``off_px``, as a real rig's can)."""
    cams = rig_ring(8, 320, 240, fov_deg=fov_deg)
    masks = [masks_of(cams, *rig_sphere(radius=0.4))]
    which = range(len(cams)) if which is None else which
    calib = [turned(c, off_px * np.cos(3 * a), off_px * np.sin(3 * a)) if i in which else c
             for i, (c, a) in enumerate(zip(cams, np.linspace(0, 2 * np.pi, len(cams), endpoint=False)))]
    return Scene.open(write_scene(root, calib, masks, given_masks=True, volume=VOLUME))


def worst_coverage(probe, k):
    return min(1 - r[f"missed_{k}"] / r["silhouette"] for r in probe.values())


def test_exact_rig_keeps_the_exact_hull(tmp_path):
    probe = probe_tolerance(sphere_scene(tmp_path, fov_deg=25, off_px=0), GIVEN, CARVING)
    # consistent masks: the exact hull covers all but its mesh's sub-voxel rim (0.03% measured)
    assert worst_coverage(probe, 0) > 0.998
    choice = choose_tolerance_px(probe)
    assert choice.value == 0.0 and "the exact visual hull" in choice.reason


def test_rig_five_pixels_off_gets_the_tolerance_and_it_covers_more(tmp_path):
    # radius ~95 px: 1 px of rim costs ~1.4% of the silhouette, the 5 px disagreement leaves ~4%
    # uncovered; measured: 40% of what the tolerance changes is recovered (3 px off: 35%, at the
    # threshold; the grid's 4-6 px voxels blur the disagreement, so it takes more than the dino's)
    probe = probe_tolerance(sphere_scene(tmp_path, fov_deg=25, off_px=5.0), GIVEN, CARVING)
    assert worst_coverage(probe, 0) < 0.99  # below issue 9's 99%
    assert choose_tolerance_px(probe).value == TOLERANCE_PX
    # what it buys: the worst view's coverage up by more than half a point
    assert worst_coverage(probe, 1) > worst_coverage(probe, 0) + 0.005


def test_one_camera_off_with_small_silhouettes_keeps_the_exact_hull(tmp_path):
    # radius ~45 px: 1 px of rim costs ~5% of every silhouette to recover the ~1% one camera
    # 2 px off leaves uncovered (measured: 5% of what the tolerance changes is recovered), as the
    # studio's 4 cameras (11%)
    probe = probe_tolerance(sphere_scene(tmp_path, fov_deg=50, off_px=2.0, which={0}), GIVEN, CARVING)
    assert worst_coverage(probe, 0) < 0.995
    assert choose_tolerance_px(probe).value == 0.0


@pytest.mark.parametrize("masks, plates, meta, expected", [
    (True, True, IMPORTED, "plate"),   # the studio: reference masks kept aside, our segmentation
    (True, True, SYNTH, "given"),      # synthetic: the rendered (degraded) silhouettes
    (False, True, {}, "plate"),
    (True, False, IMPORTED, "given"),  # the dino without a plate
    (False, False, {}, "plate"),       # plate's own check then names what is missing
])
def test_segmentation_method(masks, plates, meta, expected):
    assert choose_segmentation(masks, plates, True, meta).value == expected


def test_choose_recon_settings_applies_only_the_requested_options():
    scene = SimpleNamespace(cameras=ring(dist=(-0.3, 0, 0, 0, 0)), meta=IMPORTED, n_frames=50,
                            has_masks=True, has_background=True, has_frames=True)
    no_probe = tuple(o for o in AUTO_OPTIONS if o != "carving.tolerance_px")
    seg, carv, why = choose_recon_settings(scene, SegmentationConfig(), CarvingConfig(), options=no_probe)
    assert set(why) == set(no_probe)
    assert (seg.method, carv.floor_z, carv.lookup_table, carv.tolerance_px) == ("plate", 0.0, True, 0.0)
    seg, carv, why = choose_recon_settings(scene, SegmentationConfig(method="mog2"), CarvingConfig(tolerance_px=3.0),
                                           options=("segmentation.method", "carving.floor_z"))
    assert seg.method == "mog2" and carv.tolerance_px == 3.0 and set(why) == {"carving.floor_z"}
    with pytest.raises(ValueError, match="unknown"):
        choose_recon_settings(scene, SegmentationConfig(), CarvingConfig(), options=("carving.resolution",))


def test_choose_recon_settings_probes_the_tolerance_with_the_chosen_segmentation(tmp_path):
    for off, want in ((0.0, 0.0), (5.0, TOLERANCE_PX)):
        scene = sphere_scene(tmp_path / f"off{off:g}", fov_deg=25, off_px=off)
        seg, carv, why = choose_recon_settings(scene, SegmentationConfig(), CARVING)
        assert seg.method == "given" and carv.tolerance_px == want
        assert "of what it changes is recovered" in why["carving.tolerance_px"].reason
