import json
import os

import cv2
import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.fileio import read_mask
from mvtrack.recon.importers import import_scene
from mvtrack.recon.importers.opencv import read_opencv_file
from mvtrack.recon.scene import Scene

from tests.recon.test_import_helpers import (
    PIXEL_TOL,
    assert_same_camera,
    decode_all,
    lie_about_frame_count,
    rig,
    world_points,
    write_png,
    write_video,
)

N_FRAMES = 4


def _write_fs(path, entries):
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in entries.items():
        fs.write(key, value)
    fs.release()
    return path


def _studio(tmp_path, cams, *, n_frames=N_FRAMES, masks=True):
    """The studio layout of the realdata README: calibration/cam<c>_config.xml in millimetres
    (Rodrigues rotation), videos/cam<c>/video.avi + background.avi, masks/cam<c>/NNNN.png."""
    src = tmp_path / "studio"
    for c in cams:
        _write_fs(
            src / "calibration" / f"{c.name}_config.xml",
            {
                "CameraMatrix": c.K,
                "DistortionCoeffs": c.dist.reshape(5, 1),
                "RotationValues": cv2.Rodrigues(c.R)[0],
                "TranslationValues": (c.t * 1000).reshape(3, 1),
            },
        )
        write_video(src / "videos" / c.name / "video.avi", c.width, c.height, n_frames)
        write_video(src / "videos" / c.name / "background.avi", c.width, c.height, 5, start=50)
        if masks:
            for f in range(n_frames):
                m = np.zeros((c.height, c.width), np.uint8)
                m[5 + f : 20, 8:30] = 1  # 0/1 masks: "> 0 = foreground" must survive the copy
                write_png(src / "masks" / c.name / f"{f:04d}.png", m)
    _write_fs(
        src / "calibration" / "checkerboard.xml", {"CheckerBoardWidth": 8, "CheckerBoardHeight": 6}
    )
    return src


def test_studio_layout_mm_rodrigues_videos_background_masks(tmp_path):
    cams = rig(2, distortion=True)
    src = _studio(tmp_path, cams)
    out = tmp_path / "scene"
    scene = import_scene("opencv", src, out, units="mm", masks_dir=src / "masks")
    back = read_calibration(out / "calibration.json")
    assert [c.name for c in back] == ["cam1", "cam2"]  # cam1_config.xml -> cam1
    for a, b in zip(cams, back, strict=True):
        assert_same_camera(a, b)
        # the studio's own projection: cv2.projectPoints on the millimetre numbers of the file
        fs = cv2.FileStorage(
            str(src / "calibration" / f"{a.name}_config.xml"), cv2.FILE_STORAGE_READ
        )
        ref = cv2.projectPoints(
            world_points() * 1000,
            fs.getNode("RotationValues").mat(),
            fs.getNode("TranslationValues").mat(),
            fs.getNode("CameraMatrix").mat(),
            fs.getNode("DistortionCoeffs").mat(),
        )[0].reshape(-1, 2)
        np.testing.assert_allclose(b.project(world_points()), ref, atol=PIXEL_TOL, rtol=0)
        # frames decoded losslessly: identical to what OpenCV decodes from the source
        decoded = decode_all(src / "videos" / a.name / "video.avi")
        for f, frame in enumerate(decoded):
            assert np.array_equal(cv2.imread(str(out / "images" / a.name / f"{f:06d}.png")), frame)
        plate = np.median(np.stack(decode_all(src / "videos" / a.name / "background.avi")), axis=0)
        got = cv2.imread(str(out / "background" / f"{a.name}.png")).astype(float)
        assert np.abs(got - plate).max() <= 0.5  # median rounded to uint8
        for f in range(N_FRAMES):
            want = (
                cv2.imread(str(src / "masks" / a.name / f"{f:04d}.png"), cv2.IMREAD_GRAYSCALE) > 0
            )
            assert np.array_equal(read_mask(out / "masks" / a.name / f"{f:06d}.png"), want)
    assert scene["n_frames"] == N_FRAMES and scene["fps"] == pytest.approx(25.0)
    saved = json.loads((out / "scene.json").read_text())
    assert saved["provenance"]["units"] == {
        "source": "mm",
        "origin": "--units",
        "metres_per_unit": 0.001,
        "converted_to": "m",
    }
    assert any("checkerboard.xml" in n for n in saved["provenance"]["conventions"])
    assert not scene["warnings"]
    opened = Scene.open(out)  # the project's own scene reader accepts the import
    assert opened.n_frames == N_FRAMES and opened.has_masks and opened.has_background


def test_link_mode_links_everything_and_videos_stay_readable(tmp_path):
    cams = rig(1)
    src = _studio(tmp_path, cams)
    out = tmp_path / "scene"
    import_scene("opencv", src, out, units="mm", masks_dir=src / "masks", link=True)
    video = out / "videos" / "cam1.mp4"
    assert video.is_symlink() and os.path.samefile(video, src / "videos" / "cam1" / "video.avi")
    assert len(decode_all(video)) == N_FRAMES  # opened by content despite the .mp4 name
    assert (out / "background" / "cam1.mp4").is_symlink()
    assert (out / "masks" / "cam1" / "000003.png").is_symlink()
    assert not (out / "images").exists()


def test_mp4_mode_transcodes(tmp_path):
    cams = rig(1)
    src = _studio(tmp_path, cams, masks=False)
    out = tmp_path / "scene"
    import_scene("opencv", src, out, units="mm", video="mp4")
    for path, n in ((out / "videos" / "cam1.mp4", N_FRAMES), (out / "background" / "cam1.mp4", 5)):
        frames = decode_all(path)
        assert len(frames) == n and frames[0].shape == (30, 40, 3)
        cap = cv2.VideoCapture(str(path))  # scene readers trust the header's frame count
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == n
        cap.release()
    assert Scene.open(out).n_frames == N_FRAMES


def test_video_whose_header_lies_is_linked_and_read_to_its_real_length(tmp_path):
    # The studio set's AVIs announce 428 frames and decode 426: the scene reader counts the
    # decodable frames, so the importer links such files like any other and says so.
    cams = rig(1)
    src = _studio(tmp_path, cams, masks=False)
    lie_about_frame_count(src / "videos" / "cam1" / "video.avi", N_FRAMES + 2)
    lie_about_frame_count(src / "videos" / "cam1" / "background.avi", 7)
    out = tmp_path / "scene"
    scene = import_scene("opencv", src, out, units="mm", link=True)
    assert (out / "videos" / "cam1.mp4").is_symlink() and not (out / "images").exists()
    assert (out / "background" / "cam1.mp4").is_symlink()
    assert scene["n_frames"] == N_FRAMES
    assert sum("announces" in w for w in scene["warnings"]) == 2  # video and plate
    opened = Scene.open(out)
    assert opened.n_frames == N_FRAMES and len(opened.warnings) == 1
    decoded = decode_all(src / "videos" / "cam1" / "video.avi")
    last = opened.frame("cam1", N_FRAMES - 1)
    assert np.array_equal(last, cv2.cvtColor(decoded[-1], cv2.COLOR_BGR2RGB))
    assert opened.background("cam1").shape[0] == 5  # all five frames that decode, not seven


def test_yaml_spellings_rotation_matrix_size_tags_and_units_tag(tmp_path):
    cams = rig(2, width=64, height=48)
    for c in cams:
        _write_fs(
            tmp_path / f"{c.name}.yml",
            {
                "image_width": c.width,
                "image_height": c.height,
                "camera_matrix": c.K,
                "distortion_coefficients": np.zeros((1, 4)),
                "R": c.R,
                "T": c.t * 100,
                "units": "cm",
            },
        )
    scene = import_scene("opencv", tmp_path, tmp_path / "scene")  # no frames: size from the tags
    back = read_calibration(tmp_path / "scene" / "calibration.json")
    for a, b in zip(cams, back, strict=True):
        assert_same_camera(a, b)
    assert scene["provenance"]["units"]["source"] == "cm"
    assert scene["provenance"]["units"]["origin"] == "stated in the source files"
    assert "n_frames" not in scene and len(scene["warnings"]) == 2  # "no frames found" per camera


def test_far_cameras_warn_about_units(tmp_path):
    src = _studio(tmp_path, rig(1), masks=False)
    scene = import_scene("opencv", src, tmp_path / "scene")  # millimetres read as metres
    assert any("--units" in w for w in scene["warnings"])


@pytest.mark.parametrize(
    "entries, field",
    [
        ({"CameraMatrix": np.eye(3), "rvec": np.zeros(3)}, "translation"),
        ({"CameraMatrix": np.eye(3), "tvec": np.zeros(3)}, "rotation"),
        (
            {"CameraMatrix": np.eye(2), "rvec": np.zeros(3), "tvec": np.zeros(3)},
            "'CameraMatrix' must hold 9",
        ),
        ({"K": np.eye(3), "rvec": np.zeros(4), "tvec": np.zeros(3)}, "'rvec' must hold 3"),
        (
            {"K": np.eye(3), "D": np.ones(8), "rvec": np.zeros(3), "tvec": np.zeros(3)},
            "'D': 8 distortion",
        ),
        (
            {"K": np.eye(3), "R": np.diag([1.0, 1.0, -1.0]), "tvec": np.zeros(3)},
            "'R': not a rotation",
        ),
    ],
)
def test_malformed_file_errors_name_file_and_field(tmp_path, entries, field):
    path = _write_fs(tmp_path / "cam9.xml", entries)
    with pytest.raises(InputError, match="cam9.xml") as exc:
        read_opencv_file(path)
    assert field in str(exc.value)


def test_unreadable_file_names_it(tmp_path):
    (tmp_path / "cam1.xml").write_text('<?xml version="1.0"?><opencv_storage><K>1 2')
    with pytest.raises(InputError, match=r"cam1\.xml: not a readable OpenCV FileStorage"):
        import_scene("opencv", tmp_path, tmp_path / "scene")


def test_mask_count_mismatch_refused_before_writing(tmp_path):
    cams = rig(1)
    src = _studio(tmp_path, cams)
    (src / "masks" / "cam1" / "0003.png").unlink()
    with pytest.raises(InputError, match=r"masks/cam1: 3 mask\(s\) for camera 'cam1', which has 4"):
        import_scene("opencv", src, tmp_path / "scene", units="mm", masks_dir=src / "masks")
    assert not (tmp_path / "scene").exists()


def test_existing_scene_needs_force(tmp_path):
    src = _studio(tmp_path, rig(1), masks=False)
    import_scene("opencv", src, tmp_path / "scene", units="mm")
    with pytest.raises(FileExistsError, match="--force"):
        import_scene("opencv", src, tmp_path / "scene", units="mm")
    # --force removes the previous import's frames: no images/ left beside the linked video
    assert (tmp_path / "scene" / "images" / "cam1" / "000000.png").is_file()
    import_scene("opencv", src, tmp_path / "scene", units="mm", force=True, link=True)
    assert not (tmp_path / "scene" / "images" / "cam1").exists()
    assert (tmp_path / "scene" / "videos" / "cam1.mp4").is_symlink()
    assert Scene.open(tmp_path / "scene").n_frames == N_FRAMES
