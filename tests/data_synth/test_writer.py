"""The written scene directory: exactly the documented files, and it reads back."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from mvtrack.checks import InputError
from mvtrack.data_synth.rigs import ring_rig
from mvtrack.data_synth.scenes import make_scene
from mvtrack.data_synth.writer import write_scene
from mvtrack.recon.calibration import read_calibration
from mvtrack.recon.fileio import read_mask, read_png
from mvtrack.recon.meshio import read_mesh
from mvtrack.recon.raster import silhouette

T, CAMS = 3, ("cam00", "cam01")


def _expected(formats):
    files = {"calibration.json", "scene.json"}
    for c in CAMS:
        files.add(f"background/{c}.png")
        if "mp4" in formats:
            files.add(f"videos/{c}.mp4")
        for t in range(T):
            if "png" in formats:
                files.add(f"images/{c}/{t:06d}.png")
            files |= {f"masks/{c}/{t:06d}.png", f"gt/masks/{c}/{t:06d}.png"}
    files |= {f"gt/meshes/{t:06d}.ply" for t in range(T)}
    return files


def _files(root: Path):
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def scene():
    s = make_scene("balls", n_frames=T)
    return s, ring_rig(2, width=160, height=120, volume=s.volume)


def test_layout_and_read_back(tmp_path, scene):
    truth, cams = scene
    root = write_scene(tmp_path / "s", truth, cams, degrade="shadows=0.5", seed=4)
    assert _files(root) == _expected(("mp4", "png"))
    got = read_calibration(root / "calibration.json")
    assert [c.name for c in got] == list(CAMS)
    for a, b in zip(got, cams, strict=True):  # no calibration jitter: exact round trip
        assert np.array_equal(a.K, b.K) and np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)
    meta = json.loads((root / "scene.json").read_text())
    assert meta["fps"] == truth.fps and meta["n_frames"] == T and meta["up"] == "z"
    assert np.allclose(meta["volume"]["min"], truth.volume[0])
    assert meta["provenance"]["degradations"] == {"shadows": 0.5} and meta["provenance"]["seed"] == 4
    for t in range(T):
        v, f = read_mesh(root / f"gt/meshes/{t:06d}.ply")
        assert np.array_equal(f, truth.faces)  # same faces, same vertex order, every frame
        assert np.abs(v - truth.vertices[t]).max() < 1e-6  # float32 storage: 1 um
        for c in cams:
            gt = read_mask(root / f"gt/masks/{c.name}/{t:06d}.png", shape=(120, 160))
            assert np.array_equal(gt, silhouette(c, truth.vertices[t], truth.faces))
            # no mask degradations: the given masks are the exact ones
            assert np.array_equal(read_mask(root / f"masks/{c.name}/{t:06d}.png"), gt)
    cap = cv2.VideoCapture(str(root / "videos/cam00.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == T
    # png frames are lossless: the first frame's background equals the plate off the shadow
    img = read_png(root / "images/cam00/000000.png")
    plate = read_png(root / "background/cam00.png")
    gt = read_mask(root / "gt/masks/cam00/000000.png")
    assert (img[~gt] == plate[~gt]).all(axis=1).mean() > 0.9


def test_same_seed_same_files_any_worker_count(tmp_path, scene):
    truth, cams = scene
    opts = dict(degrade="occluders=0.5,mask_noise=0.5,mask_holes=0.5,calib_jitter=1", formats=("png",), seed=7)
    a = write_scene(tmp_path / "a", truth, cams, workers=1, **opts)
    b = write_scene(tmp_path / "b", truth, cams, workers=2, **opts)
    assert _files(a) == _files(b) == _expected(("png",))
    for rel in _files(a):
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    # the jittered calibration differs from the truth; one of the two cameras has a pillar
    got = read_calibration(a / "calibration.json")
    assert any(not np.allclose(g.R, c.R) for g, c in zip(got, cams, strict=True))
    meta = json.loads((a / "scene.json").read_text())
    occ = [o["camera"] for o in meta["provenance"]["occluders"]]
    assert len(occ) == 1


def test_bad_arguments(tmp_path, scene):
    truth, cams = scene
    with pytest.raises(ValueError, match="formats"):
        write_scene(tmp_path / "x", truth, cams, formats=("avi",))
    with pytest.raises(ValueError, match="unknown"):
        write_scene(tmp_path / "x", truth, cams, degrade="fog=1")
    with pytest.raises(ValueError, match="unique"):
        write_scene(tmp_path / "x", truth, [cams[0], cams[0]])


def test_rewrite_replaces_old_scene_and_refuses_foreign_dirs(tmp_path, scene):
    truth, cams = scene
    root = write_scene(tmp_path / "s", truth, cams, formats=("png",))
    fewer = make_scene("balls", n_frames=2)
    write_scene(root, fewer, cams[:1], formats=("mp4",))
    files = _files(root)
    # no stale frames, cameras or formats of the first scene survive
    assert not any("cam01" in f or f.startswith("images/") or "000002" in f for f in files)
    assert "videos/cam00.mp4" in files
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not empty"):
        write_scene(foreign, truth, cams)
    assert (foreign / "notes.txt").read_text() == "keep me"
