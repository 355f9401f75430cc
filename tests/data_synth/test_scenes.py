"""Ground-truth scenes: determinism, fixed topology, watertight outward surfaces, separation."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.data_synth.body import body_mesh
from mvtrack.data_synth.scenes import SCENES, make_scene
from mvtrack.data_synth.skeleton import JOINT_INDEX
from scipy.spatial import cKDTree

FRAMES = 12


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene(request):
    return make_scene(request.param, n_frames=FRAMES, fps=5.0)  # 5 fps: 12 frames span 2.4 s


def test_same_seed_same_truth_other_seed_differs():
    a = make_scene("dancer", n_frames=6, seed=3)
    b = make_scene("dancer", n_frames=6, seed=3)
    c = make_scene("dancer", n_frames=6, seed=4)
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    # the seed varies the motion by a few degrees: visibly (> 1 cm somewhere), not a new dance
    d = np.linalg.norm(a.vertices - c.vertices, axis=2).max()
    assert 0.01 < d < 0.5


def test_shapes_and_dtypes(scene):
    T, V, _ = scene.vertices.shape
    assert T == FRAMES and scene.vertices.dtype == np.float64
    assert scene.faces.dtype == np.int64 and scene.object_id.shape == (V,)
    assert scene.object_id.dtype == np.int64


def test_every_frame_watertight_outward_one_component_per_object(scene):
    for t in range(0, FRAMES, 3):
        for k in range(scene.n_objects):
            sel = scene.object_id == k
            idx = np.full(scene.object_id.size, -1)
            idx[sel] = np.arange(sel.sum())
            f = idx[scene.faces[np.all(sel[scene.faces], axis=1)]]
            m = trimesh.Trimesh(scene.vertices[t][sel], f, process=False)
            assert m.is_watertight, (scene.name, t, k)
            assert m.volume > 0, "faces must be wound outward"
            assert len(m.split(only_watertight=False)) == 1
    # no face joins two objects
    assert np.all(scene.object_id[scene.faces] == scene.object_id[scene.faces[:, :1]])


def test_objects_apart_in_frame_0(scene):
    v0 = scene.vertices[0]
    for k in range(scene.n_objects):
        for j in range(k + 1, scene.n_objects):
            d, _ = cKDTree(v0[scene.object_id == j]).query(v0[scene.object_id == k])
            assert d.min() > 0.005, f"{scene.name}: objects {k} and {j} touch in frame 0"


def test_on_floor_and_inside_volume(scene):
    lo, hi = scene.volume
    v = scene.vertices.reshape(-1, 3)
    assert np.all(v >= lo) and np.all(v <= hi)
    # bodies stand on the floor every frame (1 mm: the per-frame lift is exact up to rounding)
    assert scene.vertices[..., 2].min() > -1e-9
    if scene.name != "balls":
        body = scene.vertices[:, scene.object_id == 0]
        assert np.abs(body[..., 2].min(axis=1)).max() < 1e-3


def test_balls_three_components():
    s = make_scene("balls", n_frames=2)
    m = trimesh.Trimesh(s.vertices[0], s.faces, process=False)
    labels = trimesh.graph.connected_component_labels(m.face_adjacency, node_count=len(s.faces))
    assert len(np.unique(labels)) == 3 and s.n_objects == 3


def test_dancer_body_size_and_speed():
    s = make_scene("dancer", n_frames=60)
    assert 4500 <= s.vertices.shape[1] <= 6000
    assert 1.70 <= s.height <= 1.80
    # fast limbs: the fastest vertex moves 0.08-0.25 m between frames at its peak
    speed = np.linalg.norm(np.diff(s.vertices, axis=0), axis=2).max(axis=1)
    assert 0.08 < speed.max() < 0.25


def test_dancer_arms_cross_in_front_of_torso():
    s = make_scene("dancer", n_frames=60)
    w = body_mesh().weights.argmax(axis=1)
    lh = s.vertices[:, w == JOINT_INDEX["l_wrist"]].mean(axis=1)
    rh = s.vertices[:, w == JOINT_INDEX["r_wrist"]].mean(axis=1)
    # left wrist (left = +x at rest) crossed to the right of the right wrist, both in front of
    # the chest (chest surface at y ~ -0.13 m; subject faces -y), in some frames
    crossed = (lh[:, 0] < rh[:, 0] - 0.05) & (lh[:, 1] < -0.15) & (rh[:, 1] < -0.15)
    assert crossed[0] == False and crossed.sum() >= 5  # noqa: E712


def test_unknown_scene_and_bad_frames():
    with pytest.raises(ValueError, match="known"):
        make_scene("nope")
    with pytest.raises(ValueError, match="n_frames"):
        make_scene("dancer", n_frames=0)


def test_scene_from_sequence_y_up_components_and_errors():
    from mvtrack.data_synth.scenes import scene_from_sequence
    from mvtrack.data_synth.shapes import icosphere

    v, f = icosphere(0.2, subdivisions=1)
    two = np.concatenate([v, v + [1.0, 0.0, 0.0]])  # two spheres side by side (y up data)
    faces = np.concatenate([f, f + len(v)])
    seq = np.stack([two, two + [0.0, 0.5, 0.0], two + [0.0, 1.0, 0.0]])
    s = scene_from_sequence(seq, faces, up="y", scale=2.0, n_frames=2)
    assert s.n_frames == 2 and s.n_objects == 2
    assert np.array_equal(s.object_id, np.repeat([0, 1], len(v)))
    # y up became z up, scaled by 2: frame 1 is 1 m higher; frame 0 on the floor, centred
    assert np.isclose(s.vertices[1, :, 2].min() - s.vertices[0, :, 2].min(), 1.0)
    assert abs(s.vertices[0, :, 2].min()) < 1e-12
    assert np.allclose(s.vertices[0].mean(axis=0)[:2], 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="up"):
        scene_from_sequence(seq, faces, up="x")
    with pytest.raises(ValueError, match="faces"):
        scene_from_sequence(seq, faces + 1000)
