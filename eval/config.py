"""The eval stage's options: one frozen dataclass, validated on creation, saved as JSON."""

from __future__ import annotations

from dataclasses import dataclass

from mvtrack.checks import check_positive

__all__ = ["EvalConfig", "CORRESPONDENCES", "VIDEO_FORMATS"]

CORRESPONDENCES = ("auto", "identity", "nearest")
VIDEO_FORMATS = ("mp4", "webm")


@dataclass(frozen=True)
class EvalConfig:
    """Options of ``mvtrack eval``.

    Parameters
    ----------
    correspondence : {"auto", "identity", "nearest"}
        How tracked vertices map to ground-truth vertices (docs/eval.md). ``identity``: vertex
        ``i`` is truth vertex ``i`` (the tracker's reference is the truth's frame 0).
        ``nearest``: each tracked vertex at the first frame is matched to its nearest truth
        vertex at the first frame, and the map is kept for all frames. ``auto``: identity when the
        vertex count and the faces equal the truth's, nearest otherwise.
    surface_samples : int
        Points sampled (area-uniform) on each surface per frame for the surface distance.
    seed : int
        Seed of the surface sampling (the whole evaluation is deterministic).
    percentile : float
        The high percentile reported beside mean and median (in (0, 100)).
    overlay_videos : bool
        Write one overlay video per camera.
    video_formats : tuple of {"mp4", "webm"}
        Containers written per camera: ``mp4`` (MPEG-4 part 2, plays in VLC/ffplay, not in
        browsers), ``webm`` (VP8, plays inside the HTML report).
    fps : float or None
        Frame rate of the overlay videos; ``None`` takes scene.json's ``fps`` (else 25).
    wireframe : bool
        Draw the visible mesh edges on the overlays (outline and disagreements are always drawn).
    contact_frames : int
        Frames (columns) of the contact sheet, evenly spaced over the sequence.
    contact_width : int
        Width in pixels of one contact-sheet thumbnail.
    """

    correspondence: str = "auto"
    surface_samples: int = 5_000
    seed: int = 0
    percentile: float = 95.0
    overlay_videos: bool = True
    video_formats: tuple[str, ...] = ("mp4", "webm")
    fps: float | None = None
    wireframe: bool = True
    contact_frames: int = 6
    contact_width: int = 240

    def __post_init__(self) -> None:
        if self.correspondence not in CORRESPONDENCES:
            raise ValueError(f"correspondence: expected one of {CORRESPONDENCES}, got {self.correspondence!r}")
        for name in ("surface_samples", "contact_frames", "contact_width", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{name}: expected an integer, got {v!r}")
        for name in ("surface_samples", "contact_frames", "contact_width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {getattr(self, name)}")
        check_positive(self.percentile, "percentile")
        if not 0 < self.percentile < 100:
            raise ValueError(f"percentile: expected a value in (0, 100), got {self.percentile}")
        if self.fps is not None:
            check_positive(self.fps, "fps")
        formats = tuple(self.video_formats)
        bad = [f for f in formats if f not in VIDEO_FORMATS]
        if bad or len(set(formats)) != len(formats):
            raise ValueError(
                f"video_formats: expected distinct values from {VIDEO_FORMATS}, got {self.video_formats!r}"
            )
        object.__setattr__(self, "video_formats", formats)
        for name in ("overlay_videos", "wireframe"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
