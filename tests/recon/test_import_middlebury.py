import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.fileio import read_mask
from mvtrack.recon.importers import import_scene
from mvtrack.recon.scene import Scene

from tests.recon.test_import_helpers import assert_same_camera, frame_image, rig, write_png


def _par_line(name, cam):
    vals = np.concatenate([cam.K.ravel(), cam.R.ravel(), cam.t])
    return f"{name} " + " ".join(f"{v:.17g}" for v in vals)


def _dataset(tmp_path, cams, *, images_subdir=True):
    src = tmp_path / "dinoXX"
    src.mkdir()
    lines = [str(len(cams))] + [_par_line(f"dinoXX{i:04d}.png", c) for i, c in enumerate(cams, 1)]
    (src / "dinoXX_par.txt").write_text("\n".join(lines) + "\n")
    for i, c in enumerate(cams, 1):
        folder = src / "images" if images_subdir else src
        write_png(folder / f"dinoXX{i:04d}.png", frame_image(c.width, c.height, i))
        m = np.zeros((c.height, c.width), np.uint8)
        m[10:20, 5 + i : 25] = 255
        write_png(src / "silhouettes" / f"dinoXX{i:04d}.png", m)
    return src


@pytest.mark.parametrize("images_subdir", [True, False])
def test_par_file_round_trip_with_images_and_masks(tmp_path, images_subdir):
    cams = rig(3, skew=True)
    src = _dataset(tmp_path, cams, images_subdir=images_subdir)
    out = tmp_path / "scene"
    scene = import_scene("middlebury", src, out, masks_dir=src / "silhouettes")
    back = read_calibration(out / "calibration.json")
    assert [c.name for c in back] == ["dinoXX0001", "dinoXX0002", "dinoXX0003"]
    for i, (a, b) in enumerate(zip(cams, back, strict=True), 1):
        assert_same_camera(a, b)
        folder = src / "images" if images_subdir else src
        assert (out / "images" / b.name / "000000.png").read_bytes() == (
            folder / f"dinoXX{i:04d}.png"
        ).read_bytes()
        assert np.array_equal(
            read_mask(out / "masks" / b.name / "000000.png"),
            read_mask(src / "silhouettes" / f"dinoXX{i:04d}.png"),
        )
    assert scene["n_frames"] == 1
    opened = Scene.open(out)  # the project's own scene reader accepts the import
    assert opened.n_frames == 1 and opened.has_masks


def test_count_line_and_field_errors_name_file_and_line(tmp_path):
    cams = rig(2)
    src = _dataset(tmp_path, cams)
    par = src / "dinoXX_par.txt"
    good = par.read_text().splitlines()
    par.write_text("\n".join(["3"] + good[1:]) + "\n")
    with pytest.raises(
        InputError, match=r"dinoXX_par\.txt: line 1 announces 3 images, the file has 2"
    ):
        import_scene("middlebury", src, tmp_path / "scene")
    par.write_text("\n".join([good[0], good[1], good[2].rsplit(" ", 1)[0]]) + "\n")
    with pytest.raises(
        InputError, match=r"dinoXX_par\.txt: line 3: expected 'name' and 21 numbers"
    ):
        import_scene("middlebury", src, tmp_path / "scene")
    tokens = good[2].split()
    tokens[10] = "2.0"  # r11: no longer a rotation
    par.write_text("\n".join([good[0], good[1], " ".join(tokens)]) + "\n")
    with pytest.raises(InputError, match=r"line 3: R \(fields r11..r33\): not a rotation"):
        import_scene("middlebury", src, tmp_path / "scene")


def test_missing_mask_names_camera(tmp_path):
    src = _dataset(tmp_path, rig(2))
    (src / "silhouettes" / "dinoXX0002.png").unlink()
    with pytest.raises(InputError, match="no masks for camera 'dinoXX0002'"):
        import_scene("middlebury", src, tmp_path / "scene", masks_dir=src / "silhouettes")
