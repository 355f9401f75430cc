import json
import math

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.importers import import_scene

from tests.recon.test_import_helpers import (
    PIXEL_TOL,
    assert_same_camera,
    frame_image,
    rig,
    write_png,
)

W, H = 40, 30


def _c2w_opengl(cam):
    """world_from_camera with OpenGL camera axes (x right, y up, z backward)."""
    M = np.eye(4)
    M[:3, :3] = cam.R.T @ np.diag([1.0, -1.0, -1.0])
    M[:3, 3] = cam.center
    return M.tolist()


def _write(root, data):
    root.mkdir(parents=True, exist_ok=True)
    (root / "transforms.json").write_text(json.dumps(data))
    return root


def test_axis_flip_point_in_front_lands_where_expected(tmp_path):
    # Written by hand, not from our camera: at (0, -3, 1), looking along +y, world z up. OpenGL
    # axes: x right = +x, y up = +z, z backward = -y.
    c2w = [[1, 0, 0, 0], [0, 0, -1, -3], [0, 1, 0, 1], [0, 0, 0, 1]]
    angle = 2 * math.atan(0.5 * W / 50.0)  # fl_x = 50 px
    src = _write(
        tmp_path / "blender",
        {
            "camera_angle_x": angle,
            "w": W,
            "h": H,
            "frames": [{"file_path": "./train/r_0", "transform_matrix": c2w}],
        },
    )
    import_scene("nerf", src, tmp_path / "scene")
    (cam,) = read_calibration(tmp_path / "scene" / "calibration.json")
    assert cam.name == "train_r_0"
    pts = np.array([[0, 0, 1.0], [0.3, 0, 1.0], [0, 0, 1.3]])  # ahead; right of it; above it
    uv, depth = cam.project_with_depth(pts)
    np.testing.assert_allclose(depth, [3, 3, 3], atol=1e-12)  # in front, z forward
    centre = np.array([(W - 1) / 2, (H - 1) / 2])  # w/2 in NeRF's corner-origin pixels
    np.testing.assert_allclose(uv[0], centre, atol=PIXEL_TOL)
    np.testing.assert_allclose(uv[1], centre + [50 * 0.3 / 3, 0], atol=PIXEL_TOL)  # right: u grows
    np.testing.assert_allclose(uv[2], centre - [0, 50 * 0.3 / 3], atol=PIXEL_TOL)  # up: v shrinks


def test_round_trip_with_explicit_intrinsics_and_per_frame_override(tmp_path):
    cams = rig(3, width=W, height=H, distortion=True)
    frames = []
    for c in cams:
        f = {
            "file_path": f"images/{c.name}",
            "transform_matrix": _c2w_opengl(c),
            "fl_x": c.K[0, 0],
            "fl_y": c.K[1, 1],
            "cx": c.K[0, 2] + 0.5,
            "cy": c.K[1, 2] + 0.5,
            "k1": c.dist[0],
            "k2": c.dist[1],
            "p1": c.dist[2],
            "p2": c.dist[3],
            "k3": c.dist[4],
        }
        frames.append(f)
        write_png(tmp_path / "ds" / "images" / f"{c.name}.png", frame_image(W, H, 1))
    # top-level intrinsics are overridden per frame (nerfstudio); w, h come from the images
    src = _write(
        tmp_path / "ds", {"fl_x": 1.0, "fl_y": 1.0, "cx": 0.0, "cy": 0.0, "frames": frames}
    )
    import_scene("nerf", src, tmp_path / "scene")
    back = read_calibration(tmp_path / "scene" / "calibration.json")
    assert [c.name for c in back] == ["images_cam1", "images_cam2", "images_cam3"]
    for a, b in zip(cams, back, strict=True):
        assert_same_camera(a, b)


@pytest.mark.parametrize(
    "frame, msg",
    [
        ({"file_path": "a"}, r"frames\[1\]: missing field 'transform_matrix'"),
        (
            {"file_path": "a", "transform_matrix": [[1, 0], [0, 1]]},
            r"frames\[1\]: field 'transform_matrix' must",
        ),
        (
            {"file_path": "a", "transform_matrix": (2 * np.eye(4)).tolist()},
            r"frames\[1\]: .*not a rotation",
        ),
        ({"transform_matrix": np.eye(4).tolist()}, r"frames\[1\]: missing field 'file_path'"),
        (
            {"file_path": "a", "transform_matrix": np.eye(4).tolist(), "fl_x": "big"},
            r"frames\[1\]: field 'fl_x'",
        ),
    ],
)
def test_malformed_frames_name_file_frame_and_field(tmp_path, frame, msg):
    good = {"file_path": "b", "transform_matrix": np.eye(4).tolist()}
    src = _write(tmp_path / "ds", {"camera_angle_x": 0.8, "w": W, "h": H, "frames": [good, frame]})
    with pytest.raises(InputError, match=r"transforms\.json: " + msg):
        import_scene("nerf", src, tmp_path / "scene")


def test_missing_size_without_image_names_field(tmp_path):
    src = _write(
        tmp_path / "ds",
        {
            "camera_angle_x": 0.8,
            "frames": [{"file_path": "gone", "transform_matrix": np.eye(4).tolist()}],
        },
    )
    with pytest.raises(InputError, match=r"frames\[0\]: no 'w'/'h'"):
        import_scene("nerf", src, tmp_path / "scene")
