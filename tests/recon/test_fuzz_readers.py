"""Fuzzing the readers of user files: any input loads or raises the project's own error type,
and whatever loads satisfies what the rest of the pipeline assumes of it (checked here on the
parsed values, independently of the reader's own checks): cameras with a positive image size,
an upper-triangular K with positive focal lengths, a rotation R, finite t and 5 distortion
coefficients, unique names; meshes with finite (V, 3) float64 vertices and (F, 3) int64 faces
indexing them; point clouds with finite points and unit normals; scenes whose frames have the
calibration's size.

Hypothesis runs with a fixed seed (derandomize) and a bounded example count, so the suite is
deterministic and quick; a hang would trip the per-example deadline.
"""

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.meshio import read_mesh, read_points, write_mesh

FUZZ = settings(derandomize=True, max_examples=150, deadline=2000,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 10_000) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20,
)

def assert_valid_cameras(cams):
    assert len(cams) >= 1
    names = [c.name for c in cams]
    assert len(set(names)) == len(names) and all(isinstance(n, str) and n and "/" not in n for n in names)
    for c in cams:
        assert isinstance(c.width, int) and isinstance(c.height, int) and c.width > 0 and c.height > 0
        K, R, t, d = (np.asarray(x, dtype=float) for x in (c.K, c.R, c.t, c.dist))
        assert K.shape == (3, 3) and R.shape == (3, 3) and t.shape == (3,) and d.shape == (5,)
        assert np.all(np.isfinite(K)) and np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.all(np.isfinite(d))
        assert K[0, 0] > 0 and K[1, 1] > 0 and K[1, 0] == 0 and np.allclose(K[2], [0, 0, 1])
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-5 and np.linalg.det(R) > 0
        # a point 1 m in front of the camera projects to a finite pixel
        ahead = c.center + R[2]
        assert np.all(np.isfinite(c.project(ahead[None])))


def assert_valid_mesh(v, f):
    assert v.ndim == 2 and v.shape[1] == 3 and v.dtype == np.float64 and np.all(np.isfinite(v))
    assert f.ndim == 2 and f.shape[1] == 3 and f.dtype == np.int64
    assert f.size == 0 or (f.min() >= 0 and f.max() < len(v))


def assert_valid_points(p, n):
    assert p.shape == n.shape and p.ndim == 2 and p.shape[1] == 3
    assert np.all(np.isfinite(p)) and np.all(np.isfinite(n))
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-3)


GOOD = {"name": "cam00", "width": 64, "height": 48, "K": [[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]],
        "dist": [0, 0, 0, 0, 0], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 2]}


@FUZZ
@given(doc=json_values)
def test_calibration_any_json(tmp_path_factory, doc):
    p = tmp_path_factory.mktemp("c") / "calibration.json"
    p.write_text(json.dumps(doc))
    try:
        cams = read_calibration(p)
    except InputError:
        return
    assert_valid_cameras(cams)


@FUZZ
@given(field=st.sampled_from(sorted(GOOD)), value=json_values)
def test_calibration_one_mutated_field(tmp_path_factory, field, value):
    cam = dict(GOOD, **{field: value})
    p = tmp_path_factory.mktemp("c") / "calibration.json"
    p.write_text(json.dumps({"cameras": [cam], "units": "m"}))
    try:
        cams = read_calibration(p)
    except InputError:
        return
    assert_valid_cameras(cams)
    if field != "name":  # the unmutated fields come through as written
        for key in set(GOOD) - {field, "name", "dist"}:
            assert np.allclose(np.asarray(getattr(cams[0], key), float), np.asarray(GOOD[key], float))


@FUZZ
@given(data=st.binary(max_size=400))
def test_calibration_any_bytes(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("c") / "calibration.json"
    p.write_bytes(data)
    try:
        cams = read_calibration(p)
    except InputError:
        return
    assert_valid_cameras(cams)


def test_calibration_checks_catch_a_bad_camera():
    """The validity checks above can fail: a reflection for R is not a rotation."""
    from types import SimpleNamespace

    import pytest

    bad = SimpleNamespace(name="c", width=4, height=4, K=np.eye(3), R=np.diag([1.0, 1.0, -1.0]),
                          t=np.zeros(3), dist=np.zeros(5), center=np.zeros(3), project=lambda x: x[:, :2])
    with pytest.raises(AssertionError):
        assert_valid_cameras([bad])


def _ply_bytes(tmp_path) -> bytes:
    import trimesh

    s = trimesh.creation.icosphere(1)
    write_mesh(tmp_path / "m.ply", s.vertices, s.faces)
    return (tmp_path / "m.ply").read_bytes()


@FUZZ
@given(cut=st.integers(0, 2000), flips=st.lists(st.tuples(st.integers(0, 3000), st.integers(0, 255)), max_size=6))
def test_mesh_reader_corrupted_ply(tmp_path_factory, cut, flips):
    tmp = tmp_path_factory.mktemp("m")
    data = bytearray(_ply_bytes(tmp))
    for pos, byte in flips:
        if pos < len(data):
            data[pos] = byte
    p = tmp / "bad.ply"
    p.write_bytes(bytes(data[: len(data) - cut]))
    try:
        assert_valid_mesh(*read_mesh(p))
    except InputError:
        pass
    try:
        assert_valid_points(*read_points(p))
    except InputError:
        pass


@FUZZ
@given(text=st.text(max_size=300))
def test_mesh_reader_any_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("m") / "x.ply"
    p.write_text("ply\n" + text)
    try:
        v, f = read_mesh(p)
    except InputError:
        return
    assert_valid_mesh(v, f)


# --- the scene-directory loader: random trees of plausible names with random contents ---------
_SCENE_PATHS = ["calibration.json", "scene.json", "videos/cam00.mp4", "images/cam00/000000.png",
                "images/cam00/000001.png", "images/cam01/000000.png", "masks/cam00/000000.png",
                "background/cam00.png", "background/cam00.mp4", "gt/meshes/000000.ply"]


def _calibration_text(n_cams: int) -> str:
    cams = [dict(GOOD, name=f"cam{i:02d}") for i in range(n_cams)]
    return json.dumps({"cameras": cams, "units": "m"})


@FUZZ
@given(files=st.dictionaries(st.sampled_from(_SCENE_PATHS),
                             st.one_of(st.binary(max_size=64), st.sampled_from(["png", "calib1", "calib2", "meta"])),
                             max_size=7))
def test_scene_loader_any_tree(tmp_path_factory, files):
    import cv2
    from mvtrack.recon.scene import Scene

    root = tmp_path_factory.mktemp("scene")
    for rel, content in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if content == "png":
            p.write_bytes(cv2.imencode(".png", np.zeros((48, 64, 3), np.uint8))[1].tobytes())
        elif content in ("calib1", "calib2"):
            p.write_text(_calibration_text(int(content[-1])))
        elif content == "meta":
            p.write_text(json.dumps({"fps": 25, "volume": {"min": [0, 0, 0], "max": [1, 1, 1]}}))
        else:
            p.write_bytes(content)
    try:
        scene = Scene.open(root)
    except InputError:
        return
    try:  # whatever opens has valid cameras, and reads its first frame at their size or fails with our error
        assert_valid_cameras(scene.cameras)
        assert scene.n_frames >= 1
        for cam in scene.cameras:
            if scene.has_frames:
                img = scene.frame(cam.name, 0)
                assert img.shape == (cam.height, cam.width, 3) and img.dtype == np.uint8
    except InputError:
        pass
    finally:
        scene.close()
