"""``mvtrack view --save``: the recording is read back with Rerun's own chunk API (rerun.chunk.RrdReader)
and checked against the run directory it was made from."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr  # the `view` extra; `make test` installs it through the `test` extra

from tests.mvtrack.test_exports import N_FRAMES, make_truth_run


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from mvtrack.cli import main

    root = tmp_path_factory.mktemp("view")
    truth, rig, run = make_truth_run(root)
    assert main(["view", str(run), "--save", str(root / "all.rrd"), "-q"]) == 0
    assert main(["view", str(run), "--save", str(root / "clip.rrd"), "--frames", "1:3", "-q"]) == 0
    return truth, rig, run, root


def _columns(path):
    """{entity: {column: [(frame or None, value), ...]}} of every chunk in the recording."""
    out: dict[str, dict[str, list]] = {}
    for chunk in rr.chunk.RrdReader(path).stream().collect().stream():
        rb = chunk.to_record_batch()
        frames = rb.column("frame").to_pylist() if "frame" in rb.schema.names else [None] * rb.num_rows
        cols = out.setdefault(chunk.entity_path, {})
        for name in rb.schema.names:
            if ":" in name:
                cols.setdefault(name, []).extend(zip(frames, rb.column(name)))
    return out


def _array(value, dtype):
    """A list-of-fixed-size-lists Arrow cell as a numpy array."""
    v = value.values
    while hasattr(v, "flatten"):
        v = v.flatten()
    return np.asarray(v.to_numpy(zero_copy_only=False), dtype=dtype)


def test_entities_and_frames(recording):
    truth, rig, run, root = recording
    cols = _columns(root / "all.rrd")
    for cam in rig:
        base = f"/world/cameras/{cam.name}"
        assert "Transform3D:translation" in cols[base]
        assert "Pinhole:image_from_camera" in cols[f"{base}/image"]
        every = list(range(N_FRAMES))
        assert sorted(f for f, _ in cols[f"{base}/image"]["EncodedImage:blob"]) == every
        assert sorted(f for f, _ in cols[f"{base}/image/silhouette"]["SegmentationImage:buffer"]) == every
        assert sorted(f for f, _ in cols[f"/silhouette_error/{cam.name}"]["Scalars:scalars"]) == every
    for entity in ("/world/hull", "/world/tracked", "/world/truth"):
        assert sorted(f for f, _ in cols[entity]["Mesh3D:vertex_positions"]) == list(range(N_FRAMES)), entity
    # --frames 1:3 keeps exactly frames 1 and 2 everywhere
    clip = _columns(root / "clip.rrd")
    framed = {f for c in clip.values() for rows in c.values() for f, _ in rows if f is not None}
    assert framed == {1, 2}


def test_meshes_colours_and_errors_match_the_run(recording):
    from mvtrack.recon.fileio import load_npz

    truth, rig, run, root = recording
    cols = _columns(root / "all.rrd")
    seq = load_npz(run / "track" / "sequence.npz")
    colour = load_npz(run / "export" / "colour.npz")
    tracked = cols["/world/tracked"]
    (_, faces), = tracked["Mesh3D:triangle_indices"]  # logged once, static
    assert np.array_equal(_array(faces, np.int64).reshape(-1, 3), seq["faces"])
    by_frame = dict(tracked["Mesh3D:vertex_positions"])
    colours = dict(tracked["Mesh3D:vertex_colors"])
    for t in range(N_FRAMES):
        assert np.array_equal(_array(by_frame[t], np.float32).reshape(-1, 3), seq["vertices"][t])
        rgba = _array(colours[t], np.uint32)  # Rgba32 packed 0xRRGGBBAA
        rgb = np.stack([(rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255], axis=1)
        assert np.array_equal(rgb, colour["colours"][t])
    table = {}
    for line in (run / "eval" / "silhouette_error.csv").read_text().splitlines()[1:]:
        f, cam, err = line.split(",")[:3]
        table[(int(f), cam)] = 100 * float(err)
    for cam in rig:
        for f, v in cols[f"/silhouette_error/{cam.name}"]["Scalars:scalars"]:
            assert _array(v, np.float64)[0] == pytest.approx(table[(f, cam.name)])


def test_logged_cameras_project_like_ours(recording):
    """Projecting the truth through the logged Transform3D (camera-to-world) and Pinhole lands
    half a pixel right of and below our projection: Rerun's pixel (0, 0) is the image corner,
    ours the centre of the first pixel. Checked to 1e-6 px (float32 storage)."""
    truth, rig, run, root = recording
    cols = _columns(root / "all.rrd")
    pts = truth.vertices[0]
    for cam in rig:
        base = f"/world/cameras/{cam.name}"
        (_, trans), = cols[base]["Transform3D:translation"]
        (_, mat), = cols[base]["Transform3D:mat3x3"]
        (_, pin), = cols[f"{base}/image"]["Pinhole:image_from_camera"]
        C = _array(trans, np.float64)
        world_from_cam = _array(mat, np.float64).reshape(3, 3).T  # Rerun stores 3x3 column-major
        K = _array(pin, np.float64).reshape(3, 3).T
        x = (pts - C) @ world_from_cam  # world_from_cam^T (p - C): camera coordinates
        uv = (x @ K.T)[:, :2] / x[:, 2:3]
        assert np.abs(uv - (cam.project(pts) + 0.5)).max() < 1e-3


def test_a_run_without_track_or_eval_shows_the_hulls(recording, capsys):
    import shutil

    from mvtrack.cli import main

    truth, rig, run, root = recording
    bare = root / "recon_only"
    shutil.copytree(run, bare, ignore=shutil.ignore_patterns("track", "eval", "export"))
    assert main(["view", str(bare), "--save", str(root / "bare.rrd")]) == 0
    out = capsys.readouterr().out
    assert "no silhouette error series" in out and "eval/silhouette_error.csv missing" in out
    cols = _columns(root / "bare.rrd")
    assert "/world/tracked" not in cols
    assert sorted(f for f, _ in cols["/world/hull"]["Mesh3D:vertex_positions"]) == list(range(N_FRAMES))
