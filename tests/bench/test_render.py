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
    text = render_doc(out, doc)
    head, rest = text.split("## Every bench's JSON")
    row = next(ln for ln in head.splitlines() if ln.startswith("| [bench_new]"))
    assert "ours: **1.5** at 0.2 s/frame" in row and "peerlib: **3** at 9 s/frame" in row
    assert "reference left unmoved: **12**" in row and "abc1234" in row
    other = next(ln for ln in head.splitlines() if ln.startswith("| [bench_other]"))
    assert "no headline" in other and "not recorded" in other
    assert (out / "headline_accuracy.png").is_file() and "headline_speed.png" in head
    assert "## bench_new" in rest and "| a | b |" in rest and "## bench_other" in rest
