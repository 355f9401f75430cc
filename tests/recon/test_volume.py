"""Volume of interest from silhouettes (recon.volume) on analytic spheres, and the distorted
path from pixels to hull and back (carving, meshing, rasterisation through a k1 = -0.4 lens)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mvtrack.checks import EmptyResultError
from mvtrack.recon.grid import VoxelGrid
from mvtrack.recon.hull import reconstruct
from mvtrack.recon.raster import silhouette
from mvtrack.recon.volume import common_view, volume_from_silhouettes

from mvtrack.cli import main
from tests.conftest import make_camera, sphere
from tests.recon.rigs import masks_of as rig_masks
from tests.recon.rigs import ring as rig_ring
from tests.recon.rigs import sphere as rig_sphere
from tests.recon.rigs import write_scene

CENTRE = np.array([0.3, -0.2, 1.0])
RADIUS = 0.3


def ring(n=6, *, dist=(0.0, 0.0, 0.0, 0.0, 0.0), f=150.0, width=160, height=120, radius=3.0):
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [
        make_camera((radius * np.cos(a), radius * np.sin(a), 1.6), (0.0, 0.0, 1.0), name=f"c{i}",
                    width=width, height=height, f=f, dist=dist)
        for i, a in enumerate(angles)
    ]


def masks_of(cams, centre=CENTRE, radius=RADIUS):
    v, faces = sphere(radius, centre, subdivisions=4)
    return [silhouette(c, v, faces) for c in cams]


def hull_excess_bound(n_cams: int, spacing: float) -> float:
    """Metres a sphere's bounding box may grow by on any side.

    A ring of n cameras sees the sphere through n tangent cones; their intersection reaches
    r (1 / cos(pi / n) - 1) past the sphere between two views (a regular n-gon around a
    circle), a little more in perspective, plus the two voxels the box is grown by and pixel
    rounding (another voxel)."""
    return 1.3 * RADIUS * (1 / np.cos(np.pi / n_cams) - 1) + 3 * spacing


def _check_box(lo, hi, centre, radius, slack):
    assert np.all(lo <= centre - radius) and np.all(hi >= centre + radius), (lo, hi)
    assert np.all(lo >= centre - radius - slack) and np.all(hi <= centre + radius + slack), (lo, hi)


def test_common_view_holds_the_rig_target():
    cams = ring(4)
    lo, hi = common_view(cams, min_views=4)
    assert np.all(lo < [0, 0, 1]) and np.all(hi > [0, 0, 1])
    # every camera looks at (0, 0, 1) from 3 m: the common view is a few metres across, not
    # the whole sampled box around the rig (9 m)
    assert np.all(hi - lo < 8.0)


def test_box_contains_the_sphere_and_is_tight():
    cams = ring(6)
    lo, hi = volume_from_silhouettes(cams, masks_of(cams), resolution=32)
    spacing = (hi - lo).max() / 64  # the final pass: 2 * resolution voxels along the longest side
    _check_box(lo, hi, CENTRE, RADIUS, hull_excess_bound(6, spacing))


def test_margin_and_floor_clip():
    cams = ring(6)
    masks = masks_of(cams)
    lo, hi = volume_from_silhouettes(cams, masks, resolution=32)
    lo_m, hi_m = volume_from_silhouettes(cams, masks, resolution=32, margin=0.05)
    assert np.allclose(lo_m, lo - 0.05) and np.allclose(hi_m, hi + 0.05)
    floor = float(CENTRE[2])  # a floor through the sphere's middle cuts the box there
    lo_f, hi_f = volume_from_silhouettes(cams, masks, resolution=32, margin=0.05, floor_z=floor)
    assert lo_f[2] == floor
    # elsewhere the box is the same up to the final voxel (the clipped search changes the grid)
    tol = 2 * (hi - lo).max() / 64
    assert np.allclose(hi_f, hi_m, atol=tol) and np.allclose(lo_f[:2], lo_m[:2], atol=tol)


def test_union_over_frames_holds_every_position():
    cams = ring(6)
    other = CENTRE + [-0.5, 0.4, 0.2]
    m0, m1 = masks_of(cams), masks_of(cams, centre=other)
    stacked = [np.stack([a, b]) for a, b in zip(m0, m1, strict=True)]
    lo, hi = volume_from_silhouettes(cams, stacked, resolution=32)
    assert np.all(lo <= np.minimum(CENTRE, other) - RADIUS)
    assert np.all(hi >= np.maximum(CENTRE, other) + RADIUS)


def test_views_cutting_the_object_at_their_border_do_not_shrink_the_box():
    # two zoomed cameras see only part of the sphere: pixels outside an image must not carve
    cams = ring(6)
    cams += [make_camera((0.0, -2.5, 1.0), (CENTRE[0] + 0.25, CENTRE[1], 1.0), name="zoomA",
                         width=160, height=120, f=500.0),
             make_camera((2.5, 0.0, 1.2), (CENTRE[0], CENTRE[1] - 0.25, 1.0), name="zoomB",
                         width=160, height=120, f=500.0)]
    masks = masks_of(cams)
    assert all(m[:, 0].any() or m[:, -1].any() or m[0].any() or m[-1].any() for m in masks[-2:])
    lo, hi = volume_from_silhouettes(cams, masks, resolution=32)
    spacing = (hi - lo).max() / 64
    _check_box(lo, hi, CENTRE, RADIUS, hull_excess_bound(6, spacing))


def test_strongly_distorted_cameras():
    # k1 = -0.4, as the real studio's lenses: projection through the distortion model
    cams = ring(6, dist=(-0.4, 0.08, 0.0, 0.0, 0.0), f=110.0)
    lo, hi = volume_from_silhouettes(cams, masks_of(cams), resolution=32)
    spacing = (hi - lo).max() / 64
    _check_box(lo, hi, CENTRE, RADIUS, hull_excess_bound(6, spacing))


def test_empty_silhouettes_are_an_error():
    cams = ring(4)
    with pytest.raises(EmptyResultError, match="volume of interest"):
        volume_from_silhouettes(cams, [np.zeros((120, 160), bool)] * 4)


def test_bad_inputs_name_the_parameter():
    cams = ring(4)
    with pytest.raises(ValueError, match="masks"):
        volume_from_silhouettes(cams, [np.zeros((120, 160), bool)] * 3)
    with pytest.raises(ValueError, match=r"masks\[c0\]"):
        volume_from_silhouettes(cams, [np.zeros((10, 10), bool)] * 4)
    with pytest.raises(ValueError, match="resolution"):
        volume_from_silhouettes(cams, masks_of(cams), resolution=2)
    with pytest.raises(ValueError, match="min_views"):
        volume_from_silhouettes(cams, masks_of(cams), min_views=5)
    with pytest.raises(ValueError, match="max_passes"):
        volume_from_silhouettes(cams, masks_of(cams), max_passes=1)


def test_distorted_hull_reprojects_onto_the_silhouettes():
    """Pixels meet cameras through the lens model everywhere: silhouettes rendered through a
    k1 = -0.4 lens, carved and meshed, then rasterised through the same lens, cover >= 99% of
    each input silhouette (a hull contains the object; only the mesh's sub-voxel rounding at
    the outline can lose pixels, about a pixel ring at this voxel size)."""
    cams = ring(6, dist=(-0.4, 0.08, 0.0, 0.0, 0.0), f=260.0, width=320, height=240)
    masks = masks_of(cams)
    lo, hi = volume_from_silhouettes(cams, masks, resolution=32, margin=0.02)
    hull = reconstruct(cams, masks, VoxelGrid.from_volume(lo, hi, 96))
    for cam, m in zip(cams, masks, strict=True):
        rendered = silhouette(cam, hull.vertices, hull.faces)
        coverage = (rendered & m).sum() / m.sum()
        assert coverage >= 0.99, (cam.name, coverage)
        # and it is not a fat blob: false positives under 5% of the silhouette
        assert (rendered & ~m).sum() / m.sum() < 0.05, cam.name


def test_recon_cli_floor_flag_clips_a_scene_without_up_axis(tmp_path):
    """``mvtrack recon --floor-z`` reaches ``CarvingConfig.floor_z`` and clips even a user scene
    (no "up" in scene.json), whose volume comes from its silhouettes."""
    cams = rig_ring(4, 96, 72)
    root = write_scene(tmp_path / "s", cams, [rig_masks(cams, *rig_sphere())], given_masks=True)
    (root / "scene.json").write_text(json.dumps({"n_frames": 1}))  # a user scene: no up, no volume
    args = ["recon", str(root), str(tmp_path / "run"), "--resolution", "24", "--workers", "1", "-q"]
    assert main(args + ["--floor-z", "0.8"]) == 0
    run = json.loads((tmp_path / "run" / "run.json").read_text())["recon"]
    grid = VoxelGrid(np.array(run["grid"]["origin"]), run["grid"]["spacing"], run["grid"]["shape"])
    assert run["config"]["carving"]["floor_z"] == 0.8
    # the sphere (radius 0.4 at z = 0.8) is cut at its equator, its top kept (within a voxel)
    assert grid.volume_min[2] == pytest.approx(0.8) and grid.volume_max[2] > 1.2 - grid.spacing
