"""Recon settings chosen from the data: the floor, the lookup table, the silhouette tolerance and
the segmentation method, for the options a user left unset.

Each choice is a pure function of what a scene directory holds (calibration, scene.json, which
folders exist) and returns the value with the reason, which the pipeline records in
``run.json`` (``"auto"``). docs/realdata.md has the measurements behind each rule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from mvtrack.recon.camera import Camera
from mvtrack.recon.config import CarvingConfig, MeshingConfig, SegmentationConfig

__all__ = ["AUTO_OPTIONS", "Choice", "choose_floor_z", "choose_lookup_table", "choose_tolerance_px",
           "choose_segmentation", "choose_recon_settings", "probe_tolerance"]

AUTO_OPTIONS = ("segmentation.method", "carving.floor_z", "carving.lookup_table", "carving.tolerance_px")

# the cameras' mean image-up direction within this angle of +z: a z-up world
UP_TOLERANCE_DEG = 25.0
# a distortion coefficient this large changes projections by far more than a pixel at the border
DISTORTION_EPS = 1e-3
# the table costs one full-grid projection per rig; it pays off over a sequence, not one frame
LUT_MIN_FRAMES = 10
LUT_MAX_BYTES = 1 << 30  # 1 GiB of int32 pixel indices
IMPORTED = "mvtrack import"
TOLERANCE_PX = 1.0  # the smallest round tolerance that covers the dino's views (docs/realdata.md)
# share of the pixels the tolerance changes that must be recovered silhouette: the dino 45% gains
# from 1 px; the demo's scene 27% (shadows our segmentation keeps), the studio 12%, synthetic
# scenes 4-16% lose (docs/realdata.md); 35% is about halfway between 27% and 45% on a log scale
MIN_RECOVERED_SHARE = 0.35
PROBE_FRAMES = 3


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


def probe_tolerance(scene, segmentation: SegmentationConfig, carving: CarvingConfig,
                    meshing: MeshingConfig | None = None, *, frames: Sequence[int] | None = None
                    ) -> dict[str, dict[str, int]]:
    """What the tolerance ``TOLERANCE_PX`` changes in each camera's view of the hull, on probe frames.

    Each probe frame is segmented with ``segmentation`` and reconstructed as ``mvtrack recon``
    does (``recon.hull.FrameReconstructor``: the grid of ``recon.frames.make_grid``, the
    consistency step) twice, with ``carving.tolerance_px`` = 0 and = ``TOLERANCE_PX``; each hull
    mesh is rasterised through every camera and compared with that camera's silhouette (the
    exact run's, after the consistency step).

    Parameters
    ----------
    scene : recon.scene.Scene
    segmentation, carving, meshing : configs
        As the recon stage will run them (the tolerance is set here).
    frames : sequence of int, optional
        Default: ``PROBE_FRAMES`` evenly spaced frames, first and last included.

    Returns
    -------
    dict
        Camera name -> pixel counts summed over the probe frames: ``silhouette``;
        ``missed_0`` / ``missed_1``: silhouette pixels outside the hull's silhouette at 0 px /
        at ``TOLERANCE_PX``; ``outside_0`` / ``outside_1``: hull pixels outside the silhouette.
    """
    from mvtrack.recon.frames import make_grid
    from mvtrack.recon.hull import FrameReconstructor
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.segment import Segmenter
    from mvtrack.recon.volume import sample_frames

    frames = sample_frames(scene.n_frames, PROBE_FRAMES) if frames is None else list(frames)
    carvings = [dataclasses.replace(carving, tolerance_px=tol, lookup_table=False) for tol in (0.0, TOLERANCE_PX)]
    grid = make_grid(scene, carvings[0], segmentation=segmentation)
    recs = [FrameReconstructor(scene.cameras, grid, segmentation=segmentation, carving=c, meshing=meshing)
            for c in carvings]
    segmenter = Segmenter(scene, segmentation)
    counts = {c.name: dict.fromkeys(("silhouette", "missed_0", "missed_1", "outside_0", "outside_1"), 0)
              for c in scene.cameras}
    for t in frames:
        masks = [segmenter.mask(c.name, t) for c in scene.cameras]
        exact = recs[0](masks, frame=t)
        for k, r in enumerate((exact, recs[1](masks, frame=t))):
            for cam, m in zip(scene.cameras, exact.masks, strict=True):
                if cam.name in exact.empty_cameras:
                    continue
                sil = silhouette(cam, r.hull.vertices, r.hull.faces)
                row = counts[cam.name]
                if k == 0:
                    row["silhouette"] += int(np.count_nonzero(m))
                row[f"missed_{k}"] += int(np.count_nonzero(m & ~sil))
                row[f"outside_{k}"] += int(np.count_nonzero(sil & ~m))
    return counts


def choose_tolerance_px(probe: dict[str, dict[str, int]]) -> Choice:
    """Silhouette tolerance (pixels) of the carving from what it recovers and what it adds on
    probe frames (``probe_tolerance``).

    A tolerance lets the hull reach silhouette pixels the exact hull misses where masks and
    calibration disagree, and widens the hull's silhouette everywhere else. ``TOLERANCE_PX``
    when at least ``MIN_RECOVERED_SHARE`` of the pixels it changes (summed over cameras and
    frames) are recovered silhouette pixels, else 0: the exact hull. The share does not depend
    on the silhouettes' size; the coverage alone could not tell the studio (exact hull 97.5%
    worst view, 1 px costs 6.3% of rim for 0.9% recovered) from the dino (97.7%, 0.95% for
    0.8%): docs/realdata.md, "Recon settings from the data".
    """
    total = {k: sum(row[k] for row in probe.values())
             for k in ("silhouette", "missed_0", "missed_1", "outside_0", "outside_1")}
    recovered = total["missed_0"] - total["missed_1"]
    added = total["outside_1"] - total["outside_0"]
    if total["silhouette"] == 0 or recovered + added <= 0:
        return Choice(0.0, "the probe saw no silhouette the tolerance changes: the exact visual hull")
    share = recovered / (recovered + added)
    pct = {k: 100 * v / total["silhouette"]
           for k, v in (("rec", recovered), ("add", added), ("miss", total["missed_0"]))}
    said = (f"{TOLERANCE_PX:g} px recovers {pct['rec']:.2f}% of the silhouettes (the exact hull misses "
            f"{pct['miss']:.2f}%) and adds {pct['add']:.2f}% outside them: {100 * share:.0f}% of what it changes is "
            f"recovered")
    if share >= MIN_RECOVERED_SHARE:
        return Choice(TOLERANCE_PX, f"{said} (>= {100 * MIN_RECOVERED_SHARE:g}%): masks and calibration disagree "
                      "by about a pixel")
    return Choice(0.0, f"{said} (< {100 * MIN_RECOVERED_SHARE:g}%): the exact visual hull")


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


def choose_recon_settings(scene, segmentation: SegmentationConfig, carving: CarvingConfig,
                          meshing: MeshingConfig | None = None, *, options: Collection[str] = AUTO_OPTIONS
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
    meshing : MeshingConfig, optional
        Used by the tolerance's probe reconstructions (``probe_tolerance``).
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
        # probed with the other choices applied: the segmentation and floor the recon will use
        seg_cfg, carv_cfg = _apply(choices, segmentation, carving)
        choices["carving.tolerance_px"] = choose_tolerance_px(probe_tolerance(scene, seg_cfg, carv_cfg, meshing))
    seg_cfg, carv_cfg = _apply(choices, segmentation, carving)
    return seg_cfg, carv_cfg, choices


def _apply(choices: dict[str, Choice], segmentation: SegmentationConfig, carving: CarvingConfig):
    seg = {k.split(".")[1]: c.value for k, c in choices.items() if k.startswith("segmentation.")}
    carv = {k.split(".")[1]: c.value for k, c in choices.items() if k.startswith("carving.")}
    return dataclasses.replace(segmentation, **seg), dataclasses.replace(carving, **carv)
