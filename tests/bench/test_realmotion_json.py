"""bench_realmotion's --out accumulation (one JSON per sequence and segmentation holds the
before/after) and its headline reader: pure dictionary logic, no tracking."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_realmotion as br  # noqa: E402

from bench.headlines import HEADLINES  # noqa: E402


def _row(mean: float) -> dict:
    return {"vertex_error_mean_pct_height": mean, "worst_frame_pct_height": 2 * mean, "flagged_frames": 0,
            "jitter_ratio_to_truth": 1.1, "track_cpu_s_per_frame": 0.9, "track_s_per_frame": 3.0, "frames": 5,
            "per_frame_error_pct_height": [mean] * 5}


def _result(product: str, variants: dict, segmentation: str = "given") -> dict:
    return {"source": "/x/crane.npz", "frames": 5, "degrade": "shadows=0.5", "segmentation": segmentation,
            "cameras": "8 ring, 640x480", "code": {"commit": "b" + product, "product_commit": product, "dirty": False},
            "variants": variants}


def test_same_product_commit_merges_rows_another_moves_under_earlier(tmp_path):
    out = tmp_path / "r.json"
    out.write_text(json.dumps(_result("aaa", {"default": _row(2.0), "no_recovery": _row(3.0)})))
    # a bench-only commit (same product commit) re-running one variant keeps the other
    merged = br.accumulate(_result("aaa", {"default": _row(1.9)}), out)
    assert set(merged["variants"]) == {"default", "no_recovery"} and "earlier" not in merged
    assert merged["variants"]["default"]["vertex_error_mean_pct_height"] == 1.9
    out.write_text(json.dumps(merged))
    after = br.accumulate(_result("ccc", {"default": _row(1.0)}), out)
    assert list(after["variants"]) == ["default"]
    assert [e["code"]["product_commit"] for e in after["earlier"]] == ["aaa"]
    assert set(after["earlier"][0]["variants"]) == {"default", "no_recovery"}
    # the headline: the current row, then the earlier commit's default
    h = HEADLINES["bench_realmotion_crane_given"](after)
    assert [r["value"] for r in h["rows"]] == [1.0, 1.9]
    assert "@ccc" in h["rows"][0]["method"] and "@aaa" in h["rows"][1]["method"]


def test_another_sequence_or_segmentation_is_refused(tmp_path):
    out = tmp_path / "r.json"
    out.write_text(json.dumps(_result("aaa", {"default": _row(2.0)})))
    with pytest.raises(SystemExit, match="another sequence/segmentation"):
        br.accumulate(_result("aaa", {"default": _row(2.0)}, segmentation="plate"), out)
