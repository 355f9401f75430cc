"""A run directory's tracked sequence for the export and view commands: frames, range, colours.

The file formats themselves are ``recon.sequenceio``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvtrack.checks import InputError
from mvtrack.recon.colour import SequenceColour, frame_colour, sequence_colour, to_uint8
from mvtrack.recon.fileio import load_npz, save_npz
from mvtrack.recon.layout import RunLayout

__all__ = ["RunSequence", "parse_frame_range", "load_run_sequence", "run_colour"]


@dataclass(frozen=True)
class RunSequence:
    """The tracked sequence of a run (``track/sequence.npz``), possibly a sub-range of frames.

    Attributes
    ----------
    vertices : (T, V, 3) float64
        Metres, world frame.
    faces : (F, 3) int64
    frames : (T,) int64
        Frame numbers.
    complete : bool
        Every tracked frame (no ``--frames`` range left some out).
    """

    vertices: np.ndarray
    faces: np.ndarray
    frames: np.ndarray
    complete: bool = True


def parse_frame_range(text: str | None) -> tuple[int | None, int | None]:
    """``"A:B"`` -> ``(A, B)``: frames ``A <= t < B`` (either side may be empty); None -> all."""
    if text is None:
        return None, None
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (int(p) if p.strip() else None for p in parts)
    except ValueError:
        raise InputError(f"--frames: expected A:B (frames A <= t < B, either may be empty), got {text!r}") from None
    if lo is not None and hi is not None and hi <= lo:
        raise InputError(f"--frames {text}: the range is empty (B must be greater than A)")
    return lo, hi


def load_run_sequence(run_root: str | Path, frame_range: tuple[int | None, int | None] = (None, None)) -> RunSequence:
    """Read ``RUN/track/sequence.npz`` and keep the frames in ``frame_range`` (``[A, B)``).

    Raises
    ------
    InputError
        No tracked sequence (the track stage has not finished), or no frame in the range.
    """
    path = RunLayout(run_root).sequence_npz
    if not path.is_file():
        raise InputError(f"{path}: no tracked sequence; run `mvtrack track {run_root}` first")
    data = load_npz(path)
    frames = data["frames"].astype(np.int64)
    lo, hi = frame_range
    keep = np.ones(len(frames), bool)
    if lo is not None:
        keep &= frames >= lo
    if hi is not None:
        keep &= frames < hi
    if not keep.any():
        raise InputError(f"{path}: no tracked frame in [{lo}, {hi}); the run has frames {frames[0]}-{frames[-1]}")
    return RunSequence(data["vertices"][keep].astype(np.float64), data["faces"].astype(np.int64), frames[keep],
                       complete=bool(keep.all()))


def run_colour(run_root: str | Path, seq: RunSequence, scene, *, bar=None) -> SequenceColour:
    """Per-vertex colours of a run's tracked sequence from the scene's colour frames, cached.

    Loads each frame's images (and the run's silhouettes, when every camera has them) and calls
    ``recon.colour.frame_colour``; the result is kept in ``RUN/export/colour.npz`` (for a
    sub-range of frames ``colour.AAAAAA-BBBBBB.npz``, first and last frame) and reused while
    ``track/sequence.npz`` is not newer and the frames are the same.

    Parameters
    ----------
    seq : RunSequence
    scene : recon.scene.Scene
        The run's scene (cameras and colour frames).
    bar : tqdm, optional
        Advanced once per frame.
    """
    from mvtrack.eval.io import find_mask_source

    layout = RunLayout(run_root)
    name = "colour.npz" if seq.complete else f"colour.{seq.frames[0]:06d}-{seq.frames[-1]:06d}.npz"
    cache = layout.root / "export" / name
    source = layout.sequence_npz
    if cache.is_file() and cache.stat().st_mtime >= source.stat().st_mtime:
        c = load_npz(cache)
        if np.array_equal(c["frames"], seq.frames) and c["albedo"].shape == (seq.vertices.shape[1], 3):
            if bar is not None:
                bar.update(len(seq.frames))
            return SequenceColour(c["colours"] / 255.0, c["albedo"] / 255.0, c["seen"])
    if not scene.has_frames:
        raise InputError(f"{scene.root}: no colour frames (videos/ or images/) to colour the mesh from")
    try:
        masks = find_mask_source(run_root, scene.root, scene.cameras)
    except InputError:
        masks = None
    per_frame = []
    for t, verts in zip(seq.frames, seq.vertices):
        images = [scene.frame(cam.name, int(t)) for cam in scene.cameras]
        m = None if masks is None else [masks.read(cam, int(t)) for cam in scene.cameras]
        per_frame.append(frame_colour(scene.cameras, images, verts, seq.faces, masks=m))
        if bar is not None:
            bar.update()
    result = sequence_colour(per_frame, seq.faces)
    colours, albedo = to_uint8(result.colours), to_uint8(result.albedo)
    save_npz(cache, colours=colours, albedo=albedo, seen=result.seen, frames=seq.frames)
    # the 8-bit values, so a first export and one from the cache write the same colours
    return SequenceColour(colours / 255.0, albedo / 255.0, result.seen)
