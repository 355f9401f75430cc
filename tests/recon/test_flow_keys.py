"""Point tracks keyed to the reference frame (recon.flow.PointTracks.set_keys).

The tracker's mesh drifts along the surface (here: it follows the image content at 60% of its
speed). Unkeyed tracks end when the drift takes them more than ``max_offset`` from the mesh's
projection and are reborn there, so the drift becomes part of their targets; keyed tracks are
re-identified from the reference frame's image, so their targets stay on the material point.
"""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.recon.flow import FlowAnchorSource, PointTracks, projection_jacobian

from tests.recon.test_flow import down_camera, shifted, square, texture

SPEED = 1.0  # px per frame: the content's motion
LAG = 0.4  # px per frame the mesh falls behind it (after 15 frames 6 px: within key_radius 8)
N = 16


def _world_shift_per_px(cam, v):
    """(3,) metres that move the projection of ``v`` by +1 px in u (the plane z = 0)."""
    j = projection_jacobian(cam, v[:1])[0][:, :2]  # d(u, v) / d(x, y)
    return np.append(np.linalg.solve(j, [1.0, 0.0]), 0.0)


def _run(keyed: bool):
    cam = down_camera()
    v, f = square(0.25, 0.0)
    base = texture(7)
    frames = [shifted(base, SPEED * t, 0.0) for t in range(N)]
    step = _world_shift_per_px(cam, v)
    mesh = [v + (SPEED - LAG) * t * step for t in range(N)]  # the drifting tracker
    tracks = PointTracks(1, len(v))
    if keyed:
        tracks.set_keys([cam], [frames[0]], v, f)
    for t in range(1, N):
        fl = tracks.step([cam], [frames[t - 1]], [frames[t]], mesh[t - 1], f)
    truth = cam.project(v[fl.vertex]) + [SPEED * (N - 1), 0.0]  # where the material point is
    return fl, np.linalg.norm(fl.pixel + fl.flow - truth, axis=1), tracks


def test_keyed_tracks_stay_on_the_material_point_while_the_mesh_drifts():
    fl_plain, err_plain, _ = _run(False)
    fl_key, err_key, tracks = _run(True)
    assert len(fl_plain) > 200 and len(fl_key) > 200
    # control: the unkeyed tracks were reborn at the drifted projection and carry the drift they
    # had then (measured: median 4.0 px)
    assert np.median(err_plain) > 3.0
    # keyed: one match from the reference frame's image (measured 0.001 px on this lossless
    # shift; 0.05 px is a quarter of the flow's median noise on the dancer's video)
    assert np.median(err_key) < 0.05
    assert tracks.keyed[0, fl_key.vertex].all()


def test_without_a_key_a_vertex_gets_no_track():
    """Vertices the reference frame did not see in a camera are never born at the projection."""
    cam = down_camera()
    v, f = square(0.25, 0.0)
    frames = [shifted(texture(8), 0.5 * t, 0.0) for t in range(3)]
    tracks = PointTracks(1, len(v))
    tracks.set_keys([cam], [frames[0]], v, f)
    tracks.key_points[0, : len(v) // 2] = np.nan  # as if unseen in the reference frame
    for t in range(1, 3):
        fl = tracks.step([cam], [frames[t - 1]], [frames[t]], v, f)
    assert len(fl) > 100 and fl.vertex.min() >= len(v) // 2
    assert not tracks.age[0, : len(v) // 2].any()


def test_keyed_source_resumes_exactly_and_keeps_its_keys_across_restarts():
    cam = down_camera()
    v, f = square(0.25, 0.0)
    base = texture(9)
    frames = {t: shifted(base, 1.5 * t, -1.0 * t) for t in range(5)}

    def source():
        return FlowAnchorSource([cam], f, len(v), images=lambda t: [frames[t]], key_frame=0, key_vertices=v)

    src = source()
    origin = v.copy()
    assert src.rows(0, None, v, origin) is None
    for t in (1, 2):
        src.rows(t, t - 1, v, origin)
    other = source()
    other.load_arrays(src.to_arrays())
    a, b = src.rows(3, 2, v, origin), other.rows(3, 2, v, origin)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    # a restart ends the tracks but not the keys: the next rows are re-identified at once
    assert src.rows(1, 3, v, origin) is None and not src.tracks.age.any()
    r = src.rows(4, 3, v, origin)
    t4 = r["target"] + cam.project(origin[r["vertex"]])  # the track points at frame 4
    assert np.median(np.linalg.norm(t4 - (cam.project(v[r["vertex"]]) + [6.0, -4.0]), axis=1)) < 0.15


def test_bad_keys_are_refused():
    cam = down_camera()
    v, f = square(0.25, 0.0)
    tracks = PointTracks(1, len(v))
    with pytest.raises(ValueError, match="one per camera"):
        tracks.set_keys([cam], [], v, f)
    with pytest.raises(ValueError, match="key_radius"):
        PointTracks(1, len(v), key_radius=0.0)
    with pytest.raises(ValueError, match="both or neither"):
        FlowAnchorSource([cam], f, len(v), images=lambda t: [], key_frame=0)
