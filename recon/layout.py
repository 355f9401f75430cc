"""Path conventions of the scene directory (input) and the run directory (output), and the
typed view of a run's ``run.json``.

See DESIGN.md §3 and docs/formats.md. Frames are numbered from 0 and written with six digits.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mvtrack.recon.fileio import read_json

__all__ = ["frame_name", "SceneLayout", "RunLayout", "RunRecord", "FrameStatus"]


def frame_name(frame: int, suffix: str = ".png") -> str:
    """``000042.png`` for frame 42."""
    if frame < 0:
        raise ValueError(f"frame index must be >= 0, got {frame}")
    return f"{frame:06d}{suffix}"


class SceneLayout:
    """Where things live in a scene directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def calibration(self) -> Path:
        return self.root / "calibration.json"

    @property
    def scene_json(self) -> Path:
        return self.root / "scene.json"

    def video(self, camera: str) -> Path:
        return self.root / "videos" / f"{camera}.mp4"

    def image_dir(self, camera: str) -> Path:
        return self.root / "images" / camera

    def image(self, camera: str, frame: int) -> Path:
        return self.image_dir(camera) / frame_name(frame)

    def background_image(self, camera: str) -> Path:
        return self.root / "background" / f"{camera}.png"

    def background_video(self, camera: str) -> Path:
        return self.root / "background" / f"{camera}.mp4"

    @property
    def masks_dir(self) -> Path:
        return self.root / "masks"

    def mask_dir(self, camera: str) -> Path:
        return self.masks_dir / camera

    def mask(self, camera: str, frame: int) -> Path:
        return self.mask_dir(camera) / frame_name(frame)

    @property
    def gt_meshes_dir(self) -> Path:
        return self.root / "gt" / "meshes"

    def gt_mesh(self, frame: int) -> Path:
        return self.gt_meshes_dir / frame_name(frame, ".ply")

    @property
    def gt_masks_dir(self) -> Path:
        return self.root / "gt" / "masks"

    def gt_mask_dir(self, camera: str) -> Path:
        return self.gt_masks_dir / camera

    def gt_mask(self, camera: str, frame: int) -> Path:
        return self.gt_mask_dir(camera) / frame_name(frame)


class RunLayout:
    """Every path of a run directory (DESIGN.md section 3, docs/formats.md): the one place that
    knows them. Stage modules, eval and the CLI ask it; none builds a run path by hand."""

    STAGES = ("recon", "track", "eval")
    MESH_SETS = ("track", "track_em", "recon")  # run meshes eval can read (``what``)

    def __init__(self, root: str | Path):
        self.root = Path(root)

    # ------------------------------------------------------------------ bookkeeping
    @property
    def run_json(self) -> Path:
        return self.root / "run.json"

    @property
    def lock(self) -> Path:
        return self.root / ".lock"

    def stage_dirs(self, stage: str) -> tuple[Path, ...]:
        """The sub-directories ``stage`` writes (removed with it by ``--force``)."""
        dirs = {"recon": (self.silhouettes_dir, self.foreground_dir, self.recon_dir),
                "track": (self.track_dir, self.track_em_dir), "eval": (self.eval_dir,)}
        if stage not in dirs:
            raise ValueError(f"stage: expected one of {self.STAGES}, got {stage!r}")
        return dirs[stage]

    # ------------------------------------------------------------------ recon
    @property
    def silhouettes_dir(self) -> Path:
        return self.root / "silhouettes"

    def silhouette(self, camera: str, frame: int) -> Path:
        return self.silhouettes_dir / camera / frame_name(frame)

    @property
    def recon_dir(self) -> Path:
        return self.root / "recon"

    @property
    def foreground_dir(self) -> Path:
        return self.root / "foreground"

    def foreground(self, camera: str, frame: int) -> Path:
        """Foreground probability of a frame (uint8 PNG, 255 = 1), beside the silhouettes."""
        return self.foreground_dir / camera / frame_name(frame)

    def recon_mesh(self, frame: int) -> Path:
        return self.recon_dir / frame_name(frame, ".ply")

    def recon_points(self, frame: int) -> Path:
        return self.recon_dir / frame_name(frame, ".points.ply")

    def recon_frames(self) -> list[int]:
        """Frames that have recon outputs (a mesh or a points file), sorted."""
        names = {p.name.split(".")[0] for p in self.recon_dir.glob("[0-9]" * 6 + ".*ply")}
        return sorted(int(n) for n in names)

    # ------------------------------------------------------------------ track
    @property
    def track_dir(self) -> Path:
        return self.root / "track"

    def track_mesh(self, frame: int) -> Path:
        return self.track_dir / frame_name(frame, ".ply")

    def track_state(self, frame: int) -> Path:
        """``track/state/NNNNNN.npz``: the frame's motions and statistics (the next frame's start)."""
        return self.track_dir / "state" / frame_name(frame, ".npz")

    @property
    def track_em_dir(self) -> Path:
        return self.root / "track_em"

    def track_em_mesh(self, frame: int) -> Path:
        """The EM mesh before silhouette refinement (refinement on only)."""
        return self.track_em_dir / frame_name(frame, ".ply")

    @property
    def reference_mesh(self) -> Path:
        """``track/reference.ply``: written last of the reference files (it marks them final)."""
        return self.track_dir / "reference.ply"

    @property
    def reference_obj(self) -> Path:
        return self.track_dir / "reference.obj"

    @property
    def reference_json(self) -> Path:
        return self.track_dir / "reference.json"

    @property
    def sequence_npz(self) -> Path:
        return self.track_dir / "sequence.npz"

    @property
    def sequence_pc2(self) -> Path:
        return self.track_dir / "sequence.pc2"

    @property
    def sequence_glb(self) -> Path:
        return self.track_dir / "sequence.glb"

    def mesh_dir(self, what: str) -> Path:
        """The ``NNNNNN.ply`` meshes of ``what`` (one of ``MESH_SETS``)."""
        dirs = {"track": self.track_dir, "track_em": self.track_em_dir, "recon": self.recon_dir}
        if what not in dirs:
            raise ValueError(f"what: expected one of {self.MESH_SETS}, got {what!r}")
        return dirs[what]

    # ------------------------------------------------------------------ eval
    @property
    def eval_dir(self) -> Path:
        return self.root / "eval"

    def eval_output(self, what: str = "track") -> Path:
        """``eval/`` for the tracked meshes, ``eval/<what>/`` for the others (recon, gt, track_em),
        so evaluating them never overwrites the tracking's report."""
        return self.eval_dir if what == "track" else self.eval_dir / what

    def metrics_json(self, what: str = "track") -> Path:
        return self.eval_output(what) / "metrics.json"

    def silhouette_csv(self, what: str = "track") -> Path:
        return self.eval_output(what) / "silhouette_error.csv"

    def report(self, what: str = "track") -> Path:
        return self.eval_output(what) / "report.html"

    # ------------------------------------------------------------------ run.json
    def record(self) -> RunRecord:
        """The typed view of ``run.json`` (empty for a run without one)."""
        return RunRecord.read(self.run_json)


@dataclass(frozen=True)
class FrameStatus:
    """What a stage recorded for one frame in ``run.json``.

    Attributes
    ----------
    frame : int
    stage : str
        ``"recon"`` or ``"track"``.
    status : str
        recon ``done`` / ``empty``; track ``ok`` / ``no_data`` / ``diverged``. A frame a resumed
        run skipped reports the status of the run that made it (``skipped`` only when unknown).
    reason : str
        Why a frame is not ``done``/``ok`` (the record's ``reason`` or ``message``), else ``""``.
    empty_silhouettes : tuple of str
        recon: cameras whose silhouette was empty (ignored in that frame).
    """

    frame: int
    stage: str
    status: str
    reason: str = ""
    empty_silhouettes: tuple[str, ...] = ()


class RunRecord:
    """Read-only typed view of ``run.json`` (written by ``mvtrack.rundir.RunDir``).

    Parameters
    ----------
    state : dict
        The parsed file.
    """

    def __init__(self, state: dict[str, Any]):
        self.state = state

    @classmethod
    def read(cls, path: str | Path) -> RunRecord:
        path = Path(path)
        return cls(read_json(path) if path.is_file() else {})

    @property
    def scene(self) -> str | None:
        """The scene directory the run was made from, as recorded (maybe relative)."""
        return self.state.get("scene") or None

    def stage_config(self, stage: str) -> dict | None:
        """The config sections ``stage`` ran with (as JSON), or None if it has not run."""
        return (self.state.get(stage) or {}).get("config")

    def recon_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The recon grid's box (world metres, the scene's volume of interest), or None."""
        grid = (self.state.get("recon") or {}).get("grid")
        if not grid:
            return None
        lo = np.asarray(grid["origin"], dtype=float) - 0.5 * grid["spacing"]
        return lo, lo + grid["spacing"] * np.asarray(grid["shape"], dtype=float)

    def frames(self, stage: str) -> list[FrameStatus]:
        """Per-frame statuses of ``stage`` (``"recon"`` or ``"track"``), sorted by frame."""
        out = []
        for key, rec in ((self.state.get(stage) or {}).get("frames") or {}).items():
            if not isinstance(rec, dict):
                continue
            status = rec.get("status", "")
            if status == "skipped" and rec.get("was"):
                status = rec["was"]
            out.append(FrameStatus(frame=int(key), stage=stage, status=status,
                                   reason=rec.get("reason") or rec.get("message") or "",
                                   empty_silhouettes=tuple(rec.get("empty_silhouettes") or ())))
        return sorted(out, key=lambda f: f.frame)
