"""The terminal summary of a pipeline run: seconds per frame per stage, errors, flagged frames."""

from __future__ import annotations

from mvtrack.cmd_eval import format_summary

__all__ = ["auto_summary", "pipeline_summary", "stage_timings"]


def stage_timings(out: dict) -> dict[str, dict]:
    """Per stage: frames computed in this run, seconds per frame, wall seconds."""
    rows: dict[str, dict] = {}
    rec = out.get("recon")
    if rec:
        done = [r for r in rec["frames"].values() if r.get("status") == "done" and "seconds" in r]
        rows["recon"] = {"frames": len(done),
                         "s_per_frame": sum(sum(r["seconds"].values()) for r in done) / len(done) if done else None}
    trk = out.get("track")
    if trk:
        done = [r for r in trk["frames"].values() if r.get("status") not in ("skipped",) and "seconds" in r]
        spf = sum(r["seconds"] for r in done) / len(done) if done else None
        rows["track"] = {"frames": len(done), "s_per_frame": spf}
    ev = out.get("eval")
    if ev:
        n = ev.get("n_frames") or 0
        rows["eval"] = {"frames": n, "s_per_frame": out["seconds"].get("eval", 0) / n if n else None}
    for stage, row in rows.items():
        row["wall_s"] = out["seconds"].get(stage)
    return rows


def auto_summary(chosen: dict) -> list[str]:
    """One line per data-chosen option: ``carving.floor_z = 0.0 (why)``; user-set ones left out."""
    return [f"  {name} = {rec['value']!r} ({rec['reason']})" for name, rec in chosen.items()
            if rec["reason"] != "set by the user"]


def pipeline_summary(out: dict) -> str:
    lines = []
    if out.get("auto"):
        chosen = auto_summary(out["auto"])
        if chosen:
            lines += ["chosen from the data (set them in a config file or by flag to override):", *chosen]
    lines += ["", f"{'stage':<8}{'frames':>8}{'s/frame':>10}{'wall s':>10}   (frames computed in this run)"]
    for stage, row in stage_timings(out).items():
        spf = "-" if row["s_per_frame"] is None else f"{row['s_per_frame']:.3f}"
        wall = "-" if row["wall_s"] is None else f"{row['wall_s']:.1f}"
        lines.append(f"{stage:<8}{row['frames']:>8}{spf:>10}{wall:>10}")
    flagged = []
    if out.get("recon"):
        flagged += [f"{k} recon:{r['status']}" for k, r in out["recon"]["frames"].items() if r.get("status") == "empty"]
    if out.get("track"):
        flagged += [f"{k} track:{r['status']}" for k, r in out["track"]["frames"].items()
                    if r.get("status") in ("no_data", "diverged")]
    if flagged:
        more = " ..." if len(flagged) > 10 else ""
        lines.append(f"flagged frames ({len(flagged)}): " + ", ".join(flagged[:10]) + more)
    if out.get("eval"):
        lines += ["", format_summary(out["eval"])]
    return "\n".join(lines)
