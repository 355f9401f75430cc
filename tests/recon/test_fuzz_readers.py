"""Fuzzing the readers of user files: any input loads or raises the project's own error type.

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

GOOD = {"name": "cam00", "width": 64, "height": 48, "K": [[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]],
        "dist": [0, 0, 0, 0, 0], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 2]}


@FUZZ
@given(doc=json_values)
def test_calibration_any_json(tmp_path_factory, doc):
    p = tmp_path_factory.mktemp("c") / "calibration.json"
    p.write_text(json.dumps(doc))
    try:
        read_calibration(p)
    except InputError:
        pass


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
    assert np.all(np.isfinite(cams[0].K))  # whatever loads is a valid camera


@FUZZ
@given(data=st.binary(max_size=400))
def test_calibration_any_bytes(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("c") / "calibration.json"
    p.write_bytes(data)
    try:
        read_calibration(p)
    except InputError:
        pass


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
    for reader in (read_mesh, read_points):
        try:
            reader(p)
        except InputError:
            pass


@FUZZ
@given(text=st.text(max_size=300))
def test_mesh_reader_any_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("m") / "x.ply"
    p.write_text("ply\n" + text)
    try:
        read_mesh(p)
    except InputError:
        pass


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
    try:  # whatever opens must read its first frame or fail with our error
        for cam in scene.cameras:
            if scene.has_frames:
                scene.frame(cam.name, 0)
    except InputError:
        pass
    finally:
        scene.close()
