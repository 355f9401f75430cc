"""Recon settings chosen from the data: the floor, the lookup table, the silhouette tolerance and
the segmentation method, for the options a user left unset.

Each choice is a pure function of what a scene directory holds (calibration, scene.json, which
folders exist) and returns the value with the reason, which the pipeline records in
``run.json`` (``"auto"``). docs/realdata.md has the measurements behind each rule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

import numpy as np
from mvtrack.recon.camera import Camera
from mvtrack.recon.config import CarvingConfig, SegmentationConfig

__all__ = ["AUTO_OPTIONS", "Choice", "choose_floor_z", "choose_lookup_table", "choose_tolerance_px",
           "choose_segmentation", "choose_recon_settings"]

AUTO_OPTIONS = ("segmentation.method", "carving.floor_z", "carving.lookup_table", "carving.tolerance_px")

# the cameras' mean image-up direction within this angle of +z: a z-up world
UP_TOLERANCE_DEG = 25.0
# a distortion coefficient this large changes projections by far more than a pixel at the border
DISTORTION_EPS = 1e-3
# the table costs one full-grid projection per rig; it pays off over a sequence, not one frame
LUT_MIN_FRAMES = 10
LUT_MAX_BYTES = 1 << 30  # 1 GiB of int32 pixel indices
IMPORTED = "mvtrack import"


@dataclass(frozen=True)
class Choice:
    """One data-chosen option: its value and why (for run.json and the summary)."""

    value: Any
    reason: str


def _generator(meta: dict) -> str | None:
    prov = meta.get("provenance") if isinstance(meta, dict) else None
    return prov.get("generator") if isinstance(prov, dict) else None


def world_up_from_cameras(cameras: list[Camera]) -> np.ndarray:
    """(3,) float64 unit vector: the mean over cameras of the world direction of image up.

    Image up is the camera's ``-y`` axis (y points down the image), in world coordinates
    ``-R[1]``; cameras of a studio are mounted upright, so their mean is the world's up.
    """
    ups = np.stack([-np.asarray(c.R, float)[1] for c in cameras])
    mean = ups.mean(axis=0)
    n = np.linalg.norm(mean)
    return mean / n if n > 0 else mean


def choose_floor_z(cameras: list[Camera], meta: dict) -> Choice:
    """The floor height (world z, metres) or None (no clip).

    scene.json's ``"up": "z"`` (synthetic scenes): z = 0. Otherwise from the calibration: when
    the cameras' mean image-up lies within ``UP_TOLERANCE_DEG`` of +z and every camera centre is
    above z = 0, the world origin is on the floor (a calibration board laid on it, as in the
    studio set): z = 0. Any other up axis (the Middlebury dino is y up) gets no floor: the
    volume is clipped only at a horizontal z plane.
    """
    if meta.get("up") == "z":
        return Choice(0.0, 'scene.json says "up": "z": floor at z = 0')
    up = world_up_from_cameras(cameras)
    angle = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
    lowest = min(float(np.asarray(c.center)[2]) for c in cameras)
    if angle <= UP_TOLERANCE_DEG and lowest > 0:
        return Choice(0.0, f"cameras' image-up is {angle:.0f} deg from +z and every camera is above z = 0 "
                      f"(lowest {lowest:.2f} m): z-up world with its origin on the floor")
    axis = "xyz"[int(np.argmax(np.abs(up)))]
    return Choice(None, f"cameras' image-up is {angle:.0f} deg from +z (closest axis {axis}"
                  f"{'' if lowest > 0 or angle > UP_TOLERANCE_DEG else ', a camera below z = 0'}): no floor clip")


def choose_lookup_table(cameras: list[Camera], n_frames: int, carving: CarvingConfig) -> Choice:
    """Per-rig voxel->pixel table (True) or octree carving (False).

    The table replaces per-frame projections by gathers; with lens distortion, projecting
    (and bounding octree cells by their distorted outlines) is what costs most, so distorted
    rigs gain most (studio, k1 = -0.42: 12x). It takes ``C x N^3 x 4`` bytes at most (the grid's
    longest side has ``resolution`` voxels) and one full-grid projection to build, so it is
    chosen for distorted rigs over at least ``LUT_MIN_FRAMES`` frames within 1 GiB and half the
    memory budget.
    """
    distorted = [c.name for c in cameras if np.max(np.abs(np.asarray(c.dist, float)), initial=0.0) > DISTORTION_EPS]
    nbytes = len(cameras) * carving.resolution ** 3 * 4
    budget = min(LUT_MAX_BYTES, carving.max_memory_gb * 2 ** 30 / 2)
    mem = f"table <= {nbytes / 2 ** 20:.0f} MiB"
    if not distorted:
        return Choice(False, "no lens distortion: octree carving projects cheaply")
    if n_frames < LUT_MIN_FRAMES:
        return Choice(False, f"{n_frames} frame(s) < {LUT_MIN_FRAMES}: the table would not pay for itself")
    if nbytes > budget:
        return Choice(False, f"{mem} over the budget of {budget / 2 ** 20:.0f} MiB")
    return Choice(True, f"{len(distorted)} distorted camera(s), {n_frames} frames, {mem}")


def choose_tolerance_px(meta: dict) -> Choice:
    """Silhouette tolerance (pixels) of the carving.

    Imported rigs (real calibrations and segmentations, ``provenance.generator`` =
    ``"mvtrack import"``) disagree with their masks by about a pixel; 1 px keeps a hull every
    view covers (dino: every camera >= 99.1% at 1 px). Synthetic and other scenes: 0, the exact hull.
    """
    if _generator(meta) == IMPORTED:
        return Choice(1.0, "imported real rig: masks and calibration disagree by about a pixel")
    return Choice(0.0, "not an imported rig: the exact visual hull")


def choose_segmentation(has_masks: bool, has_background: bool, has_frames: bool, meta: dict) -> Choice:
    """The concrete segmentation method for ``method = "auto"``.

    An imported scene with background plates and colour frames: ``plate`` (its masks, if any,
    came with the source and are kept as a reference, not used as input; the studio set's
    reference masks keep the chair and shadows). Otherwise the scene's masks when it has them
    (synthetic scenes: the rendered silhouettes with the scene's degradations), else ``plate``
    when plates exist. Neither: ``plate``, whose check names what is missing.
    """
    plates = has_background and has_frames
    if plates and (_generator(meta) == IMPORTED or not has_masks):
        why = "imported scene with background plates" if has_masks else "background plates, no masks"
        return Choice("plate", why)
    if has_masks:
        return Choice("given", "the scene's masks/")
    return Choice("plate", "no masks/ and no plates: plate segmentation needs background/<camera>.png or .mp4")


def choose_recon_settings(scene, segmentation: SegmentationConfig, carving: CarvingConfig, *,
                          options: Collection[str] = AUTO_OPTIONS
                          ) -> tuple[SegmentationConfig, CarvingConfig, dict[str, Choice]]:
    """The data's choices for ``options`` (a subset of ``AUTO_OPTIONS``), applied to the configs.

    Parameters
    ----------
    scene : recon.scene.Scene
        An open scene (cameras, ``meta``, ``n_frames``, ``has_masks``, ``has_background``,
        ``has_frames``).
    segmentation, carving : configs
        The user's; options outside ``options`` are kept. ``segmentation.method`` is chosen only
        when it is ``"auto"``.
    options : collection of str
        ``"section.option"`` names the data may choose.

    Returns
    -------
    segmentation, carving : configs with the choices applied
    choices : dict
        ``"section.option"`` -> ``Choice`` for every option chosen.
    """
    unknown = set(options) - set(AUTO_OPTIONS)
    if unknown:
        raise ValueError(f"options: unknown {sorted(unknown)}; choose from {AUTO_OPTIONS}")
    meta = scene.meta or {}
    choices: dict[str, Choice] = {}
    if "segmentation.method" in options and segmentation.method == "auto":
        choices["segmentation.method"] = choose_segmentation(scene.has_masks, scene.has_background,
                                                             scene.has_frames, meta)
    if "carving.floor_z" in options:
        choices["carving.floor_z"] = choose_floor_z(scene.cameras, meta)
    if "carving.lookup_table" in options:
        choices["carving.lookup_table"] = choose_lookup_table(scene.cameras, scene.n_frames, carving)
    if "carving.tolerance_px" in options:
        choices["carving.tolerance_px"] = choose_tolerance_px(meta)
    seg = {k.split(".")[1]: c.value for k, c in choices.items() if k.startswith("segmentation.")}
    carv = {k.split(".")[1]: c.value for k, c in choices.items() if k.startswith("carving.")}
    return dataclasses.replace(segmentation, **seg), dataclasses.replace(carving, **carv), choices
