"""Headline records of the benches whose JSON has no ``"headline"`` key, read from the JSON's own
numbers (nothing typed in here). One function per bench name; ``bench/run_all.py`` calls
``HEADLINES[name](result)`` and falls back to "no headline" when a name is missing or its keys
changed. A new bench adds a ``"headline"`` key (``bench.common.headline``) instead.
"""

from __future__ import annotations

from bench.common import headline


def _track(d: dict) -> dict:
    """bench_track's own row (its peers moved to bench_track_peers, which has a headline key)."""
    rows = [{"method": "ours", "value": d["ours"]["mean_error_pct_height"],
             "s_per_frame": d["ours"]["cpu_seconds_per_frame"], "frames": f"0-{d['frames'] - 1}"}]
    return headline(f"tracking truth-sampled points with normals, dancer ({d['points_per_frame']} points); "
                    "CPU s/frame; peers: bench_track_peers", "mean vertex error, % of height", rows)


def _recon(d: dict) -> dict:
    r = next(r for r in d["results"] if r["resolution"] == 128 and r["volume"] == "scene")
    return headline(f"{d['setup']}; 128 voxels", "IoU of the hull with the truth (voxels)",
                    [{"method": "ours", "value": r["iou_mesh"], "s_per_frame": r["ours_s"]},
                     {"method": "Open3D carve_silhouette", "value": r["iou_open3d"], "s_per_frame": r["open3d_s"]}])


def _studio(d: dict) -> dict:
    cpu = d.get("cpu_s_per_frame")  # CPU seconds when recorded (the machine is shared), else in-worker wall
    spf = sum((cpu or d["s_per_frame"]).values())
    em = d["em_only_no_surface_detail"]["tracked_vs_our_silhouettes"]["mean_pct"]
    ctl = [{"method": "hulls", "value": d["hull_vs_our_silhouettes"]["mean_pct"]},
           {"method": "EM meshes (no surface detail)", "value": em},
           {"method": "reference left unmoved", "value": d["unmoved_reference_vs_our_silhouettes"]["mean_pct"]}]
    if "unmoved_reference_with_detail_vs_our_silhouettes" in d:
        ctl.append({"method": "reference unmoved + surface detail",
                    "value": d["unmoved_reference_with_detail_vs_our_silhouettes"]["mean_pct"]})
    tracked = d["tracked_vs_our_silhouettes"]
    every = d.get("every", 1)
    frames = f"0-{d['frames'] - 1}" if every == 1 else f"every {every}th of 426, from 0"
    return headline(f"real 4-camera studio video, {d['frames']} frames{'; CPU s/frame' if cpu else ''}",
                    "mean silhouette error vs our silhouettes, %",
                    [{"method": f"ours (drift {tracked['slope_pct_per_100_frames']:+.3f}% per 100 frames; "
                                "issue 17 target <= +0.1)",
                      "value": tracked["mean_pct"], "s_per_frame": round(spf, 3), "frames": frames}], ctl)


def _crane(d: dict) -> dict:
    rows = [{"method": f"ours, {r['scene']}", "value": r["vertex_error_mean_pct_height"],
             "s_per_frame": round(r["recon_s_per_frame"] + r["track_s_per_frame"] + r["eval_s_per_frame"], 3),
             "frames": f"{r['frames']} frames"} for r in d["results"]]
    return headline(d["setup"].split(";")[0], "mean vertex error, % of height", rows)


def _dino(d: dict) -> dict:
    rows = [{"method": f"ours, {k}", "value": v["coverage_min_pct"], "s_per_frame": v.get("recon_s")}
            for k, v in d["reference_silhouettes"].items() if isinstance(v, dict) and "coverage_min_pct" in v]
    return headline("Middlebury dino, 16 views, reference silhouettes", "worst camera's silhouette coverage, %", rows)


def _synth(d: dict) -> dict:
    rows = [{"method": f"ours, {v['variant']}", "value": v["total_s"], "frames": d["frames"],
             "s_per_frame": round(v["total_s"] / d["frames"], 3)} for v in d["variants"]]
    return headline(f"rendering {d['scene']}, {d['cameras']} cameras {d['resolution']}", "total seconds", rows)


def _long(d: dict) -> dict:
    return headline(f"{d['frames']} frames, {d['cameras']} cameras {d['image']}, grid {d['grid']}",
                    "memory growth, MB per 100 frames",
                    [{"method": "ours", "value": d["rss_slope_mb_per_100_frames"],
                      "s_per_frame": round(d["recon_s_per_frame"] + d["track_s_per_frame"], 3)}])


def _realmotion(d: dict) -> dict:
    """bench_realmotion's single runs (crane, dancer): one row per variant, worst frame, flags
    and jitter beside."""
    rows = [{"method": f"ours, {name} (worst frame {v['worst_frame_pct_height']}%, {v['flagged_frames']} flagged, "
                       f"jitter {v['jitter_ratio_to_truth']}x truth)",
             "value": v["vertex_error_mean_pct_height"],
             "s_per_frame": v["track_s_per_frame"], "frames": f"{v['frames']} from frame 0"}
            for name, v in d["variants"].items()]
    stem = d["source"].rsplit("/", 1)[-1].removesuffix(".npz")
    kind = "real captured motion" if d["source"].endswith(".npz") else "synthetic scene"
    return headline(f"{stem} ({kind}) rendered, {d['cameras']}, {d['degrade']}, "
                    f"{d['segmentation']} silhouettes", "mean vertex error, % of height", rows)


def _realmotion_sequence(d: dict) -> dict:
    """bench_realmotion on a whole sequence, one segmentation: a row per variant, and the
    ``default`` row of every earlier commit the JSON keeps (before/after)."""
    def row(v: dict, name: str, commit) -> dict:
        sil = v.get("silhouette_error_output_median_pct")
        if "tracked_at" in v:  # a --resmooth row: tracked at one commit, smoothed at another
            commit = f"{v['tracked_at']} tracked, {commit} smoothed"
        return {"method": f"ours, {name} @{commit} (worst frame {v['worst_frame_pct_height']}%, "
                          f"{v['flagged_frames']} flagged, jitter {v['jitter_ratio_to_truth']}x"
                          + (f", sil. {sil}%" if sil is not None else "")
                          + f", track {v['track_cpu_s_per_frame']} CPU s/frame)",
                "value": v["vertex_error_mean_pct_height"], "s_per_frame": v["track_s_per_frame"],
                "frames": f"{v['frames']} from frame 0"}

    def commit(r: dict):
        c = r.get("code")
        return c.get("product_commit", c["commit"]) + ("+" if c.get("dirty") else "") if isinstance(c, dict) else c

    rows = [row(v, name, commit(d)) for name, v in d["variants"].items()]
    rows += [row(e["variants"]["default"], "default", commit(e)) for e in reversed(d.get("earlier", []))
             if "default" in e["variants"]]
    stem = d["source"].rsplit("/", 1)[-1].removesuffix(".npz")
    kind = "real captured motion" if d["source"].endswith(".npz") else "synthetic scene"
    return headline(f"{stem} ({kind}) rendered, {d['cameras']}, {d['degrade']}, "
                    f"{d['segmentation']} silhouettes; track wall s/frame", "mean vertex error, % of height", rows)


HEADLINES = {"bench_track": _track, "bench_recon": _recon,
             "bench_realdata_studio": _studio, "bench_realdata_crane": _crane, "bench_realdata_dino": _dino,
             "bench_synth": _synth, "bench_long": _long,
             **{f"bench_realmotion_crane_{s}": _realmotion
                for s in ("coarse_every_frame", "before", "final", "ablation", "smoothing")},
             "bench_realmotion_dancer_smoothing": _realmotion,
             **{f"bench_realmotion_{s}_{g}": _realmotion_sequence
                for s in ("crane", "pdance", "horse", "dancer") for g in ("given", "plate")}}
