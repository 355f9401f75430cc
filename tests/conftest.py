"""Shared fixtures: small analytic cameras and meshes (no data files needed)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from mvtrack.recon.camera import Camera, look_at_rotation


def make_camera(eye, target=(0.0, 0.0, 1.0), *, name="cam", width=320, height=240, f=300.0,
                dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> Camera:
    eye = np.asarray(eye, dtype=float)
    R = look_at_rotation(eye, np.asarray(target, dtype=float))
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return Camera(name, width, height, K, np.asarray(dist, float), R, -R @ eye)


def sphere(radius=0.5, center=(0.0, 0.0, 1.0), subdivisions=4):
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(s.vertices) + np.asarray(center), np.asarray(s.faces, dtype=np.int64)


@pytest.fixture
def cam():
    return make_camera((3.0, 0.5, 1.2), name="cam00")


@pytest.fixture
def ring():
    angles = np.linspace(0, 2 * np.pi, 4, endpoint=False)
    return [make_camera((3 * np.cos(a), 3 * np.sin(a), 1.5), name=f"cam{i:02d}") for i, a in enumerate(angles)]
