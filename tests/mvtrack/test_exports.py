import json
import struct

import numpy as np
import pytest
from mvtrack.checks import InputError

from mvtrack.exports import read_glb_frames, read_pc2, write_glb, write_pc2
from tests.conftest import sphere


def _sequence(T=6):
    v, f = sphere(subdivisions=2)
    t = np.arange(T)[:, None, None]
    return v[None] + 0.05 * t * np.array([1.0, 0.0, 0.5]), f


def test_pc2_round_trip_and_header(tmp_path):
    V, _ = _sequence()
    write_pc2(tmp_path / "s.pc2", V)
    back = read_pc2(tmp_path / "s.pc2")
    # float32 storage: 1e-6 m on positions of a few metres
    assert back.shape == V.shape and np.abs(back - V).max() < 1e-6
    header = (tmp_path / "s.pc2").read_bytes()
    magic, version, n_points, start, rate, n_samples = struct.unpack_from("<12siiffi", header)
    assert (magic, version, n_points, n_samples) == (b"POINTCACHE2\0", 1, V.shape[1], V.shape[0])


def test_pc2_truncated_is_an_input_error(tmp_path):
    V, _ = _sequence()
    write_pc2(tmp_path / "s.pc2", V)
    data = (tmp_path / "s.pc2").read_bytes()
    (tmp_path / "s.pc2").write_bytes(data[:-7])
    with pytest.raises(InputError, match="s.pc2: size"):
        read_pc2(tmp_path / "s.pc2")


def test_glb_round_trip_frames_and_animation(tmp_path):
    V, f = _sequence(T=5)
    write_glb(tmp_path / "s.glb", V, f, fps=25.0)
    frames, faces = read_glb_frames(tmp_path / "s.glb")
    assert np.array_equal(faces, f)
    assert np.abs(frames - V).max() < 1e-6
    data = (tmp_path / "s.glb").read_bytes()
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jlen])
    anim = doc["animations"][0]
    assert anim["samplers"][0]["interpolation"] == "STEP"
    times = doc["accessors"][anim["samplers"][0]["input"]]
    assert times["count"] == 5 and times["max"][0] == pytest.approx(4 / 25.0)


def test_glb_loads_in_trimesh(tmp_path):
    import trimesh

    V, f = _sequence(T=3)
    write_glb(tmp_path / "s.glb", V, f)
    scene = trimesh.load(tmp_path / "s.glb", process=False)
    (mesh,) = scene.geometry.values()
    assert len(mesh.faces) == len(f) and len(mesh.vertices) == V.shape[1]
