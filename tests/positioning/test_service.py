"""The positioning service's core (positioning/service.py) on frames from the simulated sensor units
(sim/sensor_units.py): poses of two vehicles within their noise, a covariance that matches the errors, an
occluded unit, a missing frame, and predicted windows that let a unit that lost a marker lock it at once."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from positioning.camera import default_units
from positioning.pose import rotation_matrix
from positioning.readings_wire import MarkerReading, ReadingsFrame
from positioning.service import DEADLINE_NS, Health, PoseEstimate, PositioningService
from sim.sensor_units import corner_units, thesis_vehicle

UNITS = corner_units()  # the true units; the service gets the same cameras (the calibration is not under test)
VEHICLES = {1: thesis_vehicle(0), 2: thesis_vehicle(1)}
POSES = {1: (np.array([1.0, -0.5, 2.0]), Rotation.from_euler("ZYX", [0.5, 0.1, -0.05]).as_matrix()),
         2: (np.array([-1.2, 0.8, 1.2]), Rotation.from_euler("ZYX", [-1.7, 0.0, 0.17]).as_matrix())}
PERIOD_NS = 20_000_000
SCALE = np.array([1e3, 1e3, 1e3, math.degrees(1), math.degrees(1), math.degrees(1)])  # mm and deg


def service() -> PositioningService:
    return PositioningService(default_units(), {sid: v.marker_ids for sid, v in VEHICLES.items()})


def frame(unit, n: int, rng, tracks=None, predicted=None, poses=POSES, drop=()) -> tuple[ReadingsFrame, dict]:
    """Unit's frame n of both vehicles (steady tracking unless tracks), without the marker ids in drop; and the
    new tracks (vehicle 1's)."""
    readings, new = [], {}
    for sid, vehicle in VEHICLES.items():
        found, t = unit.observe(None if tracks is None else tracks.get(sid, {}), vehicle, *poses[sid], rng, predicted)
        new[sid] = t
        readings += [MarkerReading(r.marker_id, r.u, r.v, r.area) for r in found if r.marker_id not in drop]
    return ReadingsFrame(unit.unit_id, n, n * PERIOD_NS, tuple(readings)), new


def errors(e: PoseEstimate) -> np.ndarray:
    """Position (m) and roll, pitch, yaw (rad) error of an estimate."""
    p, R = POSES[e.system_id]
    angles = (Rotation.from_matrix(rotation_matrix(e.quaternion)).as_euler("ZYX")
              - Rotation.from_matrix(R).as_euler("ZYX"))[::-1]
    return np.concatenate([e.position - p, (angles + math.pi) % (2 * math.pi) - math.pi])


def test_two_vehicles_within_their_noise_and_the_covariance_matches():
    """400 instants of two static vehicles (markers told apart by frequency only): each pose within 4 mm RMS
    per axis and 3 deg per angle of the truth, unbiased; per axis the squared errors over the reported
    variances average 0.7..1.4 (the covariance is right to within its scale's estimate); it is symmetric and
    positive definite."""
    svc, rng = service(), np.random.default_rng(1)
    got = {1: [], 2: []}
    for n in range(400):
        for unit in UNITS:
            svc.on_frame(frame(unit, n, rng)[0], receive_ns=n)
        for e in svc.tick(now_ns=n):
            assert e.time_ns == n * PERIOD_NS and e.seen == 0xFFFF  # every unit sees every marker here
            assert np.allclose(e.covariance, e.covariance.T) and np.all(np.linalg.eigvalsh(e.covariance) > 0)
            got[e.system_id].append((errors(e), np.diag(e.covariance)))
    assert svc.stats["instants"] == 400 and svc.stats["poses"] == 800
    for sid, rows in got.items():
        err = np.array([r[0] for r in rows[50:]])  # after the variance factor's averaging settled
        var = np.array([r[1] for r in rows[50:]])
        rms = np.sqrt((err**2).mean(axis=0)) * SCALE
        nees = (err**2 / var).mean(axis=0)
        print(f"\nvehicle {sid}: RMS {rms.round(2)} (mm, deg), reported {(np.sqrt(var.mean(0)) * SCALE).round(2)}, "
              f"normalised {nees.round(2)}")
        assert np.all(rms[:3] < 4.0) and np.all(rms[3:] < 3.0), rms
        assert np.all(np.abs(err.mean(axis=0)) * SCALE < [1, 1, 1, 0.5, 0.5, 0.5])
        assert np.all((nees > 0.7) & (nees < 1.4)), nees


def test_an_occluded_unit_and_a_missing_frame():
    """Unit 0 sees nothing of vehicle 1: its pose comes from the other three units, none of unit 0's bits in
    SEEN. Unit 3's frame never comes: the instant waits, then is solved at its deadline with three units,
    and only the frames that came are answered; a frame of a solved instant is late, dropped, answered."""
    svc, rng = service(), np.random.default_rng(2)
    for unit in UNITS:
        svc.on_frame(frame(unit, 0, rng, drop=VEHICLES[1].marker_ids if unit.unit_id == 0 else ())[0], 0)
    (one, two) = sorted(svc.tick(0), key=lambda e: e.system_id)
    assert one.seen & 0xF == 0 and one.seen >> 4 == 0xFFF and two.seen == 0xFFFF
    assert np.linalg.norm(errors(one)[:3]) < 0.015 and np.linalg.norm(errors(two)[:3]) < 0.015

    svc.windows.clear()
    late = frame(UNITS[3], 1, rng)[0]
    for unit in UNITS[:3]:
        svc.on_frame(frame(unit, 1, rng)[0], receive_ns=1_000)
    assert svc.tick(now_ns=1_000 + DEADLINE_NS - 1) == [] and svc.next_deadline_ns() == 1_000 + DEADLINE_NS
    poses = svc.tick(now_ns=1_000 + DEADLINE_NS)
    assert [e.system_id for e in poses] == [1, 2] and svc.stats["partial_instants"] == 1
    assert all(e.seen >> 12 == 0 and np.linalg.norm(errors(e)[:3]) < 0.015 for e in poses)
    assert sorted(w.unit_id for w in svc.windows) == [0, 1, 2] and all(w.frame == 1 for w in svc.windows)
    svc.windows.clear()
    svc.on_frame(late, receive_ns=2_000)
    assert svc.stats["late_frames"] == 1 and svc.tick(3_000) == []
    assert [(w.unit_id, w.frame, w.windows) for w in svc.windows] == [(3, 1, ())]


def test_predicted_windows_relock_a_lost_marker_at_once():
    """Unit 0 tracks vehicle 1's markers, then loses its marker 2 (its window jumped off the light). The
    service, which gets no reading of it from unit 0, sends unit 0 that marker's back-projection, within a
    pixel of the true projection, and nothing it already reports; with that window the unit reads the marker
    again in its next frame, where on its own it scans for acquire_frames frames first."""
    svc, rng = service(), np.random.default_rng(3)
    unit = UNITS[0]
    tracks = {}
    for n in range(30):  # from nothing tracked to steady windows
        f, tracks = frame(unit, n, rng, tracks)
    lost = VEHICLES[1].marker_ids[2]
    del tracks[1][lost]
    f, after = frame(unit, 30, rng, tracks)
    assert lost not in {r.marker_id for r in f.readings}  # scanning
    svc.on_frame(f, 0)
    for other in UNITS[1:]:
        svc.on_frame(frame(other, 30, rng)[0], 0)
    assert len(svc.tick(0)) == 2
    answer = next(w for w in svc.windows if w.unit_id == 0)
    assert answer.frame == 30 and [w.marker_id for w in answer.windows] == [lost]
    position, rotation = POSES[1]
    truth = unit.project(position + VEHICLES[1].markers_body @ rotation.T)[2]
    assert math.dist((answer.windows[0].u, answer.windows[0].v), truth) < 1.0
    assert all(not w.windows for w in svc.windows if w.unit_id != 0)
    hints = {w.marker_id: (w.u, w.v) for w in answer.windows}
    relocked, _ = frame(unit, 31, rng, after, predicted=hints)
    alone, _ = frame(unit, 31, rng, after)
    assert lost in {r.marker_id for r in relocked.readings} and lost not in {r.marker_id for r in alone.readings}


def test_unknown_units_markers_and_clashing_frequencies():
    svc, rng = service(), np.random.default_rng(4)
    svc.on_frame(ReadingsFrame(7, 0, 0, ()), 0)
    f = frame(UNITS[0], 0, rng)[0]
    svc.on_frame(f._replace(readings=f.readings + (MarkerReading(1234, 10.0, 10.0, 9),)), 0)
    for unit in UNITS[1:]:
        svc.on_frame(frame(unit, 0, rng)[0], 0)
    assert len(svc.tick(0)) == 2
    assert svc.stats["unknown_units"] == 1 and svc.stats["unknown_markers"] == 1
    with pytest.raises(ValueError, match="used twice"):
        PositioningService(default_units(), {1: (1, 2, 3, 4), 2: (4, 5, 6, 7)})
    with pytest.raises(ValueError, match="frequencies"):
        PositioningService(default_units(), {1: (1, 2, 3)})


def test_health_rate_and_latency():
    """50 poses per second of readings time at 2 ms each: 50 Hz and 2 ms; a vehicle without poses reports
    0 Hz; once no pose has left for a second, every rate is 0."""
    health = Health([1, 2])
    for n in range(100):
        health.record(PoseEstimate(1, n * PERIOD_NS, None, None, None, None, 0, n * 1_000_000), n * 1_000_000 + 2_000_000)
    report = health.report(100 * 1_000_000)
    assert report[1] == pytest.approx((50.0, 2.0)) and report[2][0] == 0.0 and math.isnan(report[2][1])
    assert health.report(2_200 * 1_000_000)[1][0] == 0.0
