"""A run directory as a Rerun recording (``mvtrack view``; needs the ``view`` extra, rerun-sdk).

Entities, on the ``frame`` timeline (sequence = frame number):

- ``world``: z-up world (``ViewCoordinates.RIGHT_HAND_Z_UP``), metres.
- ``world/cameras/<cam>``: the camera pose (``Transform3D``, camera-to-world) and, at
  ``world/cameras/<cam>/image``, its ``Pinhole`` (OpenCV axes, RDF) with the video frame
  (JPEG-encoded) and, at ``.../image/silhouette``, the input silhouette (``SegmentationImage``).
- ``world/hull``: the frame's visual hull (``recon/NNNNNN.ply``).
- ``world/tracked``: the tracked mesh, faces logged once (static), points, normals and vertex
  colours per frame.
- ``world/truth``: the ground-truth mesh, when the scene has ``gt/meshes``.
- ``silhouette_error/<cam>``: the tracked mesh's silhouette error in percent
  (``eval/silhouette_error.csv``), one time series per camera.

Rerun's pixel coordinates put the top-left corner of the image at (0, 0), ours put the centre of
the top-left pixel there (docs/conventions.md): the Pinhole's principal point is ``cx + 0.5, cy + 0.5``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvtrack.checks import InputError
from mvtrack.exports import RunSequence, run_colour
from mvtrack.recon.colour import to_uint8
from mvtrack.recon.layout import RunLayout

__all__ = ["TIMELINE", "RecordingSummary", "camera_pinhole_matrix", "record_run"]

TIMELINE = "frame"
JPEG_QUALITY = 85  # the video frames: 85 keeps the textures readable at a tenth of the raw size
_SILHOUETTE_RGBA = (255, 64, 160, 110)  # translucent magenta over the video frame


@dataclass
class RecordingSummary:
    """What ``record_run`` logged.

    Attributes
    ----------
    frames : list of int
    entities : list of str
        Entity paths logged.
    notes : list of str
        Parts left out and why (no eval table, no ground truth, no colour frames).
    """

    frames: list[int]
    entities: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def camera_pinhole_matrix(camera) -> np.ndarray:
    """(3, 3) float64 ``image_from_camera`` for Rerun: our K with the principal point shifted by +0.5 px."""
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return K


def _read_error_table(path: Path) -> dict[tuple[int, str], float]:
    from mvtrack.eval.io import read_silhouette_csv

    return {(int(r["frame"]), r["camera"]): float(r["error"]) for r in read_silhouette_csv(path)}


def record_run(rec, run_root: str | Path, scene, *, seq: RunSequence | None, hull_frames: list[int],
               colour: bool = True, bar=None) -> RecordingSummary:
    """Log a run into a Rerun ``RecordingStream``.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Already connected to a sink (file or viewer).
    run_root : path
        The run directory.
    scene : recon.scene.Scene
        Its scene: cameras, colour frames, ground truth.
    seq : RunSequence, optional
        The tracked sequence (frames to show); None shows the hulls of ``hull_frames``.
    hull_frames : list of int
        Frames with a ``recon/NNNNNN.ply``, shown where they meet the frames shown.
    colour : bool
        Colour the tracked mesh from the videos (``exports.run_colour``, cached).
    bar : tqdm, optional
        Advanced once per frame logged.
    """
    import rerun as rr

    from mvtrack.eval.io import find_mask_source
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.meshio import read_mesh

    layout = RunLayout(run_root)
    frames = [int(t) for t in (seq.frames if seq is not None else hull_frames)]
    if not frames:
        raise InputError(f"{run_root}: nothing to show (no tracked sequence and no recon/NNNNNN.ply)")
    summary = RecordingSummary(frames)

    def log(path, *items, static=False):
        rec.log(path, *items, static=static)
        if path not in summary.entities:
            summary.entities.append(path)

    log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log("world/cameras", rr.AnnotationContext([(1, "silhouette", _SILHOUETTE_RGBA)]), static=True)
    for cam in scene.cameras:
        base = f"world/cameras/{cam.name}"
        log(base, rr.Transform3D(translation=cam.center, mat3x3=cam.R.T), static=True)
        log(f"{base}/image", rr.Pinhole(image_from_camera=camera_pinhole_matrix(cam),
                                        resolution=[cam.width, cam.height], camera_xyz=rr.ViewCoordinates.RDF,
                                        image_plane_distance=0.5), static=True)
        log(f"silhouette_error/{cam.name}", rr.SeriesLines(names=f"{cam.name} silhouette error %"), static=True)

    try:
        masks = find_mask_source(run_root, scene.root, scene.cameras)
    except InputError as exc:
        masks = None
        summary.notes.append(f"no silhouettes shown: {exc}")
    csv = layout.eval_dir / "silhouette_error.csv"
    errors = _read_error_table(csv) if csv.is_file() else {}
    if not errors:
        summary.notes.append(f"no silhouette error series: {csv} missing (run `mvtrack eval {run_root}`)")
    if not scene.has_frames:
        summary.notes.append(f"{scene.root}: no colour frames; the cameras show silhouettes only")
    colours = None
    if seq is not None:
        log("world/tracked", rr.Mesh3D.from_fields(triangle_indices=seq.faces.astype(np.uint32)), static=True)
        if colour and scene.has_frames:
            colours = run_colour(run_root, seq, scene)
        elif colour:
            summary.notes.append("tracked mesh not coloured: the scene has no colour frames")
    gt_faces = None
    if scene.has_gt_meshes:
        gt_faces = scene.gt_mesh(frames[0])[1]
        log("world/truth", rr.Mesh3D.from_fields(triangle_indices=gt_faces.astype(np.uint32),
                                                   albedo_factor=[200, 200, 200, 255]), static=True)
    else:
        summary.notes.append("no ground truth in the scene (gt/meshes)")

    hulls = set(hull_frames)
    for i, t in enumerate(frames):
        rec.set_time(TIMELINE, sequence=t)
        for cam in scene.cameras:
            base = f"world/cameras/{cam.name}/image"
            if scene.has_frames:
                log(base, rr.Image(scene.frame(cam.name, t)).compress(jpeg_quality=JPEG_QUALITY))
            if masks is not None:
                log(f"{base}/silhouette", rr.SegmentationImage(masks.read(cam, t).astype(np.uint8), opacity=0.5))
            if (t, cam.name) in errors and np.isfinite(errors[(t, cam.name)]):
                log(f"silhouette_error/{cam.name}", rr.Scalars(100.0 * errors[(t, cam.name)]))
        if t in hulls:
            hv, hf, hn = read_mesh(layout.recon_mesh(t), with_normals=True)
            log("world/hull", rr.Mesh3D(vertex_positions=hv.astype(np.float32), triangle_indices=hf.astype(np.uint32),
                                        vertex_normals=hn.astype(np.float32), albedo_factor=[120, 170, 255, 90]))
        if seq is not None:
            fields = {"vertex_positions": seq.vertices[i].astype(np.float32),
                      "vertex_normals": vertex_normals(seq.vertices[i], seq.faces).astype(np.float32)}
            if colours is not None:
                fields["vertex_colors"] = to_uint8(colours.colours[i])
            log("world/tracked", rr.Mesh3D.from_fields(**fields))
        if gt_faces is not None:
            log("world/truth", rr.Mesh3D.from_fields(vertex_positions=scene.gt_mesh(t)[0].astype(np.float32)))
        if bar is not None:
            bar.update()
    return summary
