"""Tracking on real captured motion, from the first frame: ``track.SequenceTracker`` on the
visual hulls of a rendered mesh sequence, per-frame vertex error against the truth.

A fixed-topology sequence (``../shared/realdata``: crane, pdance, horse-gallop; or the built-in
``dancer``) is rendered by ``mvtrack synth`` (8 ring cameras, 640x480, ``--degrade``), carved by
``mvtrack recon`` (default preset, ``--segmentation given``: the exact silhouettes, or ``plate``:
our segmentation of the videos), then tracked with the default configs exactly as the track
stage does (``tests/mvtrack/test_track_stage.py`` checks that the arrays reproduce the stage),
once per variant: ``default`` and one ablation row per part of the real-motion policy switched
off (``--variants``; ``no_reference_carving``: frame 0's hull as the reference, not carved by
the first pass that ``build_reference`` runs by default). Scenes and recon runs live in ``--work`` and are reused.

Per variant: vertex error (each tracked vertex stands for its nearest truth vertex at the
reference frame, as ``mvtrack eval`` does) mean / p95 over all vertices and frames / worst
frame, in % of the subject's height; mean of the first and last tenth of the frames; jitter
ratio (mean |second difference| of the output vertices over the truth's); frames flagged and
recovered; seconds per frame of the track step (EM + recovery + detail; wall and CPU) and of
the recon (wall and CPU of ``mvtrack recon``, measured when the run was prepared); and for
``default`` the median silhouette error (|rendered XOR input| / |input| over cameras and
frames, input = the run's silhouettes) of the EM meshes and of the outputs. Writes ``--out``
JSON and ``--plot`` (per-frame vertex and silhouette error of every variant).

``--out`` accumulates: rows already in that file from the same commit are kept beside the new
ones (so variants can run in separate invocations), and a file written at another commit moves
under ``"earlier"`` (its per-frame errors are drawn dashed in the plot): one JSON per sequence
and segmentation holds the before/after.

Usage: ``python bench/bench_realmotion.py [SOURCE] [--frames 60] [--degrade shadows=0.5]
[--segmentation given] [--variants default,no_recovery,...] [--work DIR] [--out J] [--plot P]
[--prepare-only]``; SOURCE defaults to the built-in ``dancer``. ``make bench`` runs ``dancer``,
60 frames, ``--variants default --out bench/out/bench_realmotion_dancer_given.json`` (its
``--plot`` beside; ``bench/run_all.py``'s ``DEFAULT_ARGS``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from common import write_result  # noqa: E402
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

VARIANTS = {"default": (), "no_prediction": ("prediction",), "no_coarse_to_fine": ("coarse_to_fine",),
            "no_recovery": ("recovery",), "no_smooth_detail": ("smooth_detail",),
            "no_temporal_smoothing": ("temporal_smoothing",),
            "em_only": ("prediction", "coarse_to_fine", "recovery", "smooth_detail", "temporal_smoothing"),
            # the reference as frame 0's hull, not carved by a first pass ([sequence] reference_carving)
            "no_reference_carving": ("reference_carving",),
            # the appearance anchors off ([track] appearance_weight = 0): the paper's geometry-only
            # tracker, the default until session 11 (its rows then: "default")
            "geometry_only": (),
            # the anchors' weight ([track] appearance_weight, the presets' 30) at a third, 3.3x, 10x
            "appearance_10": (), "appearance_100": (), "appearance_300": (),
            # an oracle bound on the anchors: the default's rows (the same vertices, cameras and
            # weights), each target moved to where the vertex's truth vertex projects at frame t
            "appearance_oracle": (),
            # the anchors' leash (track.sequence._ANCHOR_LEASH, 2 meanEdge: rows whose target the
            # geometry-only fit misses by more are dropped) at 4 meanEdge
            "leash_4": (),
            # the surface detail's displacement kept along each EM vertex's normal only (its part
            # along the surface dropped): the detail adds 0.05-0.08 point along the surface to
            # every anchored run (session 12)
            "detail_normal_only": (),
            # the KD-tree re-queried when a candidate moved 1 meanEdge, not 0.5 ([track] requery):
            # a quarter less EM CPU on the horse for +0.04 point (session 7, docs/tracking.md)
            "requery_1": (),
            # an oracle bound: the reference is the truth's frame-0 mesh (decimated as a hull is,
            # not carved); the frames' hulls and points are the run's as for every variant
            "truth_reference": ("reference_carving",),
            # an experiment on the data: every hull Taubin-smoothed (N iterations) before its
            # points are sampled and the reference made (the hulls' ridges rounded)
            "smoothed_hull_10": (), "smoothed_hull_30": (),
            # the data term against the rigidity: from the truth's own pose the EM on crane frames
            # 18-26 ends 1.28-2.32% of height off at the defaults, 1.26-1.93% at data_weight 20
            "data_weight_20": (), "rigidity_0.3": (),
            # smaller patches (S hops, default 4): from the truth's pose on its own points the EM
            # of crane frames 20 / 24 ends 0.92 / 1.25% off with S = 4, 0.60 / 0.77% with S = 2
            "patch_3": (), "patch_2": (),
            # fewer EM iterations per frame (default 30): from the truth's pose on perfect data the
            # EM slides further the longer it runs (crane frame 24: 0.95% after 5, 1.25% converged)
            "max_iters_15": (), "max_iters_10": ()}

# variants that change [track] options instead of ablating a part
TRACK_OPTIONS = {"geometry_only": {"appearance_weight": 0.0},
                 "appearance_10": {"appearance_weight": 10.0}, "appearance_100": {"appearance_weight": 100.0},
                 "appearance_300": {"appearance_weight": 300.0}, "appearance_oracle": {},
                 "requery_1": {"requery": 1.0},
                 "data_weight_20": {"data_weight": 20.0},
                 "rigidity_0.3": {"rigidity_weight": 0.3},
                 "patch_3": {"patch_size": 3}, "patch_2": {"patch_size": 2},
                 "max_iters_15": {"max_iters": 15}, "max_iters_10": {"max_iters": 10}}


# the variants whose silhouette error is measured (rasterising every frame in every camera)
SILHOUETTES = ("default", "geometry_only", "detail_normal_only")


def cli(*args: str) -> None:
    cmd = [sys.executable, "-m", "mvtrack.cli", *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{r.stderr[-2000:]}")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def prepare(source: str, work: Path, frames: int, degrade: str, segmentation: str) -> tuple[Path, Path]:
    """Scene and recon run in ``work`` (made if missing); the recon's wall and CPU seconds go
    to ``<run>/bench_recon_timing.json`` when this call makes it."""
    name = Path(source).stem if source.endswith(".npz") else source
    scene = work / f"{name}_{frames}_{degrade or 'clean'}".replace("=", "").replace(",", "_")
    if not (scene / "scene.json").is_file():
        args = ["synth", *(["--from-meshes", source, "--up", "y"] if source.endswith(".npz") else [source]),
                str(scene), "--frames", str(frames), "--format", "mp4", "-q", "--workers", "2"]
        cli(*args, *(["--degrade", degrade] if degrade else []))
    run = scene.parent / (scene.name + f"_recon_{segmentation}")
    if not (run / "run.json").is_file() or "recon" not in json.loads((run / "run.json").read_text()):
        w0, c0 = time.perf_counter(), _children_cpu()
        cli("recon", str(scene), str(run), "--segmentation", segmentation, "-q", "--workers", "2")
        (run / "bench_recon_timing.json").write_text(json.dumps(
            {"wall_s": round(time.perf_counter() - w0, 1), "cpu_s": round(_children_cpu() - c0, 1),
             "load_average_1min_at_end": round(os.getloadavg()[0], 2)}) + "\n")
    return scene, run


def scene_arguments(ap: argparse.ArgumentParser) -> None:
    """SOURCE, --frames, --degrade, --segmentation, --work: how a scene and its recon run are
    named in --work (``prepare``); the benches that read this one's work folder take the same.
    Without arguments: the built-in dancer, 60 frames (what ``make bench`` runs)."""
    ap.add_argument("source", nargs="?", default="dancer",
                    help="a (T, V, 3) mesh sequence .npz (y up) or 'dancer' (default)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--degrade", default="shadows=0.5")
    ap.add_argument("--segmentation", default="given", choices=("given", "plate"))
    ap.add_argument("--work", default="/tmp/bench_realmotion")


def scene_fps(scene: Path) -> float:
    """The rendered scene's frame rate (scene.json), 25 when it says none."""
    return float(json.loads((scene / "scene.json").read_text()).get("fps") or 25.0)


def load_run(scene: Path, run: Path):
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh, read_points

    lay = RunLayout(run)
    frames = lay.recon_frames()
    obs = {t: read_points(lay.recon_points(t)) if lay.recon_points(t).is_file() else (None, None) for t in frames}
    hulls = {t: read_mesh(lay.recon_mesh(t)) if lay.recon_mesh(t).is_file() else None for t in frames}
    truth = np.stack([read_mesh(scene / "gt" / "meshes" / f"{t:06d}.ply")[0] for t in frames])
    truth_faces = read_mesh(scene / "gt" / "meshes" / f"{frames[0]:06d}.ply")[1]
    grid = json.loads((run / "run.json").read_text())["recon"].get("grid")
    bounds = None
    if grid:
        lo = np.asarray(grid["origin"], dtype=float) - 0.5 * grid["spacing"]
        bounds = (lo, lo + grid["spacing"] * np.asarray(grid["shape"], dtype=float))
    return frames, obs, hulls, truth, truth_faces, bounds


def _configs(ablate, options=None):
    """The default preset (its [track] with ``options`` changed), its [sequence] with the
    reference's carving off when ablated (a ``build_reference`` option, not a
    ``SequenceTracker`` part), and the tracker's ablate."""
    from mvtrack.config import load_config

    cfg = load_config(preset="default")
    if options:
        cfg = cfg.replace("track", **options)
    if "reference_carving" not in ablate:
        return cfg, cfg.sequence, tuple(ablate)
    return cfg, dataclasses.replace(cfg.sequence, reference_carving=False), \
        tuple(a for a in ablate if a != "reference_carving")



def _oracle_rows(source, truth: dict):
    """``source.rows`` with every row's target replaced by the projection of the vertex's truth
    vertex (``truth[t]``: (V, 3), the reference's vertices' nearest truth vertices at frame t)."""
    from mvtrack.recon.flow import anchor_rows

    def rows(frame, vertices, origin, cameras=None):
        fl = source.frame_flow(frame, vertices, cameras=cameras)
        goal = np.empty_like(fl.pixel)
        for c, cam in enumerate(source.cameras):
            at = fl.camera == c
            goal[at] = cam.project(truth[frame][fl.vertex[at]])
        fl = dataclasses.replace(fl, flow=goal - fl.pixel)
        return anchor_rows(fl, source.cameras, origin, len(vertices))

    return rows


def track(frames, obs, hulls, bounds, ablate, fps=25.0, options=None, run=None, reference_hull=None,
          oracle=None):
    from mvtrack.track import SequenceTracker, build_reference

    cfg, seq, ablate = _configs(ablate, options)
    t0 = time.perf_counter()
    ref, meta = build_reference(seq, frames, hull=reference_hull or (lambda t: hulls[t]), points=lambda t: obs[t],
                                track=cfg.track, bounds=bounds)  # carved by a first pass, as the stage does
    st = SequenceTracker(ref, frames, start=meta["frame"], track=cfg.track, sequence=seq,
                         refine=cfg.refine, detail=cfg.detail, bounds=bounds, ablate=ablate)
    ref_s = time.perf_counter() - t0
    source = None
    if cfg.track.appearance_weight > 0:  # the anchors exactly as the track stage builds them
        if run is None:
            raise ValueError("track: the appearance anchors are on; they need the run directory (run=)")
        from mvtrack.eval.io import resolve_scene
        from mvtrack.recon.scene import Scene
        from mvtrack.recon.synthflow import anchor_source

        source = anchor_source(Scene.open(resolve_scene(run, None)), ref.vertices, ref.faces,
                               key_frame=meta["frame"], masks=run)
        if oracle is not None:  # (T, V, 3) truth: the targets where each vertex's truth vertex projects
            _, index = cKDTree(oracle[frames.index(meta["frame"])]).query(ref.vertices)
            source.rows = _oracle_rows(source, {t: oracle[i][index] for i, t in enumerate(frames)})
    out, em, recs, secs = {}, {}, {}, {}
    for t in st.order:
        p, n = obs[t]
        t0 = time.perf_counter()
        has = p is not None and len(p) > 0
        anchors = st.anchors(source, t) if source is not None and has else None
        o = st.step(p, n, frame=t, hull=hulls[t] if has else None, anchors=anchors)
        secs[t] = time.perf_counter() - t0
        out[t], em[t], recs[t] = o.vertices, st.tracker.vertices_of(o.motions), dict(o.record, status=o.status.value)
    t0 = time.perf_counter()
    raw = np.stack([out[t] for t in frames])
    final = st.smoothed(raw, [recs[t]["status"] for t in frames], fps=fps)  # as the stage writes
    meta = dict(meta, reference_s=ref_s, smoothing_s=time.perf_counter() - t0, raw_vertices=raw)
    return ref, meta, final, np.stack([em[t] for t in frames]), \
        [recs[t] for t in frames], np.array([secs[t] for t in frames])


def silhouette_errors(scene: Path, run: Path, frames, vertices, faces) -> np.ndarray:
    from mvtrack.recon.calibration import read_calibration
    from mvtrack.recon.fileio import read_mask
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.raster import silhouette

    lay = RunLayout(run)
    cams = read_calibration(scene / "calibration.json")
    err = np.full((len(frames), len(cams)), np.nan)
    for i, t in enumerate(frames):
        for c, cam in enumerate(cams):
            m = read_mask(lay.silhouette(cam.name, t), shape=(cam.height, cam.width))
            if m.any():
                err[i, c] = np.count_nonzero(silhouette(cam, vertices[i], faces) ^ m) / np.count_nonzero(m)
    return err


def metrics(ref, meta, out, recs, secs, truth, frames) -> dict:
    from mvtrack.eval.geometry import jitter

    k0 = frames.index(meta["frame"])
    _, index = cKDTree(truth[k0]).query(ref.vertices)
    err = np.linalg.norm(out - truth[:, index], axis=2)  # (T, V) metres
    height = float(np.ptp(truth[k0][:, 2]))  # scenes are z up after synth
    per_frame = err.mean(axis=1)
    k = max(1, len(frames) // 10)
    j = jitter(out, truth, index)
    flagged = [t for t, r in zip(frames, recs) if r["status"] in ("no_data", "diverged")]
    recovered = [t for t, r in zip(frames, recs) if r["status"] == "ok" and "recovery" in r]
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    return {
        "frames": len(frames), "reference_frame": meta["frame"], "reference_vertices": len(ref.vertices),
        "height_m": round(height, 3),
        "vertex_error_mean_pct_height": pct(err.mean()), "vertex_error_p95_pct_height": pct(np.percentile(err, 95)),
        "worst_frame_pct_height": pct(per_frame.max()), "worst_frame": int(frames[int(np.argmax(per_frame))]),
        "first_tenth_pct_height": pct(per_frame[:k].mean()), "last_tenth_pct_height": pct(per_frame[-k:].mean()),
        "jitter_ratio_to_truth": round(float(j.tracked.mean() / max(j.truth.mean(), 1e-12)), 3),
        "jitter_mm_per_frame2": round(1000 * float(j.tracked.mean()), 3),
        "truth_jitter_mm_per_frame2": round(1000 * float(j.truth.mean()), 3),
        "flagged_frames": len(flagged), "flagged": flagged[:20],
        "recovered_frames": len(recovered), "recovered": recovered[:20],
        "track_s_per_frame": round(float(secs.mean()) + meta.get("smoothing_s", 0.0) / len(frames), 3),
        "track_s_per_frame_p95": round(float(np.percentile(secs, 95)), 3),
        **({"reference_build_s": round(meta["reference_s"], 2)} if "reference_s" in meta else {}),
        # the reference's carving: a first EM pass over every frame (CPU, inside reference_build_s)
        **({"reference_carving": meta["carving"],
            "reference_carving_cpu_s_per_frame": round(meta["carving"]["cpu_s"] / len(frames), 3)}
           if "carving" in meta else {}),
        **({"temporal_smoothing_s": round(meta["smoothing_s"], 2)} if "smoothing_s" in meta else {}),
        "per_frame_error_pct_height": [pct(x) for x in per_frame],
    }


def _taubin(v: np.ndarray, f: np.ndarray, iterations: int, lam: float = 0.5, mu: float = -0.53) -> np.ndarray:
    """Taubin's lambda-mu smoothing of a mesh (umbrella operator): rounds ridges, keeps the volume."""
    from mvtrack.geometry import vertex_adjacency

    adj = vertex_adjacency(f, len(v))
    deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1.0)[:, None]
    x = v.copy()
    for _ in range(iterations):
        for k in (lam, mu):
            x = x + k * (adj @ x / deg - x)
    return x


def smoothed_hulls(frames, hulls, iterations: int, n_points: int = 10_000, seed: int = 0):
    """Each frame's hull smoothed and its points re-sampled (``recon.mesh.sample_points``)."""
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.mesh import sample_points

    obs, out = {}, {}
    for t in frames:
        if hulls[t] is None:
            obs[t], out[t] = (None, None), None
            continue
        v = _taubin(hulls[t][0], hulls[t][1], iterations)
        out[t] = (v, hulls[t][1])
        obs[t] = sample_points(v, hulls[t][1], vertex_normals(v, hulls[t][1]), n_points,
                               np.random.default_rng([seed, t]))
    return obs, out


def run_variant(name: str, scene: str, run: str, silhouettes: bool, work: str) -> dict:
    """One row: track with the variant's parts off, save the vertices (so a crash in the
    metrics loses nothing), measure."""
    scene, run = Path(scene), Path(run)
    frames, obs, hulls, truth, truth_faces, bounds = load_run(scene, run)
    c0 = time.process_time()
    fps = scene_fps(scene)
    truth_mesh = (lambda t: (truth[frames.index(t)], truth_faces)) if name == "truth_reference" else None
    import mvtrack.track.sequence as sequence

    leash, detail = sequence._ANCHOR_LEASH, sequence.SequenceTracker._surface_detail
    if name == "leash_4":
        sequence._ANCHOR_LEASH = 4.0
    if name == "detail_normal_only":
        def normal_only(self, vertices, hull):
            out, rec = detail(self, vertices, hull)
            n = sequence.vertex_normals(vertices, self.reference.faces)
            return vertices + np.sum((out - vertices) * n, axis=1, keepdims=True) * n, rec

        sequence.SequenceTracker._surface_detail = normal_only
    if name.startswith("smoothed_hull_"):
        obs, hulls = smoothed_hulls(frames, hulls, int(name.rsplit("_", 1)[1]))
    try:
        ref, meta, out, em, recs, secs = track(frames, obs, hulls, bounds, VARIANTS[name], fps,
                                               options=TRACK_OPTIONS.get(name), run=run, reference_hull=truth_mesh,
                                               oracle=truth if name == "appearance_oracle" else None)
    finally:
        sequence._ANCHOR_LEASH, sequence.SequenceTracker._surface_detail = leash, detail
    cpu = (time.process_time() - c0) / len(frames)
    # raw_vertices: each frame's own result before the temporal smoothing (re-smoothing needs no re-tracking)
    np.savez(Path(work) / f"{run.name}_{name}.npz", vertices=out, em_vertices=em, faces=ref.faces,
             raw_vertices=meta.pop("raw_vertices"), reference_vertices=ref.vertices)
    (Path(work) / f"{run.name}_{name}_records.json").write_text(json.dumps(recs, default=str))
    row = metrics(ref, meta, out, recs, secs, truth, frames)
    row["track_cpu_s_per_frame"] = round(cpu, 3)
    row["recovery_attempt_frames"] = sum("recovery" in r for r in recs)
    if silhouettes:
        for what, v in (("em", em), ("output", out)):
            e = silhouette_errors(scene, run, frames, v, ref.faces)
            row[f"silhouette_error_{what}_median_pct"] = round(100 * float(np.nanmedian(e)), 2)
            row[f"silhouette_error_{what}_p95_pct"] = round(100 * float(np.nanpercentile(e, 95)), 2)
            row[f"per_frame_silhouette_error_{what}_median_pct"] = [
                round(100 * float(x), 2) for x in np.nanmedian(e, axis=1)]
    return row


def resmooth_variant(name: str, scene: Path, run: Path, work: Path, before: dict, silhouettes: bool) -> dict:
    """``before``'s row with this code's temporal smoothing applied to the frames' own results
    that its run saved (``raw_vertices``, or ``vertices`` of a run made before the smoothing
    existed): no re-tracking, valid only while ``SequenceTracker.step`` is unchanged since
    ``before``'s commit (the caller's claim, recorded in the row). Tracking seconds are
    ``before``'s plus the smoothing's; the EM meshes' silhouette error is ``before``'s."""
    from mvtrack.track import SequenceTracker, build_reference

    frames, obs, hulls, truth, truth_faces, bounds = load_run(scene, run)
    saved = np.load(work / f"{run.name}_{name}.npz")
    if "raw_vertices" in saved:
        raw = saved["raw_vertices"]
    elif "temporal_smoothing_s" not in before:  # tracked before the smoothing existed: output = own results
        raw = saved["vertices"]
    else:
        raise SystemExit(f"--resmooth: {work / f'{run.name}_{name}.npz'} holds no unsmoothed output")
    recs = json.loads((work / f"{run.name}_{name}_records.json").read_text())
    cfg, seq, ablate = _configs(VARIANTS[name], TRACK_OPTIONS.get(name))
    ref, meta = build_reference(seq, frames, hull=lambda t: hulls[t], points=lambda t: obs[t],
                                track=cfg.track, bounds=bounds)
    if not np.array_equal(ref.faces, saved["faces"]) or len(ref.vertices) != raw.shape[1]:
        raise SystemExit("--resmooth: the reference differs from the saved run's; re-track instead")
    st = SequenceTracker(ref, frames, start=meta["frame"], track=cfg.track, sequence=seq,
                         refine=cfg.refine, detail=cfg.detail, bounds=bounds, ablate=ablate)
    fps = scene_fps(scene)
    w0, c0 = time.perf_counter(), time.process_time()
    out = st.smoothed(raw, [r["status"] for r in recs], fps=fps)
    sm_wall, sm_cpu = time.perf_counter() - w0, time.process_time() - c0
    np.savez(work / f"{run.name}_{name}_resmoothed.npz", vertices=out, faces=ref.faces)
    row = metrics(ref, meta, out, recs, np.full(len(frames), before["track_s_per_frame"]), truth, frames)
    row["track_s_per_frame"] = round(before["track_s_per_frame"] + sm_wall / len(frames), 3)
    row["track_cpu_s_per_frame"] = round(before["track_cpu_s_per_frame"] + sm_cpu / len(frames), 3)
    row["temporal_smoothing_s"] = round(sm_wall, 2)
    for k in ("track_s_per_frame_p95", "reference_build_s", "recovery_attempt_frames",
              "silhouette_error_em_median_pct", "silhouette_error_em_p95_pct",
              "per_frame_silhouette_error_em_median_pct"):
        if k in before:
            row[k] = before[k]
    if silhouettes:
        e = silhouette_errors(scene, run, frames, out, ref.faces)
        row["silhouette_error_output_median_pct"] = round(100 * float(np.nanmedian(e)), 2)
        row["silhouette_error_output_p95_pct"] = round(100 * float(np.nanpercentile(e, 95)), 2)
        row["per_frame_silhouette_error_output_median_pct"] = [
            round(100 * float(x), 2) for x in np.nanmedian(e, axis=1)]
    return row


def measure(run: Path, frames, truth, scene, silhouettes: bool) -> dict:
    """The metrics of a finished ``mvtrack track`` run (its sequence.npz and run.json)."""
    from mvtrack.recon.fileio import load_npz, read_json
    from mvtrack.recon.meshio import read_mesh
    from mvtrack.track import Reference

    seq = load_npz(run / "track" / "sequence.npz")
    ref = Reference(*read_mesh(run / "track" / "reference.ply"))
    meta = read_json(run / "track" / "reference.json")
    state = read_json(run / "run.json")
    recs = [state["track"]["frames"][f"{t:06d}"] for t in frames]
    secs = np.array([r.get("seconds", np.nan) for r in recs])
    out = np.asarray(seq["vertices"], dtype=np.float64)
    row = metrics(ref, meta, out, recs, secs, truth, frames)
    row["commit"] = state.get("versions", {}).get("mvtrack")
    if silhouettes:
        e = silhouette_errors(scene, run, frames, out, ref.faces)
        row["silhouette_error_output_median_pct"] = round(100 * float(np.nanmedian(e)), 2)
    return row


PRODUCT = ("track", "recon", "mvtrack", "eval", "data_synth", "checks", "geometry", "pyproject.toml")


def code() -> dict:
    """The commit the bench ran at, the last commit that changed the product's code (bench-only
    commits leave it; rows are compared by it), and whether that code had uncommitted changes."""
    def git(*a: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True).stdout.strip()

    return {"commit": git("rev-parse", "--short", "HEAD"),
            "product_commit": git("log", "-1", "--format=%h", "--", *PRODUCT),
            "dirty": bool(git("status", "--porcelain", "--", *PRODUCT))}


def _version(c) -> str:
    if isinstance(c, str):
        return c
    return f"{c.get('product_commit', c['commit'])}{'+' if c.get('dirty') else ''}"


def _commit(result: dict) -> str:
    return _version(result.get("code"))


def accumulate(result: dict, out: Path) -> dict:
    """``result`` with what ``out`` already holds: its rows of the same commit that this run did
    not redo, and its runs at other commits under ``"earlier"``."""
    if not out.is_file():
        return result
    old = json.loads(out.read_text())
    earlier = old.pop("earlier", [])
    same = (old.get("source"), old.get("frames"), old.get("degrade"), old.get("segmentation")) == \
        (result["source"], result["frames"], result["degrade"], result["segmentation"])
    if not same:
        raise SystemExit(f"--out {out}: holds another sequence/segmentation; pick another name")
    if _version(old.get("code")) == _version(result["code"]):
        result["variants"] = {**{k: v for k, v in old["variants"].items() if k not in result["variants"]},
                              **result["variants"]}
    elif old.get("variants"):
        earlier.append(old)
    if earlier:
        result["earlier"] = earlier
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    scene_arguments(ap)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--out", help="JSON path (also printed)")
    ap.add_argument("--plot", help="PNG of the per-frame error of every variant")
    ap.add_argument("--no-silhouettes", action="store_true", help="skip the silhouette error")
    ap.add_argument("--jobs", type=int, default=1, help="variants tracked in parallel processes")
    ap.add_argument("--prepare-only", action="store_true", help="make the scene and the recon run, then stop")
    ap.add_argument("--resmooth", action="store_true", help="no tracking: this code's temporal smoothing on the "
                    "unsmoothed output that --out's run saved in --work (only while SequenceTracker.step is "
                    "unchanged since that run's commit; the row records both commits)")
    ap.add_argument("--measure", metavar="RUN", help="only measure a run directory that `mvtrack track` "
                    "wrote (e.g. with older code: the 'before' row) against SOURCE's scene in --work")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene, run = prepare(args.source, work, args.frames, args.degrade, args.segmentation)
    if args.prepare_only:
        print(json.dumps({"scene": str(scene), "run": str(run)}))
        return 0
    recon = json.loads((run / "run.json").read_text())["recon"]
    timing = json.loads((run / "bench_recon_timing.json").read_text()) \
        if (run / "bench_recon_timing.json").is_file() else {}
    frames, obs, hulls, truth, truth_faces, bounds = load_run(scene, run)
    result = {"source": args.source, "frames": args.frames, "degrade": args.degrade,
              "segmentation": args.segmentation, "cameras": "8 ring, 640x480",
              "scene": str(scene), "run": str(run),
              "recon_s_per_frame": round(recon["seconds"] / max(len(frames), 1), 3),
              **({"recon_wall_s_per_frame": round(timing["wall_s"] / len(frames), 3),
                  "recon_cpu_s_per_frame": round(timing["cpu_s"] / len(frames), 3)} if timing else {}),
              "load_average_1min_at_start": round(os.getloadavg()[0], 2),
              "code": code(), "variants": {}}
    if args.measure:
        result["variants"]["measured_run"] = measure(Path(args.measure), frames, truth, scene,
                                                     not args.no_silhouettes)
        args.variants = ""
    if args.resmooth:
        before = json.loads(Path(args.out).read_text())
        for name in [v for v in args.variants.split(",") if v]:
            row = resmooth_variant(name, scene, run, work, before["variants"][name], not args.no_silhouettes)
            row["tracked_at"] = _commit(before)
            row["derived"] = (f"the frames' own results tracked at {_commit(before)} (SequenceTracker.step "
                              f"unchanged since), smoothed in time by {_commit(result)}'s SequenceTracker.smoothed; "
                              "no re-tracking")
            result["variants"][name] = row
        for k in ("recon_wall_s_per_frame", "recon_cpu_s_per_frame"):
            result[k] = before.get(k, result.get(k))
        args.variants = ""
    names = [v for v in args.variants.split(",") if v]
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=get_context("spawn")) as pool:
        futures = {n: pool.submit(run_variant, n, str(scene), str(run), not args.no_silhouettes and n in SILHOUETTES,
                                  str(work)) for n in names}
        for name in names:
            row = futures[name].result()
            result["variants"][name] = row
            print(f"{name}: {row['vertex_error_mean_pct_height']}% mean, worst {row['worst_frame_pct_height']}%, "
                  f"flagged {row['flagged_frames']}, jitter x{row['jitter_ratio_to_truth']}, "
                  f"{row['track_s_per_frame']} s/frame", file=sys.stderr)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    result["load_average_1min_at_end"] = round(os.getloadavg()[0], 2)
    if args.out:
        result = accumulate(result, Path(args.out))
    text = write_result(result, args.out, echo=False)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 5), sharex=True, height_ratios=(3, 2))
        for name, row in result["variants"].items():
            line, = ax.plot(frames, row["per_frame_error_pct_height"], label=f"{name} ({_commit(result)})", lw=1.2)
            for what, style in (("output", "-"), ("em", ":")):
                if f"per_frame_silhouette_error_{what}_median_pct" in row:
                    bx.plot(frames, row[f"per_frame_silhouette_error_{what}_median_pct"], style,
                            color=line.get_color(), lw=1.0, label=f"{name}, {what}")
        for old in result.get("earlier", []):
            if "default" in old["variants"]:
                ax.plot(frames, old["variants"]["default"]["per_frame_error_pct_height"], "--", lw=1.0,
                        label=f"default ({_commit(old)})")
        flagged = result["variants"].get("default", {}).get("flagged", [])
        if flagged:
            ax.plot(flagged, [0] * len(flagged), "rx", ms=5, label="flagged (default)")
        ax.set_ylabel("mean vertex error,\n% of height")
        bx.set_ylabel("median silhouette\nerror, %")
        bx.set_xlabel("frame")
        ax.set_title(f"{Path(args.source).stem}, {len(frames)} frames, {args.degrade or 'clean'}, "
                     f"silhouettes {args.segmentation}")
        for a in (ax, bx):
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=100)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
