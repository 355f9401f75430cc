"""Camera rigs: naming, looking at the target, framing the volume fully."""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.data_synth.rigs import dome_rig, ring_rig
from mvtrack.data_synth.scenes import make_scene

VOLUME = (np.array([-0.9, -0.8, -0.1]), np.array([1.0, 0.4, 2.1]))


def _corners(vol):
    lo, hi = vol
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@pytest.mark.parametrize("make", [ring_rig, dome_rig])
@pytest.mark.parametrize("distortion", [None, (-0.15, 0.03, 0.0)])
def test_rig_frames_volume_and_looks_at_target(make, distortion):
    cams = make(6, width=320, height=240, volume=VOLUME, distortion=distortion)
    assert [c.name for c in cams] == [f"cam{i:02d}" for i in range(6)]
    centre = 0.5 * (VOLUME[0] + VOLUME[1])
    for c in cams:
        uv, z = c.project_with_depth(_corners(VOLUME))
        assert np.all(z > 0)
        assert np.all(uv >= 0) and np.all(uv[:, 0] <= c.width - 1) and np.all(uv[:, 1] <= c.height - 1)
        # the target projects to the principal point (0.01 px: exact geometry, no distortion there)
        assert np.allclose(c.project(centre[None])[0], c.K[:2, 2], atol=1e-2)
    # framed tightly: some corner comes within 15% of the image border in some view
    uv = np.concatenate([c.project(_corners(VOLUME)) for c in cams])
    gap = np.minimum(uv, np.array([319, 239]) - uv) / np.array([160, 120])
    assert gap.min() < 0.15
    if distortion is not None:
        assert all(c.has_distortion for c in cams)


def test_dome_has_several_heights_and_ring_one():
    ring = ring_rig(8, elevation=1.7)
    dome = dome_rig(8, elevations_deg=(10, 45))
    assert np.allclose([c.center[2] for c in ring], 1.7)
    z = np.array([c.center[2] for c in dome])
    assert len(np.unique(np.round(z, 6))) == 2
    # cameras spread around: azimuths of the ring cover the circle in equal 45-degree steps
    az = np.sort(np.degrees(np.arctan2([c.center[1] for c in ring], [c.center[0] for c in ring])))
    assert np.allclose(np.diff(az), 45.0, atol=1e-6)


def test_dancer_in_every_image():
    s = make_scene("dancer", n_frames=8)
    for c in ring_rig(8, width=160, height=120, volume=s.volume):
        uv, z = c.project_with_depth(s.vertices.reshape(-1, 3))
        assert np.all(z > 0) and np.all(c.in_image(uv))


def test_bad_parameters():
    with pytest.raises(ValueError, match="n_cameras"):
        ring_rig(0)
    with pytest.raises(ValueError, match="focal_px, fov_deg"):
        ring_rig(4, focal_px=500.0, fov_deg=40.0)
    with pytest.raises(ValueError, match="radius"):
        ring_rig(4, radius=0.5)
    with pytest.raises(ValueError, match="elevations_deg"):
        dome_rig(4, elevations_deg=(90,))
