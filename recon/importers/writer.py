"""Turn a :class:`ParsedSource` into a scene directory (DESIGN.md §3).

Order of writing: frames, clean plates, masks, ``calibration.json``, then ``scene.json`` last,
so a scene whose ``scene.json`` exists was imported completely.
"""

from __future__ import annotations

import datetime
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from mvtrack.checks import InputError
from mvtrack.recon.calibration import read_calibration, write_calibration
from mvtrack.recon.camera import Camera
from mvtrack.recon.fileio import write_json
from mvtrack.recon.importers.base import UNITS, CameraRecord, ParsedSource
from mvtrack.recon.importers.media import (
    bring_background,
    bring_frames,
    bring_masks,
    count_frames,
    find_masks,
    media_size,
    video_fps,
)
from mvtrack.recon.layout import SceneLayout

__all__ = ["resolve_units", "build_cameras", "write_scene"]

_FAR_CAMERA_M = 200.0  # a rig whose cameras sit farther than this from the origin is suspicious


def resolve_units(parsed: ParsedSource, units: str | None) -> tuple[str, str]:
    """The source unit and where it came from (``--units``, the files, or the default)."""
    if units is not None:
        if units not in UNITS:
            raise InputError(f"--units must be one of {sorted(UNITS)}, got {units!r}")
        return units, "--units"
    if parsed.units is not None:
        return parsed.units, "stated in the source files"
    return parsed.default_units, f"default of the {parsed.format!r} format"


def _size_of(rec: CameraRecord, size: tuple[int, int] | None) -> tuple[int, int]:
    if rec.width is not None and rec.height is not None:
        return rec.width, rec.height
    if rec.media is not None:
        return media_size(rec.media)
    if size is not None:
        return size
    raise InputError(
        f"{rec.source}: camera {rec.name!r}: the calibration gives no image size and "
        "no frames were found; pass --size WIDTHxHEIGHT"
    )


def _clear_previous(layout: SceneLayout, names: list[str]) -> None:
    """Remove the frames, masks and plates of a previous import (``--force``), so no stale
    file from another mode or frame count survives; only the scene layout's own paths of the
    old and new cameras are touched."""
    try:
        names = names + [c.name for c in read_calibration(layout.calibration)]
    except InputError:
        pass
    for name in set(names):
        for d in (layout.image_dir(name), layout.mask_dir(name)):
            if d.is_dir() and not d.is_symlink():
                shutil.rmtree(d)
        for f in (layout.video(name), layout.background_image(name), layout.background_video(name)):
            if f.is_file() or f.is_symlink():
                f.unlink()


def build_cameras(
    parsed: ParsedSource, *, scale: float, size: tuple[int, int] | None = None
) -> list[Camera]:
    """Cameras in metres from the parsed records.

    Parameters
    ----------
    parsed : ParsedSource
    scale : float
        Metres per source length unit (``t`` is multiplied by it).
    size : (int, int), optional
        (width, height) for cameras whose size neither the calibration nor the frames give.

    Raises
    ------
    InputError
        Naming the source file and camera: duplicate names, invalid camera fields.
    """
    if not parsed.cameras:
        raise InputError(f"{parsed.root}: no cameras found for format {parsed.format!r}")
    cameras, seen = [], {}
    for rec in parsed.cameras:
        if rec.name in seen:
            raise InputError(
                f"{rec.source}: camera name {rec.name!r} also used by {seen[rec.name]}"
            )
        seen[rec.name] = rec.source
        w, h = _size_of(rec, size)
        try:
            cameras.append(
                Camera(
                    name=rec.name,
                    width=int(w),
                    height=int(h),
                    K=rec.K,
                    dist=rec.dist,
                    R=rec.R,
                    t=np.asarray(rec.t) * scale,
                )
            )
        except ValueError as exc:
            raise InputError(f"{rec.source}: {exc}") from None
    return cameras


def write_scene(
    parsed: ParsedSource,
    scene_dir: str | Path,
    *,
    units: str | None = None,
    masks_dir: str | Path | None = None,
    link: bool = False,
    video: str = "frames",
    size: tuple[int, int] | None = None,
    force: bool = False,
    volume: tuple[float, ...] | None = None,
    progress: Callable[..., Iterable] | None = None,
) -> dict[str, Any]:
    """Write the scene directory of a parsed data set.

    Parameters
    ----------
    parsed : ParsedSource
        What a format reader returned.
    scene_dir : path
        The scene directory to write (created).
    units : {"m", "cm", "mm"}, optional
        Length unit of the source; overrides what the files say and the format default.
    masks_dir : path, optional
        Given silhouettes (see ``media.find_masks`` for the name mapping).
    link : bool
        Symlink frames, plates and masks instead of copying.
    video : {"frames", "mp4"}
        What copied non-mp4 videos become (``media`` module docstring).
    size : (int, int), optional
        (width, height) for cameras with no size and no frames.
    force : bool
        Write into a directory that already holds a ``calibration.json``, first removing the
        frames, masks and plates of its cameras and of the imported ones.
    volume : 6 floats, optional
        Volume of interest ``(x0, y0, z0, x1, y1, z1)`` in metres (world frame, after unit
        conversion), written to ``scene.json`` as ``{"min": [...], "max": [...]}``.
    progress : callable, optional
        ``progress(iterable, desc=...)`` wrapper for the long loops.

    Returns
    -------
    dict
        The ``scene.json`` content written (with provenance), plus ``"warnings"``.

    Raises
    ------
    FileExistsError
        ``scene_dir`` holds a scene and ``force`` is not set.
    InputError
        Any malformed input, naming the file and field.
    """
    if video not in ("frames", "mp4"):
        raise ValueError(f"video must be 'frames' or 'mp4', got {video!r}")
    layout = SceneLayout(scene_dir)
    if layout.calibration.exists() and not force:
        raise FileExistsError(f"{layout.calibration} exists; pass --force to overwrite the scene")
    if volume is not None:
        box = np.asarray(volume, dtype=np.float64)
        if box.shape != (6,) or not np.all(np.isfinite(box)) or np.any(box[3:] <= box[:3]):
            raise InputError(f"--volume: expected x0,y0,z0,x1,y1,z1 (metres) with x1 > x0, "
                             f"y1 > y0, z1 > z0, got {volume!r}")
    unit, unit_origin = resolve_units(parsed, units)
    scale = UNITS[unit]
    cameras = build_cameras(parsed, scale=scale, size=size)
    masks_root = Path(masks_dir) if masks_dir is not None else None
    if masks_root is not None and not masks_root.is_dir():
        raise InputError(f"{masks_root}: --masks is not a directory")
    mask_files = (
        {rec.name: find_masks(masks_root, rec) for rec in parsed.cameras} if masks_root else {}
    )
    for rec in parsed.cameras if masks_root else ():  # refuse before writing anything
        files = mask_files[rec.name]
        n = count_frames(rec.media) if rec.media is not None else len(files)
        if len(files) != n:
            where = files[0].parent if len(files) > 1 else files[0]
            raise InputError(
                f"{where}: {len(files)} mask(s) for camera {rec.name!r}, which has {n} frame(s)"
            )

    if force and layout.calibration.exists():
        _clear_previous(layout, [c.name for c in cameras])
    warnings: list[str] = []
    per_camera: dict[str, Any] = {}
    frame_counts: dict[str, int] = {}
    fps = parsed.fps
    for rec, cam in zip(parsed.cameras, cameras, strict=True):
        wh = (cam.width, cam.height)
        entry: dict[str, Any] = {"calibration": rec.source}
        if rec.aliases:
            entry["source_names"] = list(rec.aliases)
        if rec.media is not None:
            entry["frames"] = bring_frames(
                rec, layout, wh, link=link, video=video, progress=progress
            )
            frame_counts[cam.name] = entry["frames"]["frames"]
            if fps is None and rec.media.kind == "video":
                fps = video_fps(rec.media.paths[0])
        else:
            warnings.append(f"camera {cam.name!r}: no frames found in {parsed.root}")
        if rec.background is not None:
            entry["background"] = bring_background(
                rec, layout, wh, link=link, video=video, progress=progress
            )
        if masks_root is not None:
            n = frame_counts.get(cam.name)
            files = mask_files[cam.name]
            entry["masks"] = bring_masks(
                rec, files, layout, wh, len(files) if n is None else n, link=link, progress=progress
            )
            frame_counts.setdefault(cam.name, len(files))
        warnings += [e["warning"] for e in entry.values() if isinstance(e, dict) and "warning" in e]
        per_camera[cam.name] = entry
    write_calibration(layout.calibration, cameras)

    if len(set(frame_counts.values())) > 1:
        warnings.append(
            f"cameras have different frame counts {frame_counts}; n_frames is the smallest"
        )
    far = max(float(np.linalg.norm(c.center)) for c in cameras)
    if far > _FAR_CAMERA_M:
        warnings.append(
            f"a camera centre is {far:.0f} m from the world origin: is the source in "
            f"millimetres or centimetres? (units: {unit}, {unit_origin}; use --units)"
        )

    scene: dict[str, Any] = {}
    if fps is not None:
        scene["fps"] = fps
    if frame_counts:
        scene["n_frames"] = min(frame_counts.values())
    if volume is not None:
        scene["volume"] = {"min": [float(v) for v in volume[:3]],
                           "max": [float(v) for v in volume[3:]]}
    scene["provenance"] = {
        "generator": "mvtrack import",
        "format": parsed.format,
        "source": str(Path(parsed.root).resolve()),
        "imported_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "units": {
            "source": unit,
            "origin": unit_origin,
            "metres_per_unit": scale,
            "converted_to": "m",
        },
        "mode": "link" if link else ("copy" if video == "frames" else "copy, mp4"),
        "conventions": list(parsed.notes),
        "cameras": per_camera,
    }
    if masks_root is not None:
        scene["provenance"]["masks"] = str(masks_root.resolve())
    write_json(layout.scene_json, scene)
    return {**scene, "warnings": warnings}
