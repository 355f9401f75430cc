import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.importers import import_scene
from mvtrack.recon.importers.colmap import quaternion_to_rotation
from scipy.spatial.transform import Rotation

from tests.recon.test_import_helpers import (
    PIXEL_TOL,
    assert_same_camera,
    frame_image,
    rig,
    write_png,
)

MODELS = ("PINHOLE", "OPENCV", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_PINHOLE")


def _cameras_for_models():
    """One camera per COLMAP model, with intrinsics the model can express."""
    out = []
    for model, c in zip(MODELS, rig(len(MODELS), width=48, height=36, seed=4), strict=True):
        f, k = c.K[0, 0], np.zeros(5)
        K = c.K.copy()
        if model in ("SIMPLE_RADIAL", "RADIAL", "SIMPLE_PINHOLE"):
            K[1, 1] = f
        if model == "OPENCV":
            k[:4] = [-0.2, 0.05, 0.001, -0.002]
        elif model == "SIMPLE_RADIAL":
            k[0] = -0.1
        elif model == "RADIAL":
            k[:2] = [-0.1, 0.02]
        out.append((model, c.replace(K=K, dist=k)))
    return out


def _params(model, c):
    fx, fy, cx, cy = (
        c.K[0, 0],
        c.K[1, 1],
        c.K[0, 2] + 0.5,
        c.K[1, 2] + 0.5,
    )  # COLMAP: centres at +0.5
    k = c.dist
    return {
        "PINHOLE": [fx, fy, cx, cy],
        "OPENCV": [fx, fy, cx, cy, *k[:4]],
        "SIMPLE_RADIAL": [fx, cx, cy, k[0]],
        "RADIAL": [fx, cx, cy, k[0], k[1]],
        "SIMPLE_PINHOLE": [fx, cx, cy],
    }[model]


def _write_model(root, entries, *, images=True):
    model_dir = root / "sparse" / "0"
    model_dir.mkdir(parents=True)
    cam_lines = ["# Camera list with one line of data per camera:"]
    img_lines = ["# Image list with two lines of data per image:"]
    for i, (model, c) in enumerate(entries, 1):
        params = " ".join(f"{v:.17g}" for v in _params(model, c))
        cam_lines.append(f"{i} {model} {c.width} {c.height} {params}")
        x, y, z, w = Rotation.from_matrix(c.R).as_quat()
        pose = " ".join(f"{v:.17g}" for v in (w, x, y, z, *c.t))
        img_lines.append(f"{10 + i} {pose} {i} rig/{c.name}.jpg")
        img_lines.append("" if i % 2 else "1.5 2.5 -1 3.0 4.0 7")  # 2D points: empty or not
        if images:
            write_png(root / "images" / "rig" / f"{c.name}.jpg", frame_image(c.width, c.height, i))
    (model_dir / "cameras.txt").write_text("\n".join(cam_lines) + "\n")
    (model_dir / "images.txt").write_text("\n".join(img_lines) + "\n")
    return root


def test_all_models_round_trip(tmp_path):
    entries = _cameras_for_models()
    src = _write_model(tmp_path / "proj", entries)
    out = tmp_path / "scene"
    import_scene("colmap", src, out)
    back = read_calibration(out / "calibration.json")
    assert [c.name for c in back] == [
        f"rig_{c.name}" for _, c in entries
    ]  # 'rig/cam1.jpg' -> rig_cam1
    for (_, a), b in zip(entries, back, strict=True):
        assert_same_camera(a, b)
        assert (out / "images" / b.name / "000000.png").is_file()  # the .jpg converted to PNG


def test_half_pixel_shift_by_projection(tmp_path):
    # COLMAP principal point at the image centre (w/2, h/2: its corner-origin convention); a point
    # on the optical axis must land on our centre ((w-1)/2, (h-1)/2), and any point exactly 0.5 px
    # up-left of where COLMAP's own formula (u = fx x/z + cx) puts it.
    w, h = 48, 36
    R = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix()
    t = np.array([0.1, -0.2, 2.0])
    cam_line = f"1 PINHOLE {w} {h} 40 42 {w / 2} {h / 2}"
    x, y, z, qw = Rotation.from_matrix(R).as_quat()
    img_line = "1 " + " ".join(f"{v:.17g}" for v in (qw, x, y, z, *t)) + " 1 a.png"
    model = tmp_path / "m"
    model.mkdir()
    (model / "cameras.txt").write_text(cam_line + "\n")
    (model / "images.txt").write_text(img_line + "\n\n")
    import_scene("colmap", model, tmp_path / "scene")
    (cam,) = read_calibration(tmp_path / "scene" / "calibration.json")
    on_axis = (R.T @ (np.array([0, 0, 1.5]) - t))[None]
    np.testing.assert_allclose(cam.project(on_axis)[0], [(w - 1) / 2, (h - 1) / 2], atol=PIXEL_TOL)
    X = np.array([[0.3, -0.1, 0.2]])
    xc = R @ X[0] + t
    colmap_uv = np.array([40 * xc[0] / xc[2] + w / 2, 42 * xc[1] / xc[2] + h / 2])
    np.testing.assert_allclose(cam.project(X)[0], colmap_uv - 0.5, atol=PIXEL_TOL)


def test_quaternion_matches_scipy():
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.normal(size=4)
        w, x, y, z = q / np.linalg.norm(q)  # ours is scalar-first
        want = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy is scalar-last
        np.testing.assert_allclose(quaternion_to_rotation(q), want, atol=1e-12)


@pytest.mark.parametrize(
    "cam_line, img_line, msg",
    [
        (
            "1 FISHEYE 10 10 1 2 3",
            "1 1 0 0 0 0 0 1 1 a.png",
            r"cameras\.txt: line 1: camera model 'FISHEYE'",
        ),
        (
            "1 PINHOLE 10 10 1 2 3",
            "1 1 0 0 0 0 0 1 1 a.png",
            r"cameras\.txt: line 1: model PINHOLE takes 4",
        ),
        (
            "1 PINHOLE 10 10 1 2 3 4",
            "1 1 0 0 0 0 0 1 2 a.png",
            r"images\.txt: line 1: CAMERA_ID '2'",
        ),
        ("1 PINHOLE 10 10 1 2 3 4", "1 0 0 0 0 0 0 1 1 a.png", r"images\.txt: line 1: quaternion"),
        (
            "1 PINHOLE 10 10 1 2 3 4",
            "1 1 0 zero 0 0 0 1 1 a.png",
            r"images\.txt: line 1: expected a number",
        ),
    ],
)
def test_malformed_model_names_file_line_and_field(tmp_path, cam_line, img_line, msg):
    (tmp_path / "cameras.txt").write_text(cam_line + "\n")
    (tmp_path / "images.txt").write_text(img_line + "\n\n")
    with pytest.raises(InputError, match=msg):
        import_scene("colmap", tmp_path, tmp_path / "scene")
