"""A tiny scene and run directory on disk: a moving sphere, 3 cameras, exact masks, a track."""

from __future__ import annotations

import numpy as np
import pytest
from mvtrack.recon.calibration import write_calibration
from mvtrack.recon.fileio import write_json, write_png
from mvtrack.recon.layout import RunLayout, SceneLayout
from mvtrack.recon.meshio import write_mesh
from mvtrack.recon.raster import silhouette

from tests.conftest import make_camera, sphere

N_FRAMES = 5
TRACK_OFFSET = np.array([0.0, 0.015, 0.0])  # the "tracked" mesh is the truth shifted by 1.5 cm


def write_tiny_scene(root):
    """Write scene/ and run/ under ``root``.

    Returns (scene layout, run layout, cameras, truth vertices (T, V, 3), faces (F, 3)).
    """
    scene, run = SceneLayout(root / "scene"), RunLayout(root / "run")
    angles = np.linspace(0, 2 * np.pi, 3, endpoint=False)
    cams = [
        make_camera(
            (2.5 * np.cos(a), 2.5 * np.sin(a), 1.3),
            name=f"cam{i:02d}",
            width=96,
            height=72,
            f=90.0,
            dist=(-0.2, 0.05, 0, 0, 0) if i == 1 else (0, 0, 0, 0, 0),
        )
        for i, a in enumerate(angles)
    ]
    write_calibration(scene.calibration, cams)
    write_json(scene.scene_json, {"fps": 10.0})
    v0, f = sphere(0.35, center=(0.0, 0.0, 1.0), subdivisions=2)
    truth = np.stack([v0 + [0.03 * t, 0.0, 0.01 * t] for t in range(N_FRAMES)])
    rng = np.random.default_rng(0)
    for t in range(N_FRAMES):
        write_mesh(scene.gt_mesh(t), truth[t], f)
        write_mesh(run.track_mesh(t), truth[t] + TRACK_OFFSET, f)
        for c in cams:
            mask = silhouette(c, truth[t], f)
            write_png(scene.gt_mask(c.name, t), mask)
            img = rng.integers(0, 60, size=(c.height, c.width, 3), dtype=np.uint8)
            img[mask] = (200, 160, 120)
            write_png(scene.image(c.name, t), img)
    write_json(run.run_json, {"scene": str(scene.root)})
    return scene, run, cams, truth, f


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_scene(tmp_path_factory.mktemp("eval"))
