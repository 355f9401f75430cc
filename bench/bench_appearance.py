"""Appearance anchoring on the synthetic dancer: the EM with and without optical-flow anchors.

The dancer (8 cameras on a ring, 640x480, ``--frames`` frames, rendered to mp4 by data_synth) is
reconstructed by the recon stage from its exact silhouettes (``[segmentation] method = "given"``
on the scene's masks, which data_synth writes equal to gt/masks), so what is measured is the
tracker, not the segmentation. The reference is frame 0's hull decimated as the track stage
does; each frame starts from the previous frame's motions. With ``appearance_weight`` w > 0,
frame t gets the flow from frame t-1 to t at the previous EM mesh's visible vertices
(``recon.flow.PointTracks``: point tracks matched against their templates) as anchors
(``track.anchors``).

Per weight: vertex error (each tracked vertex stands for its nearest truth vertex at frame 0, as
``mvtrack eval`` does) mean / p95 / worst frame in cm and % of height, the first and last tenth
of the frames, jitter (mean |second difference|, ratio to the truth's), silhouette error of
the EM meshes against the exact masks (median over cameras and frames), and seconds per frame
of the EM and of the flow (wall and CPU). ``flow_accuracy_on_truth``: the flow of each method at
the truth mesh's visible vertices against their true projected motion (frames 15, 25, 35, 50);
``track_accuracy_on_truth``: point tracks carried along the truth mesh over the whole sequence
against the truth's projections (chained, and matched against templates). Per weight also the
anchor targets' and the mesh's own projection error against the truth (``target_error_px_median``,
``mesh_error_px_median``) and the tracks' median age. Prints one JSON object; ``--out`` also
writes it.

Usage: ``python bench/bench_appearance.py [--frames 60] [--weights 0,1,3] [--oracle]
[--format mp4|png] [--max-age 8] [--edge-px 4] [--max-offset 4] [--keys] [--jobs 2] [--work DIR]
[--scene DIR --run DIR] [--out bench/out/bench_appearance.json]``. ``--keys`` keys the tracks to
frame 0 (``PointTracks.set_keys``: re-identified against the reference frame, never born at the
drifted projection); ``--scene``/``--run`` track an existing scene and its exact-silhouette recon
(e.g. the shared realmotion cache) for its first ``--frames`` frames instead of rendering.

Diagnostics (issue 17): every row splits the error in the truth vertex's local frame (normal,
tangential) and reports the *drift*, the error minus frame 0's kept in that frame (what anchors
can fix; frame 0's error is the reference's floor), for the vertices with anchor rows and
without; ``anchor_diagnostics`` gives the anchored vertex / patch fractions, the term's
stiffness against the data term's, the Huber inliers and the EM iterations; targets and meshes
are also measured against the vertices' frame-0 material points (``*_carried_px_*``).
``--oracle-weights 10,20,50 --oracle-kind vertex,carried``: oracle rows (``carried``: targets at
the material point, frame 0's offset kept); ``--huber-px``, ``--config key=value`` (TrackConfig)
vary the term; ``--key-accuracy`` measures keyed tracks carried along the truth.

``--synth`` (issue 17, analysis by synthesis): the targets come from ``recon.synthflow`` instead
of point tracks: the previous EM mesh rendered with the frame-0 images' texture, DIS flow from
that image to frame t (``--sigma``, ``--max-fb-error``, ``--same-camera``; ``--synth-passes 2``
re-synthesizes at the frame's first result and runs the EM again).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench.common from a checkout


def _scene(work: Path, frames: int, cameras: int, size: tuple[int, int], fmt: str = "mp4") -> Path:
    """Render the dancer (colour frames as ``fmt``) and reconstruct it from its given (exact)
    masks; reused if present."""
    from mvtrack.data_synth.rigs import ring_rig
    from mvtrack.data_synth.scenes import make_scene
    from mvtrack.data_synth.writer import write_scene

    from mvtrack.config import load_config
    from mvtrack.pipeline import run_pipeline

    tag = f"dancer_{frames}f_{cameras}c_{size[0]}x{size[1]}" + ("" if fmt == "mp4" else f"_{fmt}")
    scene, run = work / tag / "scene", work / tag / "run"
    if not (run / "recon" / f"{frames - 1:06d}.ply").is_file():
        truth = make_scene("dancer", n_frames=frames, seed=0)
        rig = ring_rig(cameras, width=size[0], height=size[1], volume=truth.volume)
        write_scene(scene, truth, rig, formats=(fmt,), seed=0, workers=1)
        cfg = load_config(preset="default")
        cfg = dataclasses.replace(cfg, segmentation=dataclasses.replace(cfg.segmentation, method="given"))
        run_pipeline(scene, run, cfg, stages=("recon",), workers=1)
    return work / tag


def _linked(work: Path, scene: Path, run: Path) -> Path:
    """A work folder whose ``scene`` and ``run`` link to an existing scene and recon run."""
    root = work / f"linked_{scene.name}"
    root.mkdir(parents=True, exist_ok=True)
    for name, target in (("scene", scene), ("run", run)):
        link = root / name
        if not link.exists():
            link.symlink_to(target.resolve(), target_is_directory=True)
    return root


def _local_frames(vertices: np.ndarray, faces: np.ndarray, neighbour: np.ndarray) -> np.ndarray:
    """(V, 3, 3) per-vertex orthonormal frames, rows (t1, t2, n): n the vertex normal, t1 the
    edge to a fixed neighbour projected onto the tangent plane (so the frame turns with the
    surface and a material offset keeps its local coordinates)."""
    from mvtrack.geometry import vertex_normals

    n = vertex_normals(vertices, faces)
    e = vertices[neighbour] - vertices
    t1 = e - np.sum(e * n, axis=1, keepdims=True) * n
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-12)
    return np.stack([t1, np.cross(n, t1), n], axis=1)


def _carried(truth: np.ndarray, frames: np.ndarray, index: np.ndarray, points0: np.ndarray) -> np.ndarray:
    """(T, V, 3) where the material points ``points0`` (frame 0, near truth vertices ``index``)
    are at every frame: each offset from its truth vertex kept in that vertex's local frame."""
    local = np.einsum("vij,vj->vi", frames[0, index], points0 - truth[0, index])
    return truth[:, index] + np.einsum("tvji,vj->tvi", frames[:, index], local)


def _track(root: Path, weight: float, method: str = "lk", blank: bool = True, tracks: bool = True,
           oracle: bool | str = False, max_age: int = 8, edge_px: float = 0.0, max_offset: float = 4.0,
           truth_birth: bool = False, keys: bool = False, n_frames: int | None = None,
           huber_px: float | None = None, config: dict | None = None, synth: bool = False,
           sigma: float = 3.0, max_fb_error: float = 2.0, synth_passes: int = 1,
           same_camera: bool = False) -> dict:
    """One tracked variant. ``oracle``: False, ``"vertex"`` (targets: where the truth vertex
    nearest to the reference vertex at frame 0 projects) or ``"carried"`` (where the vertex's
    frame-0 material point projects: its offset from that truth vertex carried in the
    vertex's local frame, so the frame-0 error is kept, only the drift is corrected)."""
    import mvtrack.track.anchors as anchors_module
    import mvtrack.track.em as em_module
    from mvtrack.eval.geometry import subject_height, vertex_correspondence
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.flow import PointTracks, anchor_arrays, vertex_flow
    from mvtrack.recon.layout import RunLayout
    from mvtrack.recon.meshio import read_mesh, read_points
    from mvtrack.recon.raster import silhouette
    from mvtrack.recon.scene import Scene
    from mvtrack.track.anchors import Anchors
    from mvtrack.track.config import TrackConfig
    from mvtrack.track.em import Tracker
    from mvtrack.track.reference import reference_from_mesh

    if oracle is True:
        oracle = "vertex"
    if huber_px is not None:  # a diagnostic: the robust loss's threshold (module constant)
        anchors_module.HUBER_PX = float(huber_px)
    scene = Scene.open(root / "scene")
    layout = RunLayout(root / "run")
    n = scene.n_frames if n_frames is None else min(n_frames, scene.n_frames)
    ref = reference_from_mesh(*read_mesh(layout.recon_mesh(0)), target_vertices=5000)
    truth = np.stack([np.asarray(scene.gt_mesh(t)[0], float) for t in range(n)])
    tf = np.asarray(scene.gt_mesh(0)[1], np.int64)
    neighbour = np.zeros(len(truth[0]), np.int64)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        neighbour[tf[:, a]] = tf[:, b]
    frames_t = np.stack([_local_frames(truth[t], tf, neighbour) for t in range(n)])
    index, _ = vertex_correspondence(ref.vertices, ref.faces, truth[0], tf, method="nearest")
    carried_ref = _carried(truth, frames_t, index, ref.vertices)  # (T, V, 3) the ref's material points
    tracker = Tracker(ref, TrackConfig(appearance_weight=weight, **(config or {})))
    motions = tracker.rest_motions()
    # Instrumentation (diagnostics only): the last EM iteration's data pairs and anchor term
    probe: dict = {}
    solver_step = tracker.solver.step

    def step_probe(motions_, points_, patch_, vertex_, post_, **kw):
        probe["data"] = (vertex_, post_, patch_, kw["data_scale"])
        return solver_step(motions_, points_, patch_, vertex_, post_, **kw)

    tracker.solver.step = step_probe
    term = em_module.anchor_term

    def term_probe(anchors_, positions_, *a, **kw):
        out_ = term(anchors_, positions_, *a, **kw)
        r = np.linalg.norm(anchors_.residuals(positions_), axis=1)
        h = anchors_module.HUBER_PX
        probe["anchor"] = (anchors_.vertex, kw["weight"] * anchors_.weight
                           * np.where(r <= h, 1.0, h / np.maximum(r, 1e-300)), r, out_.inlier_fraction)
        return out_

    em_module.anchor_term = term_probe
    diag = {k: [] for k in ("anchored_vertex_fraction", "anchored_patch_fraction", "stiffness_ratio_vertex",
                            "stiffness_ratio_patch", "huber_inlier_fraction", "residual_px_median",
                            "iterations", "converged")}
    target_carried_px, final_carried_px, mesh_carried_px = [], [], []
    anchored_mask = np.zeros((n, len(ref.vertices)), bool)  # per frame: vertices with anchor rows
    views = np.zeros((n, len(ref.vertices)), np.int64)  # ... and their rows (cameras)
    images = [scene.frame(c.name, 0) for c in scene.cameras]
    masks = [scene.given_mask(c.name, 0) for c in scene.cameras] if blank else None
    point_tracks = PointTracks(len(scene.cameras), len(ref.vertices), max_age=max_age,
                               max_offset=max_offset) if tracks else None
    synth_source = None
    if synth and weight > 0:  # analysis by synthesis: targets from the frame-0-textured render
        from mvtrack.recon.synthflow import SynthFlowAnchorSource

        synth_source = SynthFlowAnchorSource(
            scene.cameras, ref.faces, len(ref.vertices), key_frame=0, key_vertices=ref.vertices,
            images=lambda k: [scene.frame(c.name, k) for c in scene.cameras],
            masks=(lambda k: [scene.given_mask(c.name, k) for c in scene.cameras]) if blank else None,
            edge_px=edge_px, sigma=sigma, max_fb_error=max_fb_error, same_camera=same_camera)
        point_tracks = None
    if keys and point_tracks is not None:  # keyed to the reference (frame 0)
        point_tracks.set_keys(scene.cameras, images, ref.vertices, ref.faces,
                              normals=vertex_normals(ref.vertices, ref.faces), masks=masks, edge_px=edge_px)
    out, em_s, flow_s, em_cpu, flow_cpu, rows = [], [], [], [], [], []
    target_px, mesh_px, ages, by_key = [], [], [], []  # per row: target, mesh vs the truth's
    for t in range(n):
        pts, nrm = read_points(layout.recon_points(t))
        anchors = None
        if t > 0:
            new_images = [scene.frame(c.name, t) for c in scene.cameras]
            new_masks = [scene.given_mask(c.name, t) for c in scene.cameras] if blank else None
            if weight > 0:
                t0, c0 = time.perf_counter(), time.process_time()
                prev = tracker.vertices_of(motions)
                kw = dict(normals=vertex_normals(prev, ref.faces), masks0=masks, masks1=new_masks)
                if synth_source is not None:
                    fl = synth_source.flow(new_images, prev, new_masks)
                elif tracks:
                    # truth_birth (a diagnostic): the tracks start and end at the truth vertices'
                    # projections, carried by the measured flow
                    at = truth[t - 1, index] if truth_birth else prev
                    if truth_birth:
                        kw["normals"] = vertex_normals(at, ref.faces)
                    fl = point_tracks.step(scene.cameras, images, new_images, at, ref.faces,
                                           edge_px=edge_px, **kw)
                else:
                    fl = vertex_flow(scene.cameras, images, new_images, prev, ref.faces, method=method, **kw)
                origin = tracker.own_predictions(motions)[fl.vertex]
                jac, target = anchor_arrays(fl, scene.cameras, origin)
                weights = fl.confidence
                for c, cam in enumerate(scene.cameras):
                    r = fl.camera == c
                    true_uv = cam.project(truth[t, index[fl.vertex[r]]])
                    target_px.append(np.linalg.norm(fl.pixel[r] + fl.flow[r] - true_uv, axis=1))
                    mesh_px.append(np.linalg.norm(cam.project(prev[fl.vertex[r]])
                                                  - cam.project(truth[t - 1, index[fl.vertex[r]]]), axis=1))
                    if point_tracks is not None:
                        ages.append(point_tracks.age[c, fl.vertex[r]])
                        by_key.append(keys & (point_tracks.template_age[c, fl.vertex[r]] == 0))
                for c, cam in enumerate(scene.cameras):  # against the material point's projection
                    r = fl.camera == c
                    target_carried_px.append(np.linalg.norm(
                        fl.pixel[r] + fl.flow[r] - cam.project(carried_ref[t, fl.vertex[r]]), axis=1))
                    mesh_carried_px.append(np.linalg.norm(
                        cam.project(prev[fl.vertex[r]]) - cam.project(carried_ref[t - 1, fl.vertex[r]]), axis=1))
                if oracle:  # the same rows, their targets where the truth (vertex / material point) projects
                    goal = truth[t, index] if oracle == "vertex" else carried_ref[t]
                    for c, cam in enumerate(scene.cameras):
                        r = fl.camera == c
                        target[r] = cam.project(goal[fl.vertex[r]]) - cam.project(origin[r])
                    weights = np.ones(len(fl))
                anchors = Anchors(vertex=fl.vertex, origin=origin, jacobian=jac, target=target,
                                  weight=weights)
                flow_s.append(time.perf_counter() - t0)
                flow_cpu.append(time.process_time() - c0)
                rows.append(len(fl))
            images, masks = new_images, new_masks
        t0, c0 = time.perf_counter(), time.process_time()
        probe.clear()
        res = tracker.track_frame(pts, nrm, motions, anchors=anchors)
        for _ in range(synth_passes - 1 if (synth_source is not None and anchors is not None) else 0):
            # re-synthesize at this frame's result (closer to the truth than the previous frame's
            # mesh: the flow has less to bridge) and track the frame again from the start motions
            c1 = time.process_time()
            fl = synth_source.flow(images, res.vertices, masks)
            origin = tracker.own_predictions(res.motions)[fl.vertex]
            jac, target = anchor_arrays(fl, scene.cameras, origin)
            anchors = Anchors(vertex=fl.vertex, origin=origin, jacobian=jac, target=target, weight=fl.confidence)
            flow_cpu[-1] += time.process_time() - c1
            probe.clear()
            res = tracker.track_frame(pts, nrm, motions, anchors=anchors)
        em_s.append(time.perf_counter() - t0)
        em_cpu.append(time.process_time() - c0)
        diag["iterations"].append(res.iterations)
        diag["converged"].append(bool(res.converged))
        if anchors is not None and "anchor" in probe:
            av, aw, ar, inl = probe["anchor"]
            dv, dw, dp, ds = probe["data"]
            nv, npatch = len(ref.vertices), tracker.n_patches
            labels = tracker.patches.labels
            a_v = np.bincount(av, weights=aw, minlength=nv)  # per direction in the image plane
            d_v = ds * np.bincount(dv, weights=dw, minlength=nv)
            a_p = np.bincount(labels[av], weights=aw, minlength=npatch)
            d_p = ds * np.bincount(dp, weights=dw, minlength=npatch)
            hit = a_v > 0
            anchored_mask[t] = hit
            views[t] = np.bincount(anchors.vertex, minlength=nv)
            diag["anchored_vertex_fraction"].append(float(hit.mean()))
            diag["anchored_patch_fraction"].append(float((a_p > 0).mean()))
            diag["stiffness_ratio_vertex"].append(float(np.median(a_v[hit] / np.maximum(d_v[hit], 1e-12))))
            diag["stiffness_ratio_patch"].append(float(np.median(a_p[a_p > 0] / np.maximum(d_p[a_p > 0], 1e-12))))
            diag["huber_inlier_fraction"].append(float(inl))
            diag["residual_px_median"].append(float(np.median(ar)))
            for c, cam in enumerate(scene.cameras):  # the final mesh against the material points
                r = anchors.vertex[fl.camera == c]
                final_carried_px.append(np.linalg.norm(cam.project(res.vertices[r])
                                                       - cam.project(carried_ref[t, r]), axis=1))
        motions = res.motions
        out.append(res.vertices)
    tracked = np.stack(out)
    # scored as mvtrack eval does: each tracked vertex stands for its nearest truth vertex at frame 0
    index, _ = vertex_correspondence(tracked[0], ref.faces, truth[0], tf, method="nearest")
    err = np.linalg.norm(tracked - truth[:, index], axis=2)  # (T, V) m
    per_frame = err.mean(axis=1)
    # The error in the truth vertex's local frame (t1, t2, n): normal / tangential parts, and
    # the drift: the error minus frame 0's (carried in the local frame: the material point)
    loc = np.einsum("tvij,tvj->tvi", frames_t[:, index], tracked - truth[:, index])
    drift = loc - loc[:1]
    normal_pf = np.abs(loc[:, :, 2]).mean(axis=1)
    tangent_pf = np.linalg.norm(loc[:, :, :2], axis=2).mean(axis=1)
    drift_t_pf = np.linalg.norm(drift[:, :, :2], axis=2).mean(axis=1)
    drift_n_pf = np.abs(drift[:, :, 2]).mean(axis=1)
    drift_pf = np.linalg.norm(drift, axis=2).mean(axis=1)
    height = subject_height(truth[0])
    tenth = max(1, n // 10)
    acc = lambda x: np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=2).mean()  # noqa: E731
    sil = []
    for t in range(0, n, max(1, n // 12)):
        for c in scene.cameras:
            m = scene.gt_mask(c.name, t)
            r = silhouette(c, tracked[t], ref.faces)
            sil.append(np.sum(r ^ m) / max(m.sum(), 1))
    pct = lambda x: round(100 * float(x) / height, 3)  # noqa: E731
    return {
        "appearance_weight": weight, "flow": method, "background_blanked": blank,
        "point_tracks": tracks and not synth, "synth_targets": synth, "synth_sigma": sigma if synth else None,
        "synth_max_fb_error_px": max_fb_error if synth else None,
        "synth_passes": synth_passes if synth else None,
        "synth_same_camera": same_camera if synth else None,
        "oracle_targets": oracle, "max_age": max_age, "edge_px": edge_px,
        "max_offset_px": max_offset, "truth_birth": truth_birth, "keys": keys, "frames": n,
        "vertex_error_mean_cm": round(100 * float(per_frame.mean()), 3),
        "vertex_error_mean_pct_height": pct(per_frame.mean()),
        "vertex_error_p95_pct_height": pct(np.percentile(err, 95)),
        "worst_frame_pct_height": pct(per_frame.max()),
        "first_tenth_pct_height": pct(per_frame[:tenth].mean()),
        "last_tenth_pct_height": pct(per_frame[-tenth:].mean()),
        "last_over_first": round(float(per_frame[-tenth:].mean() / per_frame[:tenth].mean()), 3),
        "jitter_mm_per_frame2": round(1000 * float(acc(tracked)), 3),
        "jitter_ratio_to_truth": round(float(acc(tracked) / acc(truth[:, index])), 3),
        "silhouette_error_median_pct": round(100 * float(np.median(sil)), 3),
        "em_s_per_frame": round(float(np.mean(em_s)), 4),
        "em_cpu_s_per_frame": round(float(np.mean(em_cpu)), 4),
        "flow_s_per_frame": round(float(np.mean(flow_s)), 4) if flow_s else 0.0,
        "flow_cpu_s_per_frame": round(float(np.mean(flow_cpu)), 4) if flow_cpu else 0.0,
        "anchor_rows_per_frame": int(np.mean(rows)) if rows else 0,
        # the targets against where the vertex's truth vertex projects, and the mesh's own
        # projection error at t-1 (the tracks start there): pixels, median over rows
        "target_error_px_median": round(float(np.median(np.concatenate(target_px))), 3) if target_px else None,
        "mesh_error_px_median": round(float(np.median(np.concatenate(mesh_px))), 3) if mesh_px else None,
        "track_age_median": float(np.median(np.concatenate(ages))) if ages else None,
        # rows whose point is this frame's match from the reference frame's key
        "key_match_fraction": round(float(np.mean(np.concatenate(by_key))), 3) if by_key else None,
        "per_frame_error_pct_height": [pct(x) for x in per_frame],
        # the split (diagnostics; % of height): |normal| and |tangential| parts of the error in
        # the truth vertex's local frame, and the drift since frame 0 (the error minus frame 0's,
        # kept in the local frame): frame 0's error is the reference's floor
        "huber_px": anchors_module.HUBER_PX, "track_config": config or {},
        "frame0_error_pct_height": pct(per_frame[0]),
        "normal_error_mean_pct_height": pct(normal_pf.mean()),
        "tangential_error_mean_pct_height": pct(tangent_pf.mean()),
        "drift_mean_pct_height": pct(drift_pf.mean()),
        "drift_tangential_mean_pct_height": pct(drift_t_pf.mean()),
        "drift_normal_mean_pct_height": pct(drift_n_pf.mean()),
        "drift_tangential_last_tenth_pct_height": pct(drift_t_pf[-tenth:].mean()),
        "drift_normal_last_tenth_pct_height": pct(drift_n_pf[-tenth:].mean()),
        # the drift (3D, tangential) of the vertices with anchor rows in that frame / with none,
        # frames 1.., and of the anchored ones by their number of rows (cameras): 1, 2, >= 3
        "drift_anchored_vertices_pct_height": pct(np.linalg.norm(drift, axis=2)[anchored_mask].mean())
        if anchored_mask.any() else None,
        "drift_unanchored_vertices_pct_height": pct(np.linalg.norm(drift, axis=2)[1:][~anchored_mask[1:]].mean())
        if anchored_mask.any() else None,
        "drift_tangential_anchored_pct_height": pct(np.linalg.norm(drift[:, :, :2], axis=2)[anchored_mask].mean())
        if anchored_mask.any() else None,
        "drift_tangential_unanchored_pct_height": pct(np.linalg.norm(drift[:, :, :2], axis=2)[1:][
            ~anchored_mask[1:]].mean()) if anchored_mask.any() else None,
        "drift_by_views_pct_height": [pct(np.linalg.norm(drift, axis=2)[sel].mean()) if sel.any() else None
                                      for sel in (views == 1, views == 2, views >= 3)],
        "vertices_by_views_fraction": [round(float(x.mean()), 3) for x in (views[1:] == 1, views[1:] == 2,
                                                                          views[1:] >= 3)],
        "per_frame_normal_pct_height": [pct(x) for x in normal_pf],
        "per_frame_tangential_pct_height": [pct(x) for x in tangent_pf],
        "per_frame_drift_tangential_pct_height": [pct(x) for x in drift_t_pf],
        "per_frame_drift_normal_pct_height": [pct(x) for x in drift_n_pf],
        # anchors: which vertices / patches get rows, the term's stiffness against the data's
        # (median over anchored vertices / patches of sum w * conf * huber over sum of data
        # posteriors * data_weight, last EM iteration), the Huber inliers, EM iterations
        "anchor_diagnostics": {k: (round(float(np.mean(v)), 4) if v else None) for k, v in diag.items()},
        "per_frame_anchored_vertex_fraction": [round(x, 3) for x in diag["anchored_vertex_fraction"]],
        # targets and the final mesh against the material point's projection (px, rows)
        "target_error_carried_px_median": _q(target_carried_px, 50),
        "target_error_carried_px_p90": _q(target_carried_px, 90),
        "mesh_error_carried_px_median": _q(mesh_carried_px, 50),  # the mesh at t-1 (where tracks start)
        "mesh_error_carried_px_p90": _q(mesh_carried_px, 90),
        "final_mesh_error_carried_px_median": _q(final_carried_px, 50),
        "final_mesh_error_carried_px_p90": _q(final_carried_px, 90),
        "subject_height_m": round(height, 4),
    }


def _q(parts: list, q: float) -> float | None:
    return round(float(np.percentile(np.concatenate(parts), q)), 3) if parts else None


def _flow_accuracy(root: Path, frames=(15, 25, 35, 50)) -> list[dict]:
    """The flow at the truth's visible vertices against their true projected motion, per method.

    ``bias`` is the magnitude-weighted mean error along the true motion, as a fraction of it
    (negative: the flow under-estimates the motion; it accumulates along point tracks).
    """
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.flow import vertex_flow
    from mvtrack.recon.scene import Scene

    scene = Scene.open(root / "scene")
    out = []
    for method, blank, edge_px in (("lk", True, 0.0), ("lk", True, 4.0), ("lk", False, 0.0),
                                   ("dis", True, 0.0), ("dis", True, 4.0)):
        err, along, mag, secs = [], [], [], []
        for t in frames:
            if t + 1 >= scene.n_frames:
                continue
            v0, f = (np.asarray(a) for a in scene.gt_mesh(t))
            v0, f = v0.astype(float), f.astype(np.int64)
            v1 = np.asarray(scene.gt_mesh(t + 1)[0], float)
            cams = scene.cameras
            ims = [[scene.frame(c.name, k) for c in cams] for k in (t, t + 1)]
            masks = [[scene.gt_mask(c.name, k) for c in cams] for k in (t, t + 1)] if blank else [None, None]
            t0 = time.process_time()
            fl = vertex_flow(cams, ims[0], ims[1], v0, f, normals=vertex_normals(v0, f),
                             masks0=masks[0], masks1=masks[1], method=method, edge_px=edge_px)
            secs.append(time.process_time() - t0)
            true = np.concatenate([cams[c].project(v1[fl.vertex[fl.camera == c]])
                                   - cams[c].project(v0[fl.vertex[fl.camera == c]]) for c in range(len(cams))])
            e = fl.flow - true
            m = np.linalg.norm(true, axis=1)
            err.append(np.linalg.norm(e, axis=1))
            along.append(np.sum(e * true, axis=1) / np.maximum(m, 1e-12))
            mag.append(m)
        err, along, mag = (np.concatenate(x) for x in (err, along, mag))
        out.append({"method": method, "background_blanked": blank, "edge_px": edge_px, "rows": int(len(err)),
                    "median_error_px": round(float(np.median(err)), 3),
                    "p90_error_px": round(float(np.percentile(err, 90)), 3),
                    "bias_along_motion": round(float(along.sum() / mag.sum()), 3),
                    "cpu_s_per_frame": round(float(np.mean(secs)), 3)})
    return out


def _track_accuracy(root: Path, variants=((1, 0.0), (8, 0.0), (8, 4.0), (30, 4.0))) -> list[dict]:
    """Point tracks carried along the truth mesh (its visible vertices, every frame), against
    where their truth vertex projects: the 2D error of the targets the tracker would get.

    Per (``max_age``, ``edge_px``): median and p90 error of the live tracks (pixels), and the
    ``lag``: the mean error along each track's net motion since it started, as a fraction of
    that motion (for tracks that moved more than 2 px; negative: the track lags).
    ``max_age`` 1 is frame-to-frame chaining.
    """
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.flow import PointTracks
    from mvtrack.recon.scene import Scene

    scene = Scene.open(root / "scene")
    cams = scene.cameras
    n = scene.n_frames
    truth = [np.asarray(scene.gt_mesh(t)[0], float) for t in range(n)]
    faces = np.asarray(scene.gt_mesh(0)[1], np.int64)
    frames = [[scene.frame(c.name, t) for c in cams] for t in range(n)]
    masks = [[scene.gt_mask(c.name, t) for c in cams] for t in range(n)]
    out = []
    for max_age, edge_px in variants:
        tracks = PointTracks(len(cams), len(truth[0]), max_age=max_age)
        start = np.full((len(cams), len(truth[0]), 2), np.nan)
        err, along, net, secs = [], [], [], []
        for t in range(1, n):
            c0 = time.process_time()
            tracks.step(cams, frames[t - 1], frames[t], truth[t - 1], faces,
                         normals=vertex_normals(truth[t - 1], faces), masks0=masks[t - 1],
                         masks1=masks[t], edge_px=edge_px)
            secs.append(time.process_time() - c0)
            fresh = tracks.age == 1
            for c, cam in enumerate(cams):
                start[c, fresh[c]] = cam.project(truth[t - 1][fresh[c]])
            live = np.argwhere(tracks.age > 0)
            for c, cam in enumerate(cams):
                vi = live[live[:, 0] == c, 1]
                true = cam.project(truth[t][vi])
                e = tracks.points[c, vi] - true
                m = true - start[c, vi]
                err.append(np.linalg.norm(e, axis=1))
                big = np.linalg.norm(m, axis=1) > 2.0
                along.append(np.sum(e[big] * m[big], axis=1))
                net.append(np.sum(m[big] ** 2, axis=1))
        err, along, net = (np.concatenate(x) for x in (err, along, net))
        out.append({"max_age": max_age, "edge_px": edge_px, "track_rows": int(len(err)),
                    "median_error_px": round(float(np.median(err)), 3),
                    "p90_error_px": round(float(np.percentile(err, 90)), 3),
                    "lag_along_net_motion": round(float(along.sum() / net.sum()), 3),
                    "cpu_s_per_frame": round(float(np.mean(secs)), 3)})
    return out


def _key_accuracy(root: Path, n_frames: int | None = None, edge_px: float = 4.0, max_age: int = 8) -> dict:
    """Keyed point tracks (``PointTracks.set_keys`` on the truth mesh at frame 0) carried along
    the truth, against where their truth vertex projects: how right keyed targets are when
    the mesh is right. Rows matched from the key this frame and rows followed from a template
    (the key match failed) apart; per tenth of the sequence; the share of the (camera, vertex)
    pairs seen at t-1 that get a row."""
    from mvtrack.geometry import vertex_normals
    from mvtrack.recon.flow import PointTracks, visible_vertices
    from mvtrack.recon.scene import Scene

    scene = Scene.open(root / "scene")
    cams = scene.cameras
    n = scene.n_frames if n_frames is None else min(n_frames, scene.n_frames)
    truth = [np.asarray(scene.gt_mesh(t)[0], float) for t in range(n)]
    faces = np.asarray(scene.gt_mesh(0)[1], np.int64)
    frame = lambda t: [scene.frame(c.name, t) for c in cams]  # noqa: E731
    mask = lambda t: [scene.gt_mask(c.name, t) for c in cams]  # noqa: E731
    tracks = PointTracks(len(cams), len(truth[0]), max_age=max_age)
    im0, m0 = frame(0), mask(0)
    tracks.set_keys(cams, im0, truth[0], faces, normals=vertex_normals(truth[0], faces), masks=m0,
                    edge_px=edge_px)
    err, keyed, when, share, secs = [], [], [], [], []
    for t in range(1, n):
        im1, m1 = frame(t), mask(t)
        nrm = vertex_normals(truth[t - 1], faces)
        c0 = time.process_time()
        fl = tracks.step(cams, im0, im1, truth[t - 1], faces, normals=nrm, masks0=m0, masks1=m1, edge_px=edge_px)
        secs.append(time.process_time() - c0)
        seen = sum(int(visible_vertices(c, truth[t - 1], faces, normals=nrm, edge_px=edge_px).sum()) for c in cams)
        share.append(len(fl) / max(seen, 1))
        for c, cam in enumerate(cams):
            r = fl.camera == c
            err.append(np.linalg.norm(fl.pixel[r] + fl.flow[r] - cam.project(truth[t][fl.vertex[r]]), axis=1))
            keyed.append(tracks.template_age[c, fl.vertex[r]] == 0)
            when.append(np.full(int(r.sum()), t))
        im0, m0 = im1, m1
    err, keyed, when = (np.concatenate(x) for x in (err, keyed, when))
    tenth = np.minimum((10 * (when - 1)) // max(n - 1, 1), 9)
    q = lambda x, p: round(float(np.percentile(x, p)), 3) if len(x) else None  # noqa: E731
    return {"edge_px": edge_px, "max_age": max_age, "rows": int(len(err)),
            "median_error_px": q(err, 50), "p90_error_px": q(err, 90),
            "key_match_fraction": round(float(keyed.mean()), 3),
            "key_matched_median_px": q(err[keyed], 50), "key_matched_p90_px": q(err[keyed], 90),
            "followed_median_px": q(err[~keyed], 50), "followed_p90_px": q(err[~keyed], 90),
            "rows_per_seen_pair": round(float(np.mean(share)), 3),
            "rows_per_seen_pair_first_last_tenth": [round(float(np.mean(share[:max(1, len(share) // 10)])), 3),
                                                    round(float(np.mean(share[-max(1, len(share) // 10):])), 3)],
            "median_px_per_tenth": [q(err[tenth == k], 50) for k in range(10)],
            "p90_px_per_tenth": [q(err[tenth == k], 90) for k in range(10)],
            "cpu_s_per_frame": round(float(np.mean(secs)), 3)}


def _headline(rows: list[dict], frames: int, what: str = "dancer") -> dict:
    from bench.common import headline

    def row(r: dict, name: str) -> dict:
        return {"method": name, "value": r["vertex_error_mean_pct_height"],
                "s_per_frame": round(r["em_s_per_frame"] + r["flow_s_per_frame"], 3),
                "frames": f"0-{frames - 1}"}

    ours = [row(r, f"ours, appearance_weight {r['appearance_weight']:g}"
                   + ({"vertex": " (truth targets)", "carried": " (truth material-point targets)"}
                      .get(r["oracle_targets"], "") if r["oracle_targets"] else "")
                   + (", keyed tracks" if r["keys"] and r["appearance_weight"] > 0 else "")
                   + (", synthesized-flow targets" if r.get("synth_targets") and r["appearance_weight"] > 0
                      else ""))
            for r in rows]
    return headline(f"{what}, exact silhouettes, {frames} frames, EM with and without flow anchors",
                    "mean vertex error, % of height", ours)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--cameras", type=int, default=8)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--weights", default="0,1,3")
    ap.add_argument("--method", default="lk", help="flow: lk or dis")
    ap.add_argument("--no-blank", action="store_true", help="keep the background in the flow")
    ap.add_argument("--oracle", action="store_true",
                    help="add a row whose targets are the truth's projections (the flow's ceiling)")
    ap.add_argument("--oracle-weights", help="comma-separated weights of oracle rows (default 10 with --oracle)")
    ap.add_argument("--oracle-kind", default="vertex",
                    help="oracle targets, comma-separated: vertex (the nearest truth vertex's projection), "
                         "carried (the vertex's frame-0 material point's: its frame-0 offset kept, only "
                         "the drift is corrected)")
    ap.add_argument("--huber-px", type=float, help="diagnostic: the anchors' Huber threshold (default track.anchors')")
    ap.add_argument("--config", help="diagnostic: TrackConfig overrides, key=value,... (e.g. convergence=0.02)")
    ap.add_argument("--no-tracks", action="store_true",
                    help="measure the flow at the previous mesh's projections (relative anchors)")
    ap.add_argument("--jobs", type=int, default=1, help="variants tracked in parallel processes")
    ap.add_argument("--max-age", type=int, default=8,
                    help="frames a point track's template is used for (1: frame-to-frame flow)")
    ap.add_argument("--edge-px", type=float, default=4.0,
                    help="leave out vertices within this many pixels of a farther surface")
    ap.add_argument("--max-offset", type=float, default=4.0,
                    help="pixels a track may be from its vertex's projection before it ends")
    ap.add_argument("--truth-birth", action="store_true",
                    help="diagnostic: tracks start at the truth vertices' projections (measured flow)")
    ap.add_argument("--format", default="mp4", choices=("mp4", "png"),
                    help="the scene's colour frames: mp4 video (the default) or lossless PNG")
    ap.add_argument("--keys", action="store_true",
                    help="key the point tracks to frame 0 (recon.flow.PointTracks.set_keys)")
    ap.add_argument("--synth", action="store_true",
                    help="targets by analysis by synthesis (recon.synthflow): DIS flow from the "
                         "previous mesh textured from frame 0 to frame t")
    ap.add_argument("--sigma", type=float, default=3.0, help="--synth: local normalisation window, px")
    ap.add_argument("--same-camera", action="store_true",
                    help="--synth: texture each camera's render from its own frame-0 image where it saw the surface")
    ap.add_argument("--synth-passes", type=int, default=1,
                    help="--synth: EM runs per frame, each with targets re-synthesized at the last result")
    ap.add_argument("--max-fb-error", type=float, default=2.0,
                    help="--synth: rows with a larger forward-backward error (px) are dropped")
    ap.add_argument("--scene", help="an existing scene directory (with --run) instead of rendering")
    ap.add_argument("--run", help="its recon run directory (exact-silhouette recon)")
    ap.add_argument("--key-accuracy", action="store_true",
                    help="add keyed_track_accuracy_on_truth: keyed tracks along the truth mesh")
    ap.add_argument("--no-accuracy", action="store_true",
                    help="skip flow_accuracy_on_truth and track_accuracy_on_truth")
    ap.add_argument("--work", help="directory for the scene and recon (kept, reused)")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    size = tuple(int(x) for x in args.size.split("x"))
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench_appearance_"))
    try:
        if args.scene:
            root = _linked(work, Path(args.scene), Path(args.run))
        else:
            root = _scene(work, args.frames, args.cameras, size, args.format)
        if not set(args.oracle_kind.split(",")) <= {"vertex", "carried"}:
            ap.error(f"--oracle-kind: expected vertex and/or carried, got {args.oracle_kind!r}")
        config = {}
        for item in (args.config.split(",") if args.config else []):
            key, value = item.split("=")
            config[key] = int(value) if key in ("max_iters", "max_candidates", "patch_size") else float(value)
        common = dict(method=args.method, blank=not args.no_blank, tracks=not args.no_tracks,
                      max_age=args.max_age, edge_px=args.edge_px, max_offset=args.max_offset,
                      truth_birth=args.truth_birth, keys=args.keys, n_frames=args.frames,
                      huber_px=args.huber_px, config=config, synth=args.synth, sigma=args.sigma,
                      max_fb_error=args.max_fb_error, synth_passes=args.synth_passes,
                      same_camera=args.same_camera)
        jobs = [dict(root=root, weight=float(w), oracle=False, **common) for w in args.weights.split(",") if w]
        oracle_weights = args.oracle_weights or ("10" if args.oracle else "")
        jobs += [dict(root=root, weight=float(w), oracle=kind, **common)
                 for kind in args.oracle_kind.split(",") for w in oracle_weights.split(",") if w]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            rows = list(pool.map(_track_job, jobs))
        flow_acc = [] if args.no_accuracy else _flow_accuracy(root)
        track_acc = [] if args.no_accuracy else _track_accuracy(root)
        key_acc = _key_accuracy(root, args.frames, args.edge_px, args.max_age) if args.key_accuracy else None
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    from bench.common import code_version

    what = (f"{args.scene} (recon {args.run}), first {args.frames} frames" if args.scene else
            f"dancer, {args.cameras} cameras {size[0]}x{size[1]}, {args.frames} frames")
    result = {"setup": f"{what}, "
                       f"exact silhouettes (given masks), reference = frame 0 hull decimated to 5k, "
                       f"EM only (no surface detail, no refinement), flow {args.method}"
                       f"{'' if args.no_blank else ', background blanked'}"
                       f"{', relative (no point tracks)' if args.no_tracks else ', point tracks'}"
                       f" (template for {args.max_age} frames, edge_px {args.edge_px:g})"
                       f"{', keyed to frame 0' if args.keys else ''}"
                       f"{f', synthesized-flow targets (sigma {args.sigma:g} px)' if args.synth else ''}"
                       f", frames {args.format}"
                       f"; {args.jobs} variant(s) at a time (wall seconds shared, CPU seconds not)",
              "headline": _headline(rows, args.frames, Path(args.scene).name if args.scene else "dancer"),
              "results": rows,
              "flow_accuracy_on_truth": flow_acc, "track_accuracy_on_truth": track_acc,
              "keyed_track_accuracy_on_truth": key_acc,
              "command": {"script": "bench_appearance.py", "args": sys.argv[1:]},
              "git": code_version()}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


def _track_job(job: dict) -> dict:
    return _track(**job)


if __name__ == "__main__":
    main()
