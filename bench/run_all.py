"""Run every ``bench/bench_*.py``, keep their JSON, and regenerate docs/benchmarks.md.

Each bench script prints one JSON object on stdout (its last line(s)); this runner stores it
in ``bench/out/<name>.json`` with the commit it ran at (``"git"``) and the arguments it ran with
(``"command"``), and renders docs/benchmarks.md from every ``bench/out/*.json`` (any bench, ours
or not): a headline table, one row per bench (its ``"headline"`` record, ``bench/common.py``, or
one read by ``bench/headlines.py``), the plots, then every JSON as tables (lists of flat dicts
become tables, nested dicts sections, scalars key/value rows), each with the command that
re-measures it (``remeasure_hint``).

A script runs with ``DEFAULT_ARGS[name]`` (none for most: their own defaults) unless arguments
follow ``--``, which replace them (use them with ``--only``). ``<name>`` is the script's name,
or the stem of its ``--out`` when that is in bench/out (``bench_realmotion ... --out
bench/out/bench_realmotion_dancer_given.json`` is stored there). ``--realdata ROOT`` gives the
real-data benches ROOT/<set> (default: their own, ../shared/realdata/<set>).

Usage: ``python bench/run_all.py [--only bench_track] [--realdata ../shared/realdata] [--render-only]
[-- ARGS]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out"
DOC = ROOT / "docs" / "benchmarks.md"
sys.path.insert(0, str(ROOT))

from bench.common import code_version  # noqa: E402
from bench.headlines import HEADLINES  # noqa: E402

# --realdata ROOT: each real-data bench gets ROOT/<its set> as its first argument
REALDATA_SETS = {"bench_realdata_studio": "uu-sitting-person", "bench_realdata_dino": "middlebury-dino-sparse-ring",
                 "bench_realdata_crane": "vlasic-crane"}

# what `make bench` adds to the scripts' own defaults: bench_realmotion's default row only, and
# the bench/out JSON (and plot) the docs cite for the built-in dancer, 60 frames (the default
# scene of bench_realmotion, bench_temporal, bench_both_ways and bench_error_modes; the last three reuse its --work)
DEFAULT_ARGS = {
    "bench_realmotion": ["--variants", "default", "--out", "bench/out/bench_realmotion_dancer_given.json",
                         "--plot", "bench/out/bench_realmotion_dancer_given.png"],
    "bench_temporal": ["--out", "bench/out/bench_temporal_dancer.json"],
    "bench_both_ways": ["--out", "bench/out/bench_both_ways_dancer.json"],
    "bench_error_modes": ["--out", "bench/out/bench_error_modes_dancer_given.json",
                          "--plot", "bench/out/bench_error_modes_dancer_given.png"],
}

INTRO = """# Benchmarks

Rendered by `bench/run_all.py` from the JSON files in `bench/out/` (do not edit by hand:
`python bench/run_all.py --render-only` re-renders, `--only NAME` re-measures one bench, `make
bench` all of them). Each JSON records the commit it was measured at (`git.commit`, with the
files that differed from it); the headline table says which, so numbers from different
commits are never presented as one run. Peers run on the same data in the same process run as
ours; "controls" are what our result must beat to mean anything.
"""

def _last_json(text: str):
    start = text.rfind("\n{")
    for pos in ([start + 1] if start >= 0 else []) + [0]:
        try:
            return json.loads(text[pos:])
        except json.JSONDecodeError:
            continue
    raise ValueError("no JSON object at the end of the output")


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and all(not isinstance(e, (dict, list)) for e in v):
        return ", ".join(_fmt(e) for e in v)
    return str(v)


def _table(rows: list[dict]) -> list[str]:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return lines


def render(obj, level: int = 3) -> list[str]:
    lines: list[str] = []
    scalars = {k: v for k, v in obj.items() if not isinstance(v, (dict, list)) or
               (isinstance(v, list) and all(not isinstance(e, (dict, list)) for e in v))}
    if scalars:
        lines += ["| key | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in scalars.items()]
        lines.append("")
    for k, v in obj.items():
        if k in scalars:
            continue
        lines.append(f"{'#' * level} {k}\n")
        if isinstance(v, list) and all(isinstance(e, dict) for e in v):
            lines += _table(v) + [""]
        elif isinstance(v, dict):
            lines += render(v, level + 1)
        else:
            lines += ["```", json.dumps(v, indent=1), "```", ""]
    return lines


def _commit(result: dict) -> str:
    git = result.get("git") or result.get("code") or {}
    if isinstance(git, str):  # a bench that records the commit as a bare string
        git = {"commit": git}
    if not isinstance(git, dict):
        return "not recorded"
    c = git.get("commit")
    if not c:
        return "not recorded"
    dirty = git.get("dirty", git.get("uncommitted"))
    return f"{c}{' + changes' if dirty else ''}"


def _script_of(name: str, scripts: list[str]) -> str | None:
    """The bench script that wrote ``bench/out/<name>.json``: the script of that name, else the
    longest script name it extends with ``_...`` (``bench_realmotion_crane_final`` ->
    ``bench_realmotion``, whose ``--out`` names the file)."""
    if name in scripts:
        return name
    owners = [s for s in scripts if name.startswith(s + "_")]
    return max(owners, key=len) if owners else None


def command_line(name: str, *, realdata: str | None = None, extra: list[str] | None = None) -> list[str]:
    """The arguments run_all gives ``bench/<name>.py``: ``extra`` if any, else
    ``DEFAULT_ARGS[name]``; after ROOT/<set> when ``realdata`` is given and it is a real-data bench."""
    data = [str(Path(realdata) / REALDATA_SETS[name])] if realdata and name in REALDATA_SETS else []
    return [*data, *(extra if extra else DEFAULT_ARGS.get(name, []))]


def out_name(name: str, args: list[str]) -> str:
    """The ``bench/out/<stem>.json`` run_all stores a run in: the stem of the script's ``--out``
    when that lies in bench/out, else the script's name."""
    for i, a in enumerate(args):
        out = args[i + 1] if a == "--out" and i + 1 < len(args) else a[6:] if a.startswith("--out=") else None
        if out and (ROOT / out).resolve().parent == OUT.resolve() and out.endswith(".json"):
            return Path(out).stem
    return name


def _shared(path: str) -> str:
    """A path under the folder that holds the repository, written relative to it (../shared/...)."""
    try:
        return os.path.join("..", str(Path(path).relative_to(ROOT.parent)))
    except ValueError:
        return path


def _scene_args(result: dict) -> list[str]:
    return [_shared(str(result["source"])), "--frames", str(result["frames"]), "--degrade", str(result["degrade"]),
            "--segmentation", str(result["segmentation"])]


def recorded_command(name: str, result: dict, scripts: list[str]) -> tuple[str, list[str] | None, str]:
    """``(script, arguments, note)`` that regenerate ``bench/out/<name>.json``; arguments None when
    the JSON does not say how (``note`` says why). Read from what run_all recorded
    (``"command"``), else from the scene arguments the bench_realmotion family records."""
    script = _script_of(name, scripts)
    if script is None:
        return "", None, "no bench/ script of this name writes it (kept as measured)"
    cmd = result.get("command")
    if isinstance(cmd, dict) and cmd.get("script", f"{script}.py") == f"{script}.py":
        args = cmd.get("args", [*cmd.get("data", []), *cmd.get("extra", [])])
        if out_name(script, args) == name:
            return script, [_shared(a) for a in args], ""
    out = ["--out", f"bench/out/{name}.json"]
    if script == "bench_realmotion" and "source" in result:
        from bench.bench_realmotion import VARIANTS

        rows = result.get("variants", {})
        gone = [v for v in rows if v not in VARIANTS]
        derived = [v for v, r in rows.items() if isinstance(r, dict) and "derived" in r]
        if gone or not rows:
            why = (f"its rows {gone} are not variants of today's bench_realmotion (--measure of an old run, or "
                   "variants since removed)" if gone else "it holds no rows")
            return script, None, f"history: {why}"
        plot = ["--plot", f"bench/out/{name}.png"] if (OUT / f"{name}.png").is_file() else []
        note = "; ".join([*([f"its rows {derived} were derived by --resmooth; this re-tracks them"] if derived else []),
                          *(["it was measured with the code its code_note names; this measures today's"]
                            if result.get("code_note") else [])])
        return script, [*_scene_args(result), "--variants", ",".join(rows), *out, *plot], note
    if script == "bench_temporal" and "source" in result:
        return script, [*_scene_args(result), "--every", str(result.get("silhouettes_every", 2)), *out], ""
    if script == "bench_both_ways" and "source" in result:
        return script, [*_scene_args(result), *out], ""
    if script == name:
        return script, list(DEFAULT_ARGS.get(name, [])), "arguments not recorded: the defaults assumed"
    return script, None, "its arguments are not recorded"


def remeasure_hint(name: str, result: dict, scripts: list[str]) -> str:
    """How to regenerate ``bench/out/<name>.json`` (markdown): a run_all command line."""
    script, args, note = recorded_command(name, result, scripts)
    if args is None:
        if not script:
            return note
        return f"`python bench/run_all.py --only {script} -- ... --out bench/out/{name}.json` ({note})"
    default = args == command_line(script) and out_name(script, args) == name
    cmd = f"python bench/run_all.py --only {script}" + ("" if default else " -- " + " ".join(args))
    return f"`{cmd}`" + (f" ({note})" if note else "")


def _headline(name: str, result: dict) -> dict | None:
    if isinstance(result.get("headline"), dict):
        return result["headline"]
    fn = HEADLINES.get(name)
    if fn is None:
        return None
    try:
        return fn(result)
    except (KeyError, TypeError, StopIteration, IndexError):  # the JSON's layout changed
        return None


def _cell(r: dict) -> str:
    out = f"{r['method']}: **{_fmt(r['value'])}**"
    if r.get("s_per_frame") is not None:
        out += f" at {_fmt(r['s_per_frame'])} s/frame"
    if r.get("frames") is not None:
        out += f" ({r['frames']})"
    return out


def headline_table(benches: list[tuple[str, dict, dict | None]]) -> list[str]:
    lines = ["| bench | what | metric | ours | peers | controls | commit |", "|---|---|---|---|---|---|---|"]
    for name, result, h in benches:
        if h is None:
            lines.append(f"| [{name}](#{name}) | no headline (add a `headline` key, bench/common.py) | | | | | "
                         f"{_commit(result)} |")
            continue
        ours = [r for r in h["rows"] if r["method"].startswith("ours")]
        peers = [r for r in h["rows"] if not r["method"].startswith("ours")]
        cells = ["<br>".join(_cell(r) for r in rows) or "-" for rows in (ours, peers, h.get("controls", []))]
        lines.append(f"| [{name}](#{name}) | {h['what']} | {h['metric']} | " + " | ".join(cells)
                     + f" | {_commit(result)} |")
    return lines


def headline_plots(benches: list[tuple[str, dict, dict | None]], out_dir: Path) -> list[str]:
    """One figure: per bench a panel of its headline values (ours, peers, controls); and the
    seconds per frame of every row that has them. Returns the PNG names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    have = [(n, h) for n, _, h in benches if h]
    if not have:
        return []
    colour = {"ours": "tab:blue", "peer": "tab:orange", "control": "0.6"}
    cols = 3
    nrows = -(-len(have) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5 * cols, 2.6 * nrows), squeeze=False)
    for ax in axes.flat[len(have):]:
        ax.axis("off")
    for ax, (name, h) in zip(axes.flat, have):
        rows = [(r, "ours" if r["method"].startswith("ours") else "peer") for r in h["rows"]]
        rows += [(r, "control") for r in h.get("controls", [])]
        vals = [float(r["value"]) if isinstance(r["value"], (int, float)) else float("nan") for r, _ in rows]
        ax.barh(range(len(rows)), vals, color=[colour[k] for _, k in rows])
        ax.set_yticks(range(len(rows)), [r["method"][:38] for r, _ in rows], fontsize=7)
        ax.invert_yaxis()
        ax.set_title(f"{name}\n{h['metric']}", fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "headline_accuracy.png", dpi=90)
    plt.close(fig)
    timed = [(f"{n}: {r['method']}"[:60], float(r["s_per_frame"]), r["method"].startswith("ours"))
             for n, h in have for r in h["rows"] if isinstance(r.get("s_per_frame"), (int, float))]
    names = ["headline_accuracy.png"]
    if timed:
        fig, ax = plt.subplots(figsize=(9, 0.28 * len(timed) + 1))
        ax.barh(range(len(timed)), [t for _, t, _ in timed],
                color=[colour["ours"] if o else colour["peer"] for *_, o in timed])
        ax.set_yticks(range(len(timed)), [n for n, *_ in timed], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlabel("seconds per frame (log; blue ours, orange peers)")
        fig.tight_layout()
        fig.savefig(out_dir / "headline_speed.png", dpi=90)
        plt.close(fig)
        names.append("headline_speed.png")
    return names


def split_variants(benches: list[tuple[str, dict, dict | None]]):
    """(main, variants): ``bench_x_y`` is a variant run when ``bench_x`` is itself among the
    benches and no script is named ``bench_x_y`` (``bench_track_stage`` is a bench of its own),
    so the headline keeps one row per bench and its plot one panel."""
    names = {n for n, _, _ in benches}
    scripts = {p.stem for p in Path(__file__).resolve().parent.glob("bench_*.py")}

    def is_variant(name: str) -> bool:
        parts = name.split("_")
        return name not in scripts and any("_".join(parts[:i]) in names for i in range(2, len(parts)))
    main = [b for b in benches if not is_variant(b[0])]
    return main, [b for b in benches if is_variant(b[0])]


def render_doc(out_dir: Path = OUT, doc: Path = DOC) -> str:
    """docs/benchmarks.md from every ``bench/out/*.json``: headline table and plots first, then
    each bench's full JSON as tables."""
    benches = []
    for path in sorted(out_dir.glob("*.json")):
        result = json.loads(path.read_text())
        if isinstance(result, dict):
            benches.append((path.stem, result, _headline(path.stem, result)))
    rel = os.path.relpath(out_dir, doc.parent)
    machine = f"{platform.machine()}, Python {platform.python_version()}, {os.cpu_count()} cores"
    main, variants = split_variants(benches)
    lines = [INTRO, f"Rendered on {machine}.\n", "## Headline\n", *headline_table(main), ""]
    if variants:
        lines += ["## Variant runs\n",
                  "Other runs of a bench above (ablations, experiments, other sequences), its JSON named "
                  "`<bench>_<variant>.json`; the topic docs say what each one tested.\n",
                  *headline_table(variants), ""]
    plots = headline_plots(main, out_dir)
    others = sorted(p.name for p in out_dir.glob("*.png") if p.name not in plots)
    if plots or others:
        lines.append("## Plots\n")
        lines += [f"![{p}]({rel}/{p})\n" for p in plots + others]
    lines.append("## Every bench's JSON\n")
    scripts = [p.stem for p in (Path(__file__).resolve().parent).glob("bench_*.py")]
    for name, result, _ in benches:
        lines.append(f"## {name}\n")
        lines.append(f"`{rel}/{name}.json`, measured at commit {_commit(result)}"
                     + (f" on {result['git']['measured_at'][:10]}" if result.get("git", {}).get("measured_at") else "")
                     + f"; re-measure: {remeasure_hint(name, result, scripts)}.\n")
        lines += render({k: v for k, v in result.items() if k not in ("headline", "git")})
    text = "\n".join(lines).rstrip() + "\n"
    doc.write_text(text)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", action="append", help="run only these scripts (name without .py)")
    ap.add_argument("--render-only", action="store_true", help="re-render docs from bench/out/")
    ap.add_argument("--realdata", metavar="ROOT", help="folder holding the real-data sets (default: each "
                    "real-data bench's own default, ../shared/realdata/<set>)")
    ap.add_argument("extra", nargs="*", help="after --: the arguments of the scripts run (instead of DEFAULT_ARGS)")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    scripts = sorted((ROOT / "bench").glob("bench_*.py"))
    if args.only:
        unknown = set(args.only) - {s.stem for s in scripts}
        if unknown:
            ap.error(f"--only: no bench/{sorted(unknown)[0]}.py")
        scripts = [s for s in scripts if s.stem in args.only]
    failed = []
    for script in [] if args.render_only else scripts:
        print(f"== {script.name}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        argv = command_line(script.stem, realdata=args.realdata, extra=args.extra)
        version = code_version()
        proc = subprocess.run([sys.executable, str(script), *argv], cwd=ROOT, capture_output=True, text=True)
        sys.stderr.write(proc.stderr[-2000:])
        if proc.returncode != 0:
            failed.append(script.name)
            print(f"   failed ({proc.returncode})", file=sys.stderr)
            continue
        result = _last_json(proc.stdout)
        result["git"] = version
        result["command"] = {"script": script.name, "args": argv}
        result.setdefault("bench_wall_seconds", round(time.perf_counter() - t0, 1))
        (OUT / f"{out_name(script.stem, argv)}.json").write_text(json.dumps(result, indent=2) + "\n")
    render_doc()
    print(f"wrote {DOC}", file=sys.stderr)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
