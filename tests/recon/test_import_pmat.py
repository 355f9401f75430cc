import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.camera import Camera
from mvtrack.recon.importers import import_scene
from mvtrack.recon.importers.pmat import decompose_projection

from tests.recon.test_import_helpers import (
    PARAM_TOL,
    assert_same_camera,
    frame_image,
    rig,
    write_png,
)


def _random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _P(cam: Camera) -> np.ndarray:
    return cam.K @ np.hstack([cam.R, cam.t[:, None]])


@pytest.mark.parametrize("seed", range(5))
def test_decompose_random_projection_recovers_K_R_t(seed):
    rng = np.random.default_rng(seed)
    K = np.array(
        [
            [rng.uniform(200, 2000), rng.uniform(-2, 2), rng.uniform(100, 500)],
            [0, rng.uniform(200, 2000), rng.uniform(100, 500)],
            [0, 0, 1],
        ]
    )
    R = _random_rotation(rng)
    t = rng.uniform(-3, 3, 3)
    scale = rng.uniform(0.01, 100) * rng.choice([-1, 1])  # P is defined up to scale and sign
    P = scale * K @ np.hstack([R, t[:, None]])
    K2, R2, t2 = decompose_projection(P)
    assert K2[0, 0] > 0 and K2[1, 1] > 0 and K2[2, 2] == 1.0
    assert np.linalg.det(R2) == pytest.approx(1.0, abs=1e-12)
    # tolerance: relative float rounding of the RQ decomposition on focal lengths ~1e3 px
    np.testing.assert_allclose(K2, K, atol=PARAM_TOL * 2000, rtol=0)
    np.testing.assert_allclose(R2, R, atol=PARAM_TOL, rtol=0)
    np.testing.assert_allclose(t2, t, atol=PARAM_TOL, rtol=0)


def test_decompose_rejects_singular_matrix():
    P = np.zeros((3, 4))
    P[0, 0] = P[1, 1] = 1.0
    with pytest.raises(ValueError, match="singular"):
        decompose_projection(P)


def test_pmat_cal_folder_round_trip_with_images_found_by_number(tmp_path):
    cams = rig(3, skew=True)
    src = tmp_path / "capture"
    (src / "calibration").mkdir(parents=True)
    for i, c in enumerate(cams):
        np.savetxt(src / "calibration" / f"camera{i}.Pmat.cal", _P(c), fmt="%.17g")
        for f in range(2):  # the MIT layout names image folders Image<i>, not camera<i>
            write_png(
                src / "images" / f"Image{i}" / f"image{f:04d}.png",
                frame_image(c.width, c.height, f),
            )
    scene = import_scene("pmat", src, tmp_path / "scene")
    back = read_calibration(tmp_path / "scene" / "calibration.json")
    assert [c.name for c in back] == ["camera0", "camera1", "camera2"]
    for a, b in zip(cams, back, strict=True):
        assert_same_camera(a, b)
        assert (tmp_path / "scene" / "images" / b.name / "000001.png").is_file()
    assert scene["n_frames"] == 2


def test_text_list_twelve_per_line_and_three_rows_with_names(tmp_path):
    cams = rig(3)
    lines = [
        "# two layouts in one file",
        f"left {' '.join(f'{v:.17g}' for v in _P(cams[0]).ravel())}",
        "",
    ]
    lines.append("middle")
    lines += [" ".join(f"{v:.17g}" for v in row) for row in _P(cams[1])]
    lines += [" ".join(f"{v:.17g}" for v in row) for row in _P(cams[2])]  # unnamed -> cam02
    (tmp_path / "P.txt").write_text("\n".join(lines) + "\n")
    import_scene("pmat", tmp_path / "P.txt", tmp_path / "scene", size=(40, 30), units="cm")
    back = read_calibration(tmp_path / "scene" / "calibration.json")
    assert [c.name for c in back] == ["left", "middle", "cam02"]
    for a, b in zip(cams, back, strict=True):
        assert_same_camera(a, b, t_scale=100.0)  # the list was in centimetres


def test_malformed_list_names_file_and_line(tmp_path):
    p = tmp_path / "P.txt"
    p.write_text("1 2 3 4\n5 6 7 8\n9 10 11\n")
    with pytest.raises(InputError, match=r"P\.txt: line 3: expected 12 numbers"):
        import_scene("pmat", p, tmp_path / "scene", size=(40, 30))
    p.write_text("1 2 3 4 5 6 7 8 9 10 x 12\n")
    with pytest.raises(InputError, match=r"P\.txt: line 1: expected a number, got 'x'"):
        import_scene("pmat", p, tmp_path / "scene", size=(40, 30))


def test_missing_size_asks_for_size_option(tmp_path):
    cams = rig(1)
    (tmp_path / "a.Pmat.cal").write_text(" ".join(f"{v:.17g}" for v in _P(cams[0]).ravel()))
    with pytest.raises(InputError, match=r"a\.Pmat\.cal.*--size"):
        import_scene("pmat", tmp_path, tmp_path / "scene")
    assert not (tmp_path / "scene" / "calibration.json").exists()


def test_src_may_be_the_calibration_folder_itself(tmp_path):
    cams = rig(1)
    (tmp_path / "calibration").mkdir()
    np.savetxt(tmp_path / "calibration" / "camera1.Pmat.cal", _P(cams[0]), fmt="%.17g")
    img = frame_image(cams[0].width, cams[0].height, 0)
    write_png(tmp_path / "images" / "Image1" / "0.png", img)
    scene = import_scene("pmat", tmp_path / "calibration", tmp_path / "scene")
    assert scene["n_frames"] == 1  # frames found beside the calibration folder
    assert_same_camera(cams[0], read_calibration(tmp_path / "scene" / "calibration.json")[0])
