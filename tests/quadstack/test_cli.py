"""The command line as a user calls it: `quadstack fly pentagon` meets the flight-core targets, and
`quadstack bench sim` prints a JSON line."""

import json

import pytest

from quadstack.cli import main

TARGET_FIELDS = ("waypoints_reached", "waypoints_total", "rms_cross_track_m", "max_cross_track_m", "est_pos_rms_m",
                 "meas_pos_rms_m", "est_att_rms_deg", "gyro_bias_err_dps", "accel_bias_err_mps2", "sim_seconds",
                 "wall_seconds", "realtime_factor")
#: Seed 1's figures today (runs are bit-for-bit deterministic): each must stay within BAND of them, so that a
#: change that still meets the thesis's targets but flies worse (Table 2.8's slow motor gains: 5.2 cm) fails.
SEED_1 = {"rms_cross_track_m": 0.01722, "max_cross_track_m": 0.04535, "est_pos_rms_m": 0.004744,
          "meas_pos_rms_m": 0.01160, "est_att_rms_deg": 0.1459, "sim_seconds": 218.72}
SEED_1_WORST_BIAS_ERR = {"gyro_bias_err_dps": 0.008022, "accel_bias_err_mps2": 0.003422}
BAND = 0.1  # relative


def test_fly_pentagon_meets_the_targets(tmp_path, capsys):
    """Every waypoint reached, cross-track RMS <= 0.15 m and max <= 0.5 m, estimate better than 0.7x the
    raw positioning, attitude <= 1 deg, biases within 0.1 deg/s and 0.02 m/s^2 per axis (Table 2.7 noise);
    and every figure within BAND of seed 1's today."""
    out_json = tmp_path / "m.json"
    assert main(["fly", "pentagon", "--seed", "1", "--json", str(out_json)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert json.loads(out_json.read_text()) == line
    assert all(k in line for k in TARGET_FIELDS)
    assert line["waypoints_reached"] == line["waypoints_total"] > 40 and line["landed"]
    assert line["rms_cross_track_m"] <= 0.15 and line["max_cross_track_m"] <= 0.5
    assert line["est_pos_rms_m"] <= 0.7 * line["meas_pos_rms_m"]
    assert line["est_att_rms_deg"] <= 1.0
    assert max(abs(v) for v in line["gyro_bias_err_dps"]) <= 0.1
    assert max(abs(v) for v in line["accel_bias_err_mps2"]) <= 0.02
    assert line["waypoints_total"] == 42
    for field, value in SEED_1.items():
        assert line[field] == pytest.approx(value, rel=BAND), field
    for field, value in SEED_1_WORST_BIAS_ERR.items():
        assert max(abs(v) for v in line[field]) == pytest.approx(value, rel=BAND), field


def test_fly_accepts_parameter_overrides_and_refuses_bad_ones(capsys):
    assert main(["fly", "pentagon", "--param", "BS_MOT_A1=0.4", "--param", "BS_MOT_A2=0.016"]) == 0
    slow = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert slow["rms_cross_track_m"] > 0.03  # Table 2.8's slow motor loop tracks visibly worse
    assert slow["rms_cross_track_m"] == pytest.approx(0.05234, rel=BAND)  # today's figure
    for bad, says in (("BS_POS_A1=1000", "outside"), ("BS_POS_A1", "NAME=VALUE"), ("NO_SUCH=1", "NO_SUCH")):
        with pytest.raises(SystemExit) as exit_:
            main(["fly", "pentagon", "--param", bad])
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and len(err.splitlines()) == 1 and says in err, err


def test_bench_prints_a_json_line(capsys):
    assert main(["bench", "sim", "--vehicles", "2", "--seconds", "8"]) == 0
    line = json.loads(capsys.readouterr().out.strip())
    assert line["vehicles"] == 2 and line["realtime_factor"] > 0 and line["airborne_at_end"] == 2


@pytest.mark.e2e
def test_bench_mavlink_prints_a_json_line(capsys):
    """A short run: the parameter download is complete and the 100 Hz ATTITUDE stream has no gap in the
    vehicle's own time_boot_ms (gaps are a property of the vehicle's scheduler, not of wall time)."""
    assert main(["bench", "mavlink", "--vehicles", "2", "--seconds", "3"]) == 0
    line = json.loads(capsys.readouterr().out.strip())
    assert line["params"] == line["param_count"] > 60
    assert line["attitude_interval_ack"] == 0 and line["attitude_gaps"] == 0 and line["attitude_messages"] > 100
    assert line["fleet_vehicles"] == 2 and line["fleet_realtime_factor"] > 0
