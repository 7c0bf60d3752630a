"""`quadstack bench signing` runs and reports a cost for each path, every signed frame admitted."""

from quadstack.bench.signing import measure


def test_bench_signing_reports_positive_costs():
    result = measure(frames=500)
    assert set(result) == {"pack_unsigned_us", "pack_signed_us", "admit_signed_us", "default_telemetry_hz",
                           "signing_core_percent_per_vehicle"}
    assert 0 < result["pack_unsigned_us"] < 1000 and 0 < result["pack_signed_us"] < 1000
    assert 0 < result["admit_signed_us"] < 1000
    assert result["default_telemetry_hz"] > 100
