"""Where eval finds its inputs in the run and scene directories, and how it writes its tables.

Meshes: ``run/track/NNNNNN.ply`` (``what="track"``), ``run/track_em/NNNNNN.ply`` (``"track_em"``,
the EM meshes kept when silhouette refinement is on), ``run/recon/NNNNNN.ply`` (``"recon"``) or
``scene/gt/meshes/NNNNNN.ply`` (``"gt"``). Input silhouettes, the first source that has a
directory for every camera: ``run/silhouettes/<cam>/``, ``scene/masks/<cam>/``,
``scene/gt/masks/<cam>/``. Cameras and colour frames come from ``recon.scene.Scene``.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mvtrack.checks import InputError
from mvtrack.eval.silhouette import SilhouetteTable
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import atomic_path, read_mask
from mvtrack.recon.layout import RunLayout, SceneLayout, frame_name

__all__ = [
    "WHATS",
    "resolve_scene",
    "mesh_dir",
    "mesh_frames",
    "MaskSource",
    "find_mask_source",
    "write_silhouette_csv",
    "read_silhouette_csv",
    "flagged_frames",
]

WHATS = ("track", "recon", "gt", "track_em")  # track_em: the EM meshes before silhouette refinement
_MESH_NAME = re.compile(r"^(\d{6})\.ply$")  # excludes recon's NNNNNN.points.ply


def resolve_scene(run_root: str | Path, scene: str | Path | None) -> Path:
    """The scene directory of a run: ``scene`` if given, else run.json's ``"scene"``.

    A relative path from run.json is tried against the current directory, then against the run
    directory.

    Raises
    ------
    InputError
        No scene given or recorded, or the directory has no calibration.json.
    """
    run_root = Path(run_root)
    if scene is None:
        recorded = RunLayout(run_root).record().scene
        if not recorded:
            raise InputError(f"{run_root}: no scene recorded in run.json; pass --scene SCENE")
        scene = Path(recorded)
        if not scene.is_absolute() and not scene.is_dir() and (run_root / scene).is_dir():
            scene = run_root / scene
    scene = Path(scene)
    if not SceneLayout(scene).calibration.is_file():
        raise InputError(f"{scene}: not a scene directory (no calibration.json)")
    return scene


def mesh_dir(run_root: str | Path, scene_root: str | Path, what: str) -> Path:
    """Directory holding the ``NNNNNN.ply`` meshes of ``what`` (one of ``WHATS``)."""
    if what not in WHATS:
        raise ValueError(f"what: expected one of {WHATS}, got {what!r}")
    if what == "gt":
        return SceneLayout(scene_root).gt_meshes_dir
    return RunLayout(run_root).mesh_dir(what)


def mesh_frames(directory: str | Path) -> list[int]:
    """Sorted frame numbers of the ``NNNNNN.ply`` files in ``directory``.

    Raises
    ------
    InputError
        The directory is missing or holds no mesh.
    """
    directory = Path(directory)
    if not directory.is_dir():
        hint = "the scene has no ground truth" if directory.parent.name == "gt" else "has that stage been run?"
        raise InputError(f"{directory}: no such directory ({hint})")
    frames = sorted(int(m.group(1)) for p in directory.iterdir() if (m := _MESH_NAME.match(p.name)))
    if not frames:
        raise InputError(f"{directory}: no NNNNNN.ply meshes")
    return frames


@dataclass(frozen=True)
class MaskSource:
    """Input silhouettes: ``root/<camera>/NNNNNN.png``.

    Attributes
    ----------
    root : Path
    kind : str
        ``"run silhouettes"``, ``"scene masks"`` or ``"ground-truth masks"``.
    """

    root: Path
    kind: str

    def read(self, camera: Camera, frame: int) -> np.ndarray:
        """(H, W) bool silhouette of ``camera`` at ``frame`` (size checked against the camera)."""
        path = self.root / camera.name / frame_name(frame)
        if not path.is_file():
            raise InputError(f"{path}: {self.kind} missing for camera {camera.name!r}, frame {frame}")
        return read_mask(path, shape=(camera.height, camera.width))


def find_mask_source(run_root: str | Path, scene_root: str | Path, cameras: Sequence[Camera]) -> MaskSource:
    """The first silhouette source with a directory for every camera (see the module docstring).

    Raises
    ------
    InputError
        No source covers all cameras.
    """
    scene = SceneLayout(scene_root)
    candidates = [
        (RunLayout(run_root).silhouettes_dir, "run silhouettes"),
        (scene.masks_dir, "scene masks"),
        (scene.gt_masks_dir, "ground-truth masks"),
    ]
    for root, kind in candidates:
        if all((root / c.name).is_dir() for c in cameras):
            return MaskSource(root, kind)
    tried = ", ".join(str(r) for r, _ in candidates)
    raise InputError(f"no input silhouettes for every camera; looked for <camera>/ folders in {tried}")


_CSV_HEADER = ("frame", "camera", "error", "fp_px", "fn_px", "iou")


def write_silhouette_csv(path: str | Path, table: SilhouetteTable) -> None:
    """``frame,camera,error,fp_px,fn_px,iou``, one row per (frame, camera), atomically.

    ``error`` and ``iou`` are fractions with 8 decimals; an undefined error (empty input
    silhouette) is written as ``nan``.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_HEADER)
    for frame, cam, err, fp, fn, iou in table.rows():
        w.writerow([frame, cam, "nan" if not np.isfinite(err) else f"{err:.8f}", fp, fn, f"{iou:.8f}"])
    with atomic_path(path) as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")


def read_silhouette_csv(path: str | Path) -> list[dict]:
    """Rows of a ``silhouette_error.csv`` as dicts with typed values (frame, camera, error, ...)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != _CSV_HEADER:
            raise InputError(f"{path}: expected columns {_CSV_HEADER}, got {reader.fieldnames}")
        return [
            {
                "frame": int(r["frame"]),
                "camera": r["camera"],
                "error": float(r["error"]),
                "fp_px": int(r["fp_px"]),
                "fn_px": int(r["fn_px"]),
                "iou": float(r["iou"]),
            }
            for r in reader
        ]


FLAGGED = {"recon": ("empty",), "track": ("no_data", "diverged")}
_DEFAULT_REASON = {"empty": "empty visual hull", "no_data": "no observations: last good pose held"}


def flagged_frames(run_root: str | Path) -> list[dict]:
    """Frames the stages flagged in ``run.json`` (empty hull, no observations, divergence, an
    empty silhouette in some camera), from ``RunRecord`` (a resumed frame keeps its status).

    Returns
    -------
    list of dict
        ``frame``, ``stage``, ``status``, ``reason`` — sorted by frame; empty without run.json.
    """
    record = RunLayout(run_root).record()
    out = []
    for stage, bad in FLAGGED.items():
        for f in record.frames(stage):
            if f.empty_silhouettes and f.status == "done":
                out.append({"frame": f.frame, "stage": stage, "status": "empty_silhouette",
                            "reason": f"empty silhouette in {', '.join(f.empty_silhouettes)}: camera ignored "
                                      "in this frame"})
            if f.status in bad:
                out.append({"frame": f.frame, "stage": stage, "status": f.status,
                            "reason": f.reason or _DEFAULT_REASON.get(f.status, "")})
    return sorted(out, key=lambda r: (r["frame"], r["stage"]))
