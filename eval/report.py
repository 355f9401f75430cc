"""``report.html``: one self-contained page (inline CSS, relative links, no network) that shows
the figures, the contact sheet and the overlay videos, and links every output file."""

from __future__ import annotations

import html
from pathlib import Path

from mvtrack.recon.fileio import atomic_path

__all__ = ["write_report"]

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:0;
  background:#f4f5f7;color:#1d2330}
header{background:#1d2330;color:#fff;padding:18px 32px}
header h1{margin:0;font-size:22px} header p{margin:4px 0 0;color:#b8c0d0;font-size:13px}
header code{background:#2e3648;color:#e8ecf4}
main{padding:16px 32px;max-width:1400px}
section{background:#fff;border-radius:8px;padding:16px 20px;margin:16px 0;
  box-shadow:0 1px 3px rgba(0,0,0,.08)}
h2{font-size:17px;margin:0 0 10px}
.cards{display:flex;flex-wrap:wrap;gap:12px}
.card{flex:1 1 180px;background:#f4f5f7;border-radius:6px;padding:10px 14px}
.card .v{font-size:24px;font-weight:600} .card .k{font-size:12px;color:#5a6478}
.good{color:#17803d} .bad{color:#b42318}
.note{font-size:13px;color:#5a6478}
table{border-collapse:collapse;font-size:13px}
th,td{padding:4px 10px;text-align:right;border-bottom:1px solid #e3e6ec}
th{background:#f4f5f7} td:first-child,th:first-child{text-align:left}
img.fig{max-width:100%;border:1px solid #e3e6ec}
.legend span{display:inline-block;width:14px;height:14px;vertical-align:middle;
  margin:0 4px 0 14px;border-radius:3px}
.videos{display:flex;flex-wrap:wrap;gap:12px} .videos figure{margin:0;flex:0 1 420px}
.videos video{width:100%;background:#000} figcaption{font-size:12px;color:#5a6478}
code{background:#f4f5f7;padding:1px 4px;border-radius:3px}
"""


def _pct(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{100.0 * x:.{digits}f}%"


def _cm(x: float | None) -> str:
    return "–" if x is None else f"{100.0 * x:.2f} cm"


def _card(value: str, key: str, cls: str = "") -> str:
    v, k = html.escape(value), html.escape(key)
    return f'<div class="card"><div class="v {cls}">{v}</div><div class="k">{k}</div></div>'


def _figure(rel: str, alt: str) -> str:
    """A clickable image (opens the full-size PNG)."""
    r, a = html.escape(rel), html.escape(alt)
    return f"<a href='{r}'><img class='fig' src='{r}' alt='{a}'></a>"


def _swatch(rgb: tuple[int, int, int], text: str) -> str:
    return f"<span style='background:{_rgb(rgb)}'></span>{html.escape(text)}"


def _link(rel: str, text: str | None = None) -> str:
    return f'<a href="{html.escape(rel)}">{html.escape(text or rel)}</a>'


def _rgb(c: tuple[int, int, int]) -> str:
    return f"rgb({c[0]},{c[1]},{c[2]})"


def write_report(
    path: str | Path,
    metrics: dict,
    *,
    figures: dict[str, str],
    contact_sheet: str | None,
    videos: dict[str, dict[str, str]],
    files: dict[str, str],
    colours: dict[str, tuple[int, int, int]],
) -> None:
    """Write the HTML report.

    Parameters
    ----------
    path : str or Path
        ``report.html`` (every other path is relative to its folder).
    metrics : dict
        The content of ``metrics.json``.
    figures : dict
        Caption -> relative PNG path.
    contact_sheet : str or None
        Relative PNG path.
    videos : dict
        Camera -> {format: relative path}.
    files : dict
        Label -> relative path of the data files (CSV, JSON).
    colours : dict
        ``false_positive``, ``false_negative``, ``outline``, ``wireframe`` -> RGB, for the legend.
    """
    sil = metrics["silhouette"]
    gt = metrics.get("ground_truth")
    pkey = f"p{metrics['config']['percentile']:g}"
    err = sil["error"]
    worst = sil.get("worst")
    title = f"mvtrack evaluation — {metrics['what']}"
    sub = (
        f"run <code>{html.escape(str(metrics['run']))}</code> · scene "
        f"<code>{html.escape(str(metrics['scene']))}</code> · {metrics['n_frames']} frames "
        f"({metrics['frames'][0]}–{metrics['frames'][-1]}) · {len(metrics['cameras'])} cameras · "
        f"input silhouettes: {html.escape(metrics['mask_source'])}"
    )
    cards = [
        _card(_pct(err["mean"]), "mean silhouette error"),
        _card(_pct(err["median"]), "median silhouette error"),
        _card(_pct(err[pkey]), f"{pkey} silhouette error"),
        _card(_pct(sil["iou"]["mean"], 1), "mean IoU"),
    ]
    if worst:
        cards.append(_card(_pct(worst["error"]), f"worst: frame {worst['frame']}, {worst['camera']}"))
    if gt:
        ve = gt.get("vertex_error_m")
        if ve:
            frac = gt["vertex_error_frac_height"]["mean"]
            cards.append(
                _card(
                    f"{_cm(ve['mean'])} ({_pct(frac)} of height)",
                    "mean vertex error",
                    "good" if frac is not None and frac <= 0.01 else "bad",
                )
            )
        sd = gt["surface_distance_m"]
        cards.append(_card(_cm(sd["mean"]), "mean surface distance (symmetric)"))
        if gt.get("jitter"):
            j = gt["jitter"]
            cards.append(
                _card(
                    f"{1000 * j['excess_mean']:.2f} mm/frame²",
                    f"excess acceleration (truth {1000 * j['truth_mean']:.2f})",
                )
            )
    flagged = metrics.get("flagged_frames") or []
    if flagged:
        cards.append(_card(str(len(flagged)), "flagged frames (see below)", "bad"))
    corr = html.escape(str(gt["correspondence"]) if gt else "no ground truth")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<header><h1>{html.escape(title)}</h1><p>{sub}</p></header><main>",
        f"<section><h2>Summary</h2><div class='cards'>{''.join(cards)}</div>",
        "<p class='note'>Silhouette error = |rendered XOR input| / |input| per camera and frame "
        "(the paper's Fig. 7/8 measure; it reports about 5% after refinement). Vertex error: "
        "each evaluated vertex against the same vertex of the ground truth "
        f"(correspondence: {corr}).</p></section>",
    ]
    for caption, rel in figures.items():
        parts.append(f"<section><h2>{html.escape(caption)}</h2>{_figure(rel, caption)}</section>")
    if flagged:
        rows = "".join(f"<tr><td>{r['frame']}</td><td>{html.escape(r['stage'])}</td><td>{html.escape(r['status'])}"
                       f"</td><td>{html.escape(str(r['reason']))}</td></tr>" for r in flagged)
        parts.append("<section><h2>Flagged frames</h2><p>Frames a stage could not process normally; tracking "
                     "held the last good pose through them.</p><table><tr><th>frame</th><th>stage</th><th>status"
                     f"</th><th>reason</th></tr>{rows}</table></section>")
    rows = "".join(
        f"<tr><td>{html.escape(cam)}</td><td>{_pct(s['mean'])}</td><td>{_pct(s['median'])}</td>"
        f"<td>{_pct(s[pkey])}</td><td>{_pct(s['max'])}</td><td>{s['n_undefined']}</td></tr>"
        for cam, s in sil["per_camera"].items()
    )
    parts.append(
        "<section><h2>Per camera</h2><table><tr><th>camera</th><th>mean</th><th>median</th>"
        f"<th>{pkey}</th><th>max</th><th>empty input</th></tr>{rows}</table></section>"
    )
    legend = (
        "<p class='legend'>"
        + _swatch(colours["false_positive"], "false positive (rendered, not seen)")
        + _swatch(colours["false_negative"], "false negative (seen, not rendered)")
        + _swatch(colours["outline"], "rendered outline")
        + _swatch(colours["wireframe"], "visible mesh edges")
        + "</p>"
    )
    if contact_sheet:
        parts.append(f"<section><h2>Contact sheet</h2>{legend}{_figure(contact_sheet, 'contact sheet')}</section>")
    if videos:
        figs = []
        for cam, by_fmt in videos.items():
            player = ""
            if "webm" in by_fmt:
                src = html.escape(by_fmt["webm"])
                player = f"<video controls loop muted preload='metadata' src='{src}'></video>"
            links = " · ".join(_link(rel, fmt) for fmt, rel in by_fmt.items())
            figs.append(f"<figure>{player}<figcaption>{html.escape(cam)}: {links}</figcaption></figure>")
        parts.append(
            f"<section><h2>Overlay videos</h2>{'' if contact_sheet else legend}"
            "<p class='note'>The .webm files play here; the .mp4 files "
            "(MPEG-4 part 2) play in VLC or ffplay.</p>"
            f"<div class='videos'>{''.join(figs)}</div></section>"
        )
    links = "".join(f"<li>{_link(rel, label)}</li>" for label, rel in files.items())
    parts.append(f"<section><h2>Files</h2><ul>{links}</ul></section></main></body></html>\n")
    with atomic_path(path) as tmp:
        tmp.write_text("".join(parts), encoding="utf-8")
