"""`quadstack bench sitl` on a fleet of 3: every vehicle heard, its telemetry counted, the SITL's loop statistics
read from its last line, the writer pool's processes found."""

import pytest

from quadstack.bench.sitl import measure


@pytest.mark.e2e
def test_bench_sitl_hears_every_vehicle_and_reads_the_sitls_statistics():
    result = measure(3, 6.0)
    assert result["vehicles_heard"] == 3
    assert result["heartbeat_hz_min"] > 0 and result["attitude_hz_min"] > 0 and result["local_position_hz_min"] > 0
    assert result["attitude_hz_default"] == 20.0
    assert 0 <= result["late_step_fraction"] <= 1 and result["realtime_factor"] > 0
    assert result["stepping_cpu_us_per_vehicle_step"] > 0 and result["rest_cpu_ms_per_vehicle_per_sim_second"] > 0
    assert result["writers"] >= 1 and result["sitl_pss_mb"] > 0 and result["pss_mb_per_vehicle"] > 0
