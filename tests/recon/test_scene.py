import json
import shutil

import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.recon.calibration import write_calibration
from mvtrack.recon.fileio import write_png
from mvtrack.recon.scene import Scene

from tests.recon.rigs import masks_of, plate_texture, ring, sphere, write_scene
from tests.recon.test_import_helpers import frame_image, lie_about_frame_count, write_video


def _colour(cams, n_frames, seed=0):
    rng = np.random.default_rng(seed)
    return [
        [rng.integers(0, 256, size=(c.height, c.width, 3), dtype=np.uint8) for c in cams]
        for _ in range(n_frames)
    ]


def _masks(cams, n_frames):
    v, f = sphere()
    return [masks_of(cams, v, f)] * n_frames


@pytest.fixture
def cams():
    return ring(2, 64, 48)


def test_image_sequence_scene_reads_rgb_frames_and_metadata(tmp_path, cams):
    colour = _colour(cams, 3)
    root = write_scene(
        tmp_path / "s",
        cams,
        _masks(cams, 3),
        colour=colour,
        given_masks=True,
        volume=([-1, -1, 0], [1, 1, 2]),
    )
    scene = Scene.open(root)
    assert scene.n_frames == 3 and [c.name for c in scene.cameras] == ["cam00", "cam01"]
    assert scene.fps == 25.0 and np.allclose(scene.volume[0], [-1, -1, 0])
    assert np.array_equal(scene.frame("cam01", 2), colour[2][1])  # RGB order, lossless png
    assert scene.given_mask("cam00", 1).dtype == bool
    assert not scene.is_video("cam00")  # png frames: no codec (recon.segment's outline trim is off)
    with pytest.raises(InputError, match="frame 3 out of range"):
        scene.frame("cam00", 3)


def test_video_scene_seeks_and_reads_sequentially_alike(tmp_path, cams):
    plate = plate_texture(48, 64)
    colour = [[np.roll(plate, 3 * t, axis=1) for _ in cams] for t in range(6)]
    root = write_scene(tmp_path / "s", cams, _masks(cams, 6), colour=colour, videos=True)
    scene = Scene.open(root)
    assert scene.n_frames == 6 and scene.is_video("cam00")
    with pytest.raises(InputError, match="no camera named 'cam09'"):
        scene.is_video("cam09")
    sequential = [scene.frame("cam00", t) for t in range(6)]
    again = Scene.open(root)
    for t in (4, 1, 5, 0):
        assert np.array_equal(again.frame("cam00", t), sequential[t])
    # lossy codec: close to what was written (mean absolute error in grey levels)
    assert np.abs(sequential[3].astype(int) - colour[3][0]).mean() < 8


def test_frame_count_mismatch_names_the_camera(tmp_path, cams):
    root = write_scene(tmp_path / "s", cams, _masks(cams, 3), colour=_colour(cams, 3))
    (root / "images" / "cam01" / "000002.png").unlink()
    (root / "scene.json").unlink()
    with pytest.raises(InputError, match="camera 'cam01' has 2 frames but camera 'cam00' has 3"):
        Scene.open(root)


def test_size_mismatch_names_the_file_and_camera(tmp_path, cams):
    root = write_scene(tmp_path / "s", cams, _masks(cams, 1), colour=_colour(cams, 1))
    write_png(root / "images" / "cam01" / "000000.png", np.zeros((50, 64, 3), np.uint8))
    with pytest.raises(
        InputError, match=r"cam01/000000.png: camera 'cam01' frames are 64x50 .* 64x48"
    ):
        Scene.open(root)


def test_camera_without_frames_and_frames_without_camera(tmp_path, cams):
    root = write_scene(tmp_path / "s", cams, _masks(cams, 1), colour=_colour(cams, 1))
    shutil.copytree(root / "images" / "cam01", root / "images" / "cam07")
    with pytest.raises(InputError, match="no camera named 'cam07'"):
        Scene.open(root)
    shutil.rmtree(root / "images" / "cam07")
    shutil.rmtree(root / "images" / "cam01")
    with pytest.raises(InputError, match="camera 'cam01': no frames"):
        Scene.open(root)


def test_gaps_masks_plates_and_scene_json_are_checked(tmp_path, cams):
    root = write_scene(
        tmp_path / "s",
        cams,
        _masks(cams, 3),
        colour=_colour(cams, 3),
        given_masks=True,
        background=[plate_texture(48, 64)] * 2,
    )
    (root / "images" / "cam00" / "000001.png").rename(root / "images" / "cam00" / "000005.png")
    with pytest.raises(InputError, match="frame 1 is missing"):
        Scene.open(root)
    (root / "images" / "cam00" / "000005.png").rename(root / "images" / "cam00" / "000001.png")
    (root / "masks" / "cam01" / "000002.png").unlink()
    with pytest.raises(InputError, match="camera 'cam01' has 2 masks for 3 frames"):
        Scene.open(root)
    write_png(root / "masks" / "cam01" / "000002.png", np.zeros((48, 64), bool))
    (root / "background" / "cam00.png").unlink()
    with pytest.raises(InputError, match=r"no plate for camera\(s\) \['cam00'\]"):
        Scene.open(root)
    write_png(root / "background" / "cam00.png", plate_texture(48, 64))
    (root / "scene.json").write_text(json.dumps({"volume": {"min": [0, 0, 0], "max": [1, 1]}}))
    with pytest.raises(InputError, match="scene.json: 'volume'"):
        Scene.open(root)
    (root / "scene.json").write_text(json.dumps({"n_frames": 4}))
    with pytest.raises(InputError, match="n_frames is 4 but the cameras have 3"):
        Scene.open(root)
    (root / "scene.json").unlink()
    assert Scene.open(root).background("cam01").shape == (1, 48, 64, 3)


def test_masks_only_scene(tmp_path, cams):
    root = tmp_path / "m"
    write_calibration(root / "calibration.json", cams)
    for c in cams:
        for t in range(2):
            write_png(root / "masks" / c.name / f"{t:06d}.png", np.ones((48, 64), bool))
    scene = Scene.open(root)
    assert scene.n_frames == 2 and scene.has_masks and not scene.has_frames
    with pytest.raises(InputError, match="no colour frames"):
        scene.frame("cam00", 0)


def test_missing_directory_and_unreadable_video(tmp_path, cams):
    with pytest.raises(InputError, match="scene directory not found"):
        Scene.open(tmp_path / "nope")
    root = tmp_path / "v"
    write_calibration(root / "calibration.json", cams)
    (root / "videos").mkdir()
    for c in cams:
        (root / "videos" / f"{c.name}.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="cam00.mp4: cannot open video"):
        Scene.open(root)


def test_images_are_preferred_over_videos_when_both_exist(tmp_path, cams):
    colour = _colour(cams, 3)
    root = write_scene(tmp_path / "s", cams, _masks(cams, 3), colour=colour)
    write_scene(tmp_path / "v", cams, _masks(cams, 3), colour=colour, videos=True)
    (tmp_path / "v" / "videos").rename(root / "videos")
    scene = Scene.open(root)
    assert np.array_equal(scene.frame("cam00", 2), colour[2][0])  # exact: the png, not the mp4
    (root / "images" / "cam01" / "000002.png").unlink()
    (root / "scene.json").unlink()
    with pytest.raises(InputError, match=r"camera 'cam01': .*cam01.mp4 has 3 frames but .* has 2"):
        Scene.open(root)


def test_video_plate_frames_are_spaced_and_bounded(tmp_path, cams):
    plate = plate_texture(48, 64)
    video_plates = [np.stack([np.roll(plate, t, axis=0) for t in range(10)])] * 2
    root = write_scene(tmp_path / "s", cams, _masks(cams, 1), colour=_colour(cams, 1),
                       background=video_plates)
    scene = Scene.open(root)
    assert scene.background("cam00").shape == (10, 48, 64, 3)
    frames = scene.background("cam01", max_frames=4)
    assert frames.shape == (4, 48, 64, 3)  # frames 0, 3, 6, 9
    # lossy codec: each kept frame is the right one (mean error in grey levels)
    assert np.abs(frames[1].astype(int) - np.roll(plate, 3, axis=0)).mean() < 8


def _avi_scene(tmp_path, cams, n_frames):
    """A scene whose videos are MJPG AVIs under videos/<cam>.mp4 (as ``import --link`` names
    them); frame t is ``frame_image(t)``."""
    root = write_scene(tmp_path / "s", cams, _masks(cams, n_frames))
    (root / "scene.json").unlink()
    for c in cams:
        _avi(root / "videos" / f"{c.name}.mp4", n_frames)
    return root


def _avi(path, n_frames):
    write_video(path.with_suffix(".avi"), 64, 48, n_frames).rename(path)
    return path


def _which_frame(img, n_frames):
    """Index of the written frame closest to ``img`` (RGB), and its mean absolute error."""
    errs = [np.abs(img.astype(int) - frame_image(64, 48, t)[..., ::-1]).mean() for t in range(n_frames)]
    return int(np.argmin(errs)), min(errs)


def test_video_whose_header_announces_missing_frames_is_read_to_its_real_length(tmp_path, cams):
    root = _avi_scene(tmp_path, cams, 6)
    for c in cams:
        lie_about_frame_count(root / "videos" / f"{c.name}.mp4", 8)  # 428 for 426 in the studio
    scene = Scene.open(root)
    assert scene.n_frames == 6
    assert len(scene.warnings) == 2 and "announces 8 frames but 6 decode" in scene.warnings[0]
    # every frame is the one written, in any order: MJPG leaves 7-8 grey levels of mean error
    # on these sharp gradients, neighbouring frames differ by about 30
    for t in (5, 0, 2, 4, 3):
        which, err = _which_frame(scene.frame("cam01", t), 6)
        assert which == t and err < 12
    with pytest.raises(InputError, match="frame 6 out of range"):
        scene.frame("cam00", 6)


def test_honest_videos_have_no_warning_and_skips_read_the_right_frames(tmp_path, cams):
    root = _avi_scene(tmp_path, cams, 6)
    scene = Scene.open(root)
    assert scene.n_frames == 6 and scene.warnings == []
    # every other frame (what a worker of a two-process pool gets): decoded forward, not sought
    for t in (0, 2, 4, 5):
        which, err = _which_frame(scene.frame("cam00", t), 6)
        assert which == t and err < 12  # as above


def test_cameras_whose_videos_decode_different_counts_are_refused(tmp_path, cams):
    root = _avi_scene(tmp_path, cams, 6)
    _avi(root / "videos" / "cam01.mp4", 5)
    lie_about_frame_count(root / "videos" / "cam01.mp4", 6)  # the header agrees, the data not
    with pytest.raises(InputError, match=r"camera 'cam01' has 5 frames .* has 6; .*header announces 6"):
        Scene.open(root)
