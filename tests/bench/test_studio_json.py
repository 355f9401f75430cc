"""bench/out/bench_realdata_studio.json says what the docs say it says: the tolerance was chosen
from the data (not pinned) and recorded with its reason, and the silhouette headline carries
both "tracking did nothing" controls (issue 19 parts 5 and 7)."""

from __future__ import annotations

import json

from bench import run_all
from bench.headlines import HEADLINES

STUDIO = run_all.OUT / "bench_realdata_studio.json"


def test_the_tolerance_choice_is_recorded_with_its_reason():
    d = json.loads(STUDIO.read_text())
    chosen = d["chosen_from_the_data"]["carving.tolerance_px"]
    assert d["carving"]["tolerance_px"] == chosen["value"]
    if "--tolerance-px" not in d["command"]["args"]:  # make bench's run: the probe chose
        assert chosen["reason"] != "set by the user" and "recovered" in chosen["reason"], chosen
        assert "chosen from the data" in d["setup"]


def test_the_silhouette_headline_has_both_controls():
    h = HEADLINES["bench_realdata_studio"](json.loads(STUDIO.read_text()))
    controls = {c["method"] for c in h["controls"]}
    assert {"reference left unmoved", "reference unmoved + surface detail"} <= controls
