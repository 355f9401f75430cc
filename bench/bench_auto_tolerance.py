"""Which silhouette tolerance the data needs (``carving.tolerance_px``, ``recon/auto.py``): the
rules measured on the studio, the dino and synthetic scenes.

For every case (a scene and the segmentation ``mvtrack run`` would use on it), frames spread
over the sequence are reconstructed as ``mvtrack recon`` does (``FrameReconstructor``: the
grid of ``make_grid``, the consistency step; default preset otherwise, the floor and the
segmentation chosen from the data) at 0 px and at 1 px, and the hull mesh is rasterised back
through every camera: coverage (% of the silhouette inside the hull's silhouette) and
silhouette error (|hull XOR mask| / |mask|) per camera, against the silhouettes the hull was
carved from (after the consistency step), and, where the scene has masks that were not the
input (the studio's reference masks), against those too.

Cases: the studio (``uu-sitting-person``, plate segmentation from the videos, frames 0, 106,
212, 319, 425); the dino (``middlebury-dino-sparse-ring``, its given masks; and our own
segmentation of it on a black plate, 24 grey levels + GrabCut, the recipe of docs/realdata.md);
a synthetic dancer (8 cameras, 640x480, exact rendered masks) and the same scene with one
camera's calibration rotated by 1.5 px (the renders unchanged: a deliberately wrong camera);
the demo's scene (``mvtrack demo``: the dancer, 80 frames, full-strength floor shadows, our
plate segmentation), where the masks disagree with each other because of the shadows our
segmentation keeps, not because of the calibration.

Rules scored per case, all from the probe of ``recon.auto.probe_tolerance`` (the first, middle
and last frame reconstructed at 0 and 1 px; per camera the silhouette pixels each hull misses
and the hull pixels outside the silhouette) or the scene alone: (a) by the segmentation's
source (masks imported with the data: 1 px; our plate segmentation, synthetic: 0); (b) 1 px
when the exact hull covers less than 99% of some camera's silhouette; (c) 1 px when at least
``recon.auto.MIN_RECOVERED_SHARE`` of the pixels the tolerance changes are recovered
silhouette pixels (``recon.auto.choose_tolerance_px``, what ``mvtrack run`` ships). The JSON
has every case's probe counts and both tolerances' scores, so another threshold can be read
off it.

Usage: ``python bench/bench_auto_tolerance.py [--realdata ../shared/realdata] [--work DIR]``.
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from bench.common import BLAS_THREADS_HELP, set_blas_threads  # noqa: E402

np = None  # numpy, imported by main() once the BLAS thread count is set
PERTURB_PX = 1.5
MIN_COVERAGE = 0.99  # rule (b)'s threshold: issue 9's coverage target
TOLERANCE_PX = 1.0


def synthetic_scene(work: Path) -> Path:
    """The synthetic dancer, 8 cameras, 640x480, 5 frames, exact masks (reused when there)."""
    from mvtrack.cli import main as cli

    out = work / "synth_dancer"
    if not (out / "scene.json").is_file():
        if cli(["synth", "dancer", str(out), "-q", "--frames", "5", "--format", "png", "--workers", "1"]) != 0:
            raise SystemExit("synth failed")
    return out


def demo_scene(work: Path) -> Path:
    """The scene ``make demo`` runs on (mvtrack/cmd_demo.py's defaults; reused when there)."""
    from mvtrack.cmd_demo import FRAMES, synth_demo_scene

    out = work / "demo_scene"
    synth_demo_scene(out, frames=FRAMES, cameras=8, size=(640, 480), workers=1)
    return out


def perturbed_scene(scene: Path, out: Path, camera: int = 0, pixels: float = PERTURB_PX) -> Path:
    """``scene`` (symbolic links) with camera ``camera`` rotated about its own vertical axis so
    that its image shifts by ``pixels`` sideways; the renders and masks are unchanged."""
    import os

    from mvtrack.recon.calibration import read_calibration, write_calibration

    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for p in scene.iterdir():
        if p.name != "calibration.json":
            os.symlink(p, out / p.name)
    cams = read_calibration(scene / "calibration.json")
    c = cams[camera]
    a = np.arctan(pixels / c.K[0, 0])
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])  # about camera y
    cams[camera] = c.replace(R=turn @ c.R, t=turn @ c.t)
    write_calibration(out / "calibration.json", cams)
    return out


def score_case(scene_dir: Path, frames: list[int] | None, *, seg_override: dict | None = None,
               reference: bool = False) -> dict:
    """The probe, rule (a)'s and rule (b)'s choice, and both tolerances' scores on ``frames``."""
    from mvtrack.recon.auto import MIN_RECOVERED_SHARE, choose_tolerance_px, probe_tolerance
    from mvtrack.recon.frames import make_grid
    from mvtrack.recon.hull import FrameReconstructor
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.scene import Scene
    from mvtrack.recon.segment import Segmenter
    from mvtrack.recon.volume import sample_frames

    from mvtrack.config import PipelineConfig, choose_from_data

    scene = Scene.open(scene_dir)
    cfg = PipelineConfig()
    if seg_override:
        cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, **seg_override))
    # the choices mvtrack run makes, the tolerance aside (probed below)
    cfg, chosen = choose_from_data(cfg, scene, options=("segmentation.method", "carving.floor_z"))
    seg, carving, meshing = cfg.segmentation, cfg.carving, cfg.meshing
    t0 = time.perf_counter()
    probe = probe_tolerance(scene, seg, carving, meshing)
    t_probe = time.perf_counter() - t0
    rule_c = choose_tolerance_px(probe)
    imported = (scene.meta.get("provenance") or {}).get("generator") == "mvtrack import"
    rule_a = 1.0 if imported and seg.method == "given" else 0.0
    coverage = {k: 1 - r["missed_0"] / max(r["silhouette"], 1) for k, r in probe.items()}
    rule_b = TOLERANCE_PX if min(coverage.values()) < MIN_COVERAGE else 0.0
    frames = sample_frames(scene.n_frames, 5) if frames is None else frames
    segmenter = Segmenter(scene, seg)
    masks = {t: [segmenter.mask(c.name, t) for c in scene.cameras] for t in frames}
    out = {"scene": str(scene_dir), "segmentation": seg.method, "floor_z": carving.floor_z,
           "resolution": carving.resolution, "frames": frames,
           "probe_frames": sample_frames(scene.n_frames, 3),
           "probe": probe, "probe_s": round(t_probe, 2),
           "probe_exact_coverage_pct": {k: round(100 * v, 3) for k, v in coverage.items()},
           "probe_exact_coverage_min_pct": round(100 * min(coverage.values()), 3),
           "rule_a_tolerance_px": rule_a,
           "rule_b_tolerance_px": rule_b, "rule_b_min_coverage_pct": 100 * MIN_COVERAGE,
           "rule_c_tolerance_px": rule_c.value, "rule_c_reason": rule_c.reason,
           "rule_c_min_recovered_share_pct": 100 * MIN_RECOVERED_SHARE, "by_tolerance": {}}
    for tol in (0.0, 1.0):
        carv = dataclasses.replace(carving, tolerance_px=tol)
        grid = make_grid(scene, carv, segmentation=seg)
        rec = FrameReconstructor(scene.cameras, grid, segmentation=seg, carving=carv, meshing=meshing)
        cov, err, err_ref = [], [], []
        for t in frames:
            r = rec(masks[t], frame=t)
            for cam, m in zip(scene.cameras, r.masks, strict=True):
                sil = silhouette(cam, r.hull.vertices, r.hull.faces)
                n = max(int(m.sum()), 1)
                cov.append((t, cam.name, (sil & m).sum() / n))
                err.append((sil ^ m).sum() / n)
                if reference:
                    ref = scene.given_mask(cam.name, t)
                    err_ref.append((sil ^ ref).sum() / max(int(ref.sum()), 1))
        worst = min(cov, key=lambda x: x[2])
        row = {"coverage_mean_pct": round(100 * float(np.mean([x[2] for x in cov])), 3),
               "coverage_min_pct": round(100 * float(worst[2]), 3),
               "coverage_min_at": f"frame {worst[0]} {worst[1]}",
               "cameras_frames_below_99pct": int(sum(x[2] < 0.99 for x in cov)),
               "error_vs_input_mean_pct": round(100 * float(np.mean(err)), 3),
               "voxel_mm": round(1000 * grid.spacing, 2)}
        if reference:
            row["error_vs_reference_masks_mean_pct"] = round(100 * float(np.mean(err_ref)), 3)
        out["by_tolerance"][f"{tol:g}px"] = row
    scene.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realdata", default=str(ROOT.parent / "shared" / "realdata"))
    ap.add_argument("--work", help="work directory (kept; imports and the synthetic scene reused)")
    ap.add_argument("--blas-threads", type=int, default=1, help=BLAS_THREADS_HELP)
    args = ap.parse_args()
    blas = set_blas_threads(args.blas_threads)
    global np
    import numpy as np

    from bench.bench_realdata_dino import black_plate_scene
    from bench.bench_realdata_dino import import_scene as import_dino
    from bench.bench_realdata_studio import import_scene as import_studio

    real = Path(args.realdata).resolve()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_auto_tol_", dir="/tmp"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    studio, dino = work / "studio", work / "dino"
    with contextlib.redirect_stdout(sys.stderr):  # the importers' summaries: stdout is the JSON
        import_studio(real / "uu-sitting-person", studio, link=True)
        import_dino(real / "middlebury-dino-sparse-ring", dino)
        synth = synthetic_scene(work)
        demo = demo_scene(work)
    cases = {
        "studio, plate segmentation": score_case(studio, [0, 106, 212, 319, 425], reference=True),
        "dino, given masks": score_case(dino, None),
        "dino, our segmentation (black plate, 24 grey levels + GrabCut)": score_case(
            black_plate_scene(dino, work / "dino_black_plate"), None,
            seg_override={"color_threshold": 8.0, "refine": "grabcut"}),
        "synthetic dancer, exact masks": score_case(synth, None),
        f"synthetic dancer, camera 0 rotated by {PERTURB_PX:g} px": score_case(
            perturbed_scene(synth, work / "synth_perturbed"), None),
        "demo scene (dancer, 80 frames, shadows=1), plate segmentation": score_case(
            demo, None, seg_override={"method": "plate"}),
    }
    print(json.dumps({
        "setup": "each case reconstructed as mvtrack recon does (default preset, segmentation and floor "
                 "chosen from the data) at 0 and 1 px; coverage and silhouette error of the hull mesh "
                 "rasterised back, per camera and frame",
        "rule_a": "masks imported with the data -> 1 px; our plate segmentation or a synthetic scene -> 0",
        "rule_b": "recon.auto.choose_tolerance_px(probe_coverage): 1 px when the exact hull covers less "
                  "than MIN_COVERAGE of some camera's silhouette on the probe frames",
        "cases": cases, "blas_threads": blas, "seconds": round(time.perf_counter() - t0, 1),
        "work_dir": str(work),
    }, indent=2))


if __name__ == "__main__":
    main()
