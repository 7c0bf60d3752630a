"""`quadstack bench positioning` returns Table 3.3's figures as plain JSON data (timings are not judged here)."""

import json

import pytest

from quadstack.bench.positioning import SWEEP_PX, measure


def test_bench_positioning_fields():
    result = json.loads(json.dumps(measure(poses=20, seed=3)))
    assert result["poses"] == 20 and result["poses_resolved"] <= 20
    for figures in list(result["methods"].values()) + [result["independent"], result["ml"]]:
        assert figures["time_ms"] > 0 and figures["pos_rms_cm"] > 0 and figures["att_rms_deg"] > 0
    assert set(result["methods"]) == {"constrained", "penalty"}
    for method in ("constrained", "penalty"):  # today's figures (deterministic), within 10 %
        assert result["methods"][method]["pos_rms_cm"] == pytest.approx(0.4314, rel=0.1)
        assert result["methods"][method]["att_rms_deg"] == pytest.approx(2.813, rel=0.1)
    assert result["ml"]["pos_rms_cm"] == pytest.approx(0.4371, rel=0.1)
    assert result["ml"]["att_rms_deg"] == pytest.approx(2.888, rel=0.1)
    assert result["poses_resolved"] == 20
    assert set(result["single_marker"]) == {"plain", "area", "distance"}
    assert result["single_marker_rms_cm"] == result["single_marker"]["plain"]
    assert [level["jitter_px"] for level in result["noise_sweep"]] == list(SWEEP_PX)
    assert set(result["noise_sweep"][0]["methods"]["penalty"]) == {"pos_rms_cm", "att_rms_deg", "ratio_to_ml"}
