"""Path conventions of the scene directory (input) and the run directory (output).

See DESIGN.md §3 and docs/formats.md. Frames are numbered from 0 and written with six digits.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["frame_name", "SceneLayout", "RunLayout"]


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

    def mask_dir(self, camera: str) -> Path:
        return self.root / "masks" / camera

    def mask(self, camera: str, frame: int) -> Path:
        return self.mask_dir(camera) / frame_name(frame)

    def gt_mesh(self, frame: int) -> Path:
        return self.root / "gt" / "meshes" / frame_name(frame, ".ply")

    def gt_mask_dir(self, camera: str) -> Path:
        return self.root / "gt" / "masks" / camera

    def gt_mask(self, camera: str, frame: int) -> Path:
        return self.gt_mask_dir(camera) / frame_name(frame)


class RunLayout:
    """Where things live in a run directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def run_json(self) -> Path:
        return self.root / "run.json"

    def silhouette(self, camera: str, frame: int) -> Path:
        return self.root / "silhouettes" / camera / frame_name(frame)

    def foreground(self, camera: str, frame: int) -> Path:
        """Foreground probability of a frame (uint8 PNG, 255 = 1), beside the silhouettes."""
        return self.root / "foreground" / camera / frame_name(frame)

    def recon_mesh(self, frame: int) -> Path:
        return self.root / "recon" / frame_name(frame, ".ply")

    def recon_points(self, frame: int) -> Path:
        return self.root / "recon" / frame_name(frame, ".points.ply")

    @property
    def track_dir(self) -> Path:
        return self.root / "track"

    def track_mesh(self, frame: int) -> Path:
        return self.track_dir / frame_name(frame, ".ply")

    @property
    def eval_dir(self) -> Path:
        return self.root / "eval"
