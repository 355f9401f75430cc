"""Small analytic rigs and shapes for the recon tests (until and besides data_synth)."""

from __future__ import annotations

import numpy as np
import trimesh
from mvtrack.recon.camera import Camera, look_at_rotation
from mvtrack.recon.raster import silhouette


def ring(
    n: int = 8,
    width: int = 160,
    height: int = 120,
    *,
    radius: float = 3.0,
    z: float = 1.5,
    target=(0.0, 0.0, 0.8),
    fov_deg: float = 50.0,
    dist=None,
    jitter: float = 0.0,
    seed: int = 0,
) -> list[Camera]:
    """``n`` cameras on a horizontal circle looking at ``target`` (metres, world z up)."""
    rng = np.random.default_rng(seed)
    f = 0.5 * width / np.tan(np.radians(fov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + jitter * rng.standard_normal()
        eye = np.array([radius * np.cos(a), radius * np.sin(a), z + jitter * rng.standard_normal()])
        R = look_at_rotation(eye, np.asarray(target, dtype=float))
        cams.append(
            Camera(
                f"cam{i:02d}", width, height, K, np.zeros(5) if dist is None else dist, R, -R @ eye
            )
        )
    return cams


def sphere(center=(0.0, 0.0, 0.8), radius: float = 0.4, subdivisions: int = 4):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces, dtype=np.int64)


def box(center=(0.0, 0.0, 0.8), extents=(0.5, 0.3, 0.9)):
    m = trimesh.creation.box(extents=extents)
    return np.asarray(m.vertices) + np.asarray(center), np.asarray(m.faces, dtype=np.int64)


def masks_of(cameras, vertices, faces):
    return [silhouette(c, vertices, faces) for c in cameras]


def plate_texture(height: int, width: int, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 smooth random studio background (floor/wall texture)."""
    import cv2

    rng = np.random.default_rng(seed)
    small = rng.uniform(90, 200, size=(height // 8 + 1, width // 8 + 1, 3)).astype(np.float32)
    big = cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(big, 0, 255).astype(np.uint8)


def write_scene(
    root,
    cameras,
    masks_per_frame,
    *,
    colour=None,
    videos=False,
    background=None,
    given_masks=False,
    gt_masks=False,
    volume=None,
    fps=25.0,
):
    """Write a scene directory.

    masks_per_frame : list over T of list over C of (H, W) bool
    colour : list over T of list over C of (H, W, 3) uint8 RGB, or None
    background : list over C of (H, W, 3) uint8 (png plates) or of (N, H, W, 3) (mp4 plates)
    """
    import json
    from pathlib import Path

    import cv2
    from mvtrack.recon.calibration import write_calibration
    from mvtrack.recon.fileio import write_png
    from mvtrack.recon.layout import SceneLayout

    root = Path(root)
    lay = SceneLayout(root)
    write_calibration(lay.calibration, cameras)
    meta = {"fps": fps, "n_frames": len(masks_per_frame), "up": "z"}
    if volume is not None:
        meta["volume"] = {"min": list(map(float, volume[0])), "max": list(map(float, volume[1]))}
    lay.scene_json.write_text(json.dumps(meta))

    def write_video(path, frames):
        path.parent.mkdir(parents=True, exist_ok=True)
        h, w = frames[0].shape[:2]
        vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for img in frames:
            vw.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        vw.release()

    for c, cam in enumerate(cameras):
        for t, masks in enumerate(masks_per_frame):
            if given_masks:
                write_png(lay.mask(cam.name, t), masks[c])
            if gt_masks:
                write_png(lay.gt_mask(cam.name, t), masks[c])
            if colour is not None and not videos:
                write_png(lay.image(cam.name, t), colour[t][c])
        if colour is not None and videos:
            write_video(lay.video(cam.name), [colour[t][c] for t in range(len(colour))])
        if background is not None:
            plate = np.asarray(background[c])
            if plate.ndim == 3:
                write_png(lay.background_image(cam.name), plate)
            else:
                write_video(lay.background_video(cam.name), list(plate))
    return root
