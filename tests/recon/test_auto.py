"""recon.auto: each data-chosen setting on analytic rigs whose right answer is known by construction."""

from types import SimpleNamespace

import numpy as np
import pytest
from mvtrack.recon.auto import (
    AUTO_OPTIONS,
    choose_floor_z,
    choose_lookup_table,
    choose_recon_settings,
    choose_segmentation,
    choose_tolerance_px,
    world_up_from_cameras,
)
from mvtrack.recon.camera import Camera
from mvtrack.recon.config import CarvingConfig, SegmentationConfig

from tests.conftest import make_camera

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


def test_tolerance_one_pixel_for_imported_rigs_only():
    assert choose_tolerance_px(IMPORTED).value == 1.0
    assert choose_tolerance_px(SYNTH).value == 0.0
    assert choose_tolerance_px({}).value == 0.0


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
    seg, carv, why = choose_recon_settings(scene, SegmentationConfig(), CarvingConfig())
    assert set(why) == set(AUTO_OPTIONS)
    assert (seg.method, carv.floor_z, carv.lookup_table, carv.tolerance_px) == ("plate", 0.0, True, 1.0)
    seg, carv, why = choose_recon_settings(scene, SegmentationConfig(method="mog2"), CarvingConfig(tolerance_px=3.0),
                                           options=("segmentation.method", "carving.floor_z"))
    assert seg.method == "mog2" and carv.tolerance_px == 3.0 and set(why) == {"carving.floor_z"}
    with pytest.raises(ValueError, match="unknown"):
        choose_recon_settings(scene, SegmentationConfig(), CarvingConfig(), options=("carving.resolution",))
