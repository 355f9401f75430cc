"""bench/run_all.py renders any bench/out/*.json: headline table first, then every JSON."""

import json

from bench.common import headline
from bench.run_all import render_doc


def test_any_json_gets_a_headline_row_and_its_section(tmp_path):
    out, doc = tmp_path / "out", tmp_path / "docs" / "benchmarks.md"
    out.mkdir()
    doc.parent.mkdir()
    h = headline("a new thing", "error, mm", [{"method": "ours", "value": 1.5, "s_per_frame": 0.2},
                                             {"method": "peerlib", "value": 3.0, "s_per_frame": 9.0}],
                 [{"method": "reference left unmoved", "value": 12.0}])
    (out / "bench_new.json").write_text(json.dumps({"headline": h, "git": {"commit": "abc1234", "dirty": []},
                                                    "table": [{"a": 1, "b": 2.5}]}))
    (out / "bench_other.json").write_text(json.dumps({"x": 1}))
    (out / "bench_new_ablation.json").write_text(json.dumps({"headline": h, "git": {"commit": "def5678"}}))
    text = render_doc(out, doc)
    head, rest = text.split("## Every bench's JSON")
    top, variants = head.split("## Variant runs")
    assert "| [bench_new_ablation]" not in top and "| [bench_new_ablation]" in variants
    assert "| [bench_new]" in top and "| [bench_other]" in top
    row = next(ln for ln in head.splitlines() if ln.startswith("| [bench_new]"))
    assert "ours: **1.5** at 0.2 s/frame" in row and "peerlib: **3** at 9 s/frame" in row
    assert "reference left unmoved: **12**" in row and "abc1234" in row
    other = next(ln for ln in head.splitlines() if ln.startswith("| [bench_other]"))
    assert "no headline" in other and "not recorded" in other
    assert (out / "headline_accuracy.png").is_file() and "headline_speed.png" in head
    assert "## bench_new" in rest and "| a | b |" in rest and "## bench_other" in rest
    assert "## bench_new_ablation" in rest


def test_remeasure_hint_names_the_script_that_wrote_the_json():
    from bench.run_all import remeasure_hint

    scripts = ["bench_realmotion", "bench_track", "bench_track_peers"]
    # a JSON named by a script's --out: the script is the longest name it extends, not the JSON's
    hint = remeasure_hint("bench_realmotion_crane_final", {}, scripts)
    assert "--only bench_realmotion -- " in hint and "--out bench/out/bench_realmotion_crane_final.json" in hint
    assert "not recorded" in hint and "--only bench_realmotion_crane_final" not in hint
    # ... and from the scene arguments it records, the command itself
    recorded = {"source": "dancer", "frames": 60, "degrade": "shadows=0.5", "segmentation": "plate",
                "variants": {"default": {}, "no_recovery": {}}}
    assert remeasure_hint("bench_realmotion_x", recorded, scripts) == (
        "`python bench/run_all.py --only bench_realmotion -- dancer --frames 60 --degrade shadows=0.5 "
        "--segmentation plate --variants default,no_recovery --out bench/out/bench_realmotion_x.json`")
    assert "history" in remeasure_hint("bench_realmotion_x", dict(recorded, variants={"gone": {}}), scripts)
    assert "--only bench_track_peers`" in remeasure_hint("bench_track_peers", {}, scripts)
    assert "--only bench_track`" in remeasure_hint("bench_track", {}, scripts)
    assert "--only bench_track -- --frames 12`" in remeasure_hint(
        "bench_track", {"command": {"extra": ["--frames", "12"]}}, scripts)
    assert "--only bench_track -- --frames 12`" in remeasure_hint(
        "bench_track", {"command": {"script": "bench_track.py", "args": ["--frames", "12"]}}, scripts)
    assert "no bench/ script" in remeasure_hint("bench_gone", {}, scripts)
