"""The log tools (`quadstack log info | plot | export | params | recover`) and the fast reader, on a short
logged flight that is also recorded in memory (quadstack.recorder): the figures drawn from the log are
drawn from the same numbers as the in-memory record's."""

import csv
import json
import subprocess
import sys

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from flightstack.mission import ItemKind, MissionItem
from logs import topics
from logs.reader import FlightLog
from logs.tools import export_csv, info, param_differences, plot, record_from_log
from quadstack.flight_log import FlightLogger
from quadstack.lockstep import LockstepVehicle
from quadstack.recorder import FlightRecord

STEPS = 1200  # 12 s: 1 s on the floor, take-off to 1.2 m, a waypoint 0.5 m east
LOGGED = STEPS - 1  # the log starts with the estimator, at the first positioning sample (the second step)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    path = tmp_path_factory.mktemp("tools") / "flight.mcap"
    vehicle = LockstepVehicle(np.random.SeedSequence(5))
    registry = vehicle.stack.params
    logger = FlightLogger(path, 5, 1, None, registry, vehicle.time_ns)
    logger.status("HOLD", False, "ON_GROUND", None)
    record = FlightRecord()
    items = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.2), 0.0), MissionItem.waypoint(0.5, 0.0, 1.2, 0.0, 1)]
    for k in range(STEPS):
        if k == 100:
            vehicle.stack.start_mission(items)
            logger.mission(items)
            logger.status("MISSION", True, "TAKEOFF", None)
        if k == 600:
            registry.set("WPT_RADIUS", 0.2)
        vehicle.step()
        record.sample(vehicle)
        logger.step(vehicle)
    logger.close()
    arrays = record.arrays()
    assert int(np.isfinite(arrays["est_pos"][:, 0]).sum()) == LOGGED
    return FlightLog(path), {k: v[STEPS - LOGGED:] if isinstance(v, np.ndarray) and len(v) == STEPS else v
                             for k, v in arrays.items()}


def test_fast_reader_returns_what_the_mcap_library_reads(flight):
    log, _ = flight
    expected: dict[str, list] = {}
    with open(log.path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            expected.setdefault(channel.topic, []).append((message.log_time / 1e9, orjson.loads(message.data)))
    assert set(expected) == set(log.counts)
    for topic, rows in expected.items():
        t, messages = log.messages(topic)
        assert list(t) == [r[0] for r in rows] and messages == [r[1] for r in rows], topic


def test_info_counts_rates_parameters_and_summary(flight):
    log, r = flight
    report = info(log)
    for topic in topics.PER_STEP:
        assert report["topics"][topic]["messages"] == LOGGED, topic
        assert report["topics"][topic]["rate_hz"] == pytest.approx(100.0, rel=0.01)
    assert report["topics"][topics.TF]["messages"] == 2 * LOGGED
    assert report["parameters"] == len(FlightLog(log.path).params_initial()) > 70
    assert report["parameter_changes"] == 1
    s = report["summary"]
    assert s["steps"] == LOGGED and s["max_height_m"] == pytest.approx(np.nanmax(r["est_pos"][:, 2]), abs=1e-3)
    assert s["modes"] == ["HOLD", "MISSION"] and s["armed_s"] == pytest.approx(1.01, abs=0.02)


def test_record_from_log_is_the_in_memory_record(flight):
    """Every array the figures draw, rebuilt from the log, equals the recorder's within float32 rounding."""
    log, r = flight
    rebuilt = record_from_log(log)
    for key in ("time", "true_pos", "true_vel", "true_att", "est_pos", "est_vel", "est_att", "est_pos_std",
                "est_att_std", "est_gyro_bias", "est_accel_bias", "ref_pos", "ref_yaw", "target_pos", "lift",
                "torque", "volts", "rotor_speed", "meas_time", "meas_pos", "meas_att", "meas_true_pos"):
        a, b = np.asarray(rebuilt[key], float), np.asarray(r[key], float)
        assert a.shape == b.shape, key
        finite = np.isfinite(b)
        assert np.array_equal(np.isfinite(a), finite), key
        np.testing.assert_allclose(a[finite], b[finite], rtol=2e-6, atol=1e-6, err_msg=key)
    assert np.array_equal(rebuilt["armed"][100:], r["armed"][100:])  # the status event, not the stack, after 1 s
    assert len(rebuilt["innovation_time"]) == len(r["meas_time"])  # one update per positioning sample


def test_plot_writes_the_figures_with_innovations(flight, tmp_path):
    log, _ = flight
    paths = plot(log, tmp_path)
    assert [p.name for p in paths][-1] == "innovations.png" and len(paths) == 9
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000 for p in paths)


def test_export_csv_has_one_row_per_message(flight, tmp_path):
    log, _ = flight
    fractions = []
    paths = export_csv(log, tmp_path, fractions.append)
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    by_name = {p.name: p for p in paths}
    assert len(paths) == len(log.counts)
    with open(by_name["estimator_estimate.csv"]) as f:
        rows = list(csv.reader(f))
    assert rows[0][:4] == ["time_s", "position[0]", "position[1]", "position[2]"] and len(rows) == LOGGED + 1
    t, est = log.column(topics.ESTIMATE, "position")
    assert float(rows[-1][1]) == pytest.approx(est[-1, 0]) and float(rows[-1][0]) == pytest.approx(t[-1])


def test_params_against_defaults_and_against_itself(flight):
    log, _ = flight
    from flightstack.params import ParamRegistry

    diffs = param_differences(log.params_final(), ParamRegistry().values())
    assert [(d.name, d.log) for d in diffs] == [("WPT_RADIUS", pytest.approx(0.2))]
    assert param_differences(log.params_final(), log.params_final()) == []


@pytest.mark.e2e
def test_cli_info_params_and_recover(flight, tmp_path):
    log, _ = flight
    run = [sys.executable, "-m", "quadstack.cli", "log"]
    out = json.loads(subprocess.run(run + ["info", str(log.path)], check=True, capture_output=True, text=True).stdout)
    assert out["summary"]["steps"] == LOGGED
    diff = json.loads(subprocess.run(run + ["params", str(log.path)], check=True, capture_output=True,
                                     text=True).stdout)
    assert [d["name"] for d in diff] == ["WPT_RADIUS"]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.path.read_bytes()[: log.path.stat().st_size // 2])
    report = json.loads(subprocess.run(run + ["recover", str(cut)], check=True, capture_output=True,
                                       text=True).stdout)
    recovered = FlightLog(report["recovered"])
    assert 0 < recovered.counts[topics.ESTIMATE] < LOGGED and report["messages"] == sum(recovered.counts.values())
