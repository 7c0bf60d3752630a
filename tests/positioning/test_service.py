"""The positioning service's core (positioning/service.py) on frames from the simulated sensor units
(sim/sensor_units.py): poses of two vehicles within their noise, a covariance that matches the errors, an
occluded unit, a missing frame, predicted windows that let a unit that lost a marker lock it at once, corrupted
readings left out of the poses, and hostile frames and times that cannot stop them."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from positioning.camera import default_units
from positioning.marker import observations
from positioning.pose import estimate_pose, rotation_matrix
from positioning.readings_wire import MarkerReading, ReadingsFrame
from positioning.service import DEADLINE_NS, MINORITY_DEADLINE_NS, Health, PoseEstimate, PositioningService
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


def _instant(svc, n: int, rng, receive_ns: int, time_ns: int | None = None) -> list[PoseEstimate]:
    """Every unit's frame of instant n (stamped time_ns, default n periods) received at receive_ns, solved."""
    for unit in UNITS:
        f = frame(unit, n, rng)[0]
        svc.on_frame(f if time_ns is None else f._replace(time_ns=time_ns), receive_ns)
    return svc.tick(receive_ns)


def _settled_service(seed: int) -> tuple[PositioningService, np.random.Generator]:
    """A service after 50 clean instants (its variance factors averaged), and the readings' generator."""
    svc, rng = service(), np.random.default_rng(seed)
    for n in range(50):
        assert len(_instant(svc, n, rng, receive_ns=n)) == 2
    svc.windows.clear()
    return svc, rng


def _solve_with(svc, rng, unit_id: int, corrupt) -> tuple[list[PoseEstimate], ReadingsFrame, list[ReadingsFrame]]:
    """Instant 50 with unit unit_id's readings of vehicle 1 through corrupt (MarkerReading -> MarkerReading):
    the poses, and the frames as sent."""
    frames = [frame(unit, 50, rng)[0] for unit in UNITS]
    ids = VEHICLES[1].marker_ids
    bad = frames[unit_id]
    frames[unit_id] = bad._replace(readings=tuple(corrupt(r) if r.marker_id in ids else r for r in bad.readings))
    for f in frames:
        svc.on_frame(f, receive_ns=50)
    return svc.tick(50), frames


def _kept_everything(svc, frames) -> float:
    """Position error (m) of vehicle 1's pose from every reading of frames, no reading left out."""
    ids = VEHICLES[1].marker_ids
    uv, area = observations([SimpleNamespace(unit_id=f.unit_id, **r._asdict()) for f in frames for r in f.readings],
                            range(len(UNITS)), ids)
    return float(np.linalg.norm(estimate_pose(svc.rig, uv, area, svc.layout, svc.method).position - POSES[1][0]))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_corrupted_reading_is_left_out_and_the_pose_kept(seed):
    """Unit 1's reading of vehicle 1's front marker off by 40 px in u (a flipped bit; with it the pose is
    25 mm or more off, and inconsistent): both poses come, within 15 mm, that one reading rejected, no pose
    refused; unit 1 gets a predicted window for that marker, within a pixel of its true projection, and for
    nothing else. A 3 px error, which the whole pose's variance test lets through, is left out the same way."""
    front = VEHICLES[1].marker_ids[0]
    for error_px in (40.0, 3.0):
        svc, rng = _settled_service(seed)
        poses, frames = _solve_with(svc, rng, 1, lambda r: r._replace(u=r.u + error_px) if r.marker_id == front else r)
        assert sorted(e.system_id for e in poses) == [1, 2]
        assert all(np.linalg.norm(errors(e)[:3]) < 0.015 for e in poses)
        assert svc.stats["rejected_readings"] == 1 and svc.stats["inconsistent"] == 0
        if error_px == 40.0:
            assert _kept_everything(svc, frames) > 0.025
        (answer,) = [w for w in svc.windows if w.unit_id == 1]
        assert [w.marker_id for w in answer.windows] == [front]
        position, rotation = POSES[1]
        truth = UNITS[1].project(position + VEHICLES[1].markers_body @ rotation.T)[0]
        assert math.dist((answer.windows[0].u, answer.windows[0].v), truth) < 1.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_unit_reading_nonsense_is_left_out(seed):
    """Unit 2's four readings of vehicle 1 anywhere on the panel (a unit locked on reflections; with them the
    pose is metres off): vehicle 1's pose from the other units' within 15 mm, those four readings rejected."""
    svc, rng = _settled_service(seed)
    poses, frames = _solve_with(svc, rng, 2, lambda r: r._replace(u=float(rng.uniform(0, 320)),
                                                                  v=float(rng.uniform(0, 240))))
    assert sorted(e.system_id for e in poses) == [1, 2]
    assert all(np.linalg.norm(errors(e)[:3]) < 0.015 for e in poses)
    assert svc.stats["rejected_readings"] == 4 and svc.stats["inconsistent"] == 0
    assert _kept_everything(svc, frames) > 0.1


def test_clean_readings_are_rarely_left_out():
    """1000 instants of two vehicles, 32 readings each: at most 5 of the 32000 readings rejected (the w-test's
    nominal rate is 1e-6 a reading; whole-pixel windows make the tails heavier)."""
    svc, rng = service(), np.random.default_rng(8)
    for n in range(1000):
        assert len(_instant(svc, n, rng, receive_ns=n)) == 2
    print(f"\nrejected {svc.stats['rejected_readings']} of 32000 clean readings")
    assert svc.stats["rejected_readings"] <= 5


def test_a_frame_stamped_ahead_waits_for_its_instant():
    """During instant 10 a copy of unit 1's frame stamped instant 11 arrives (a flipped bit in the stamp, a
    replay). At instant 10's deadline it is not solved: it waits for its instant's other frames. With them,
    instant 11 is solved from all four units (the copy standing for unit 1, its own frame a duplicate), both
    poses, no frame late, every unit answered. A lone frame stamped ahead is solved MINORITY_DEADLINE_NS after
    it came."""
    svc, rng = service(), np.random.default_rng(9)
    ms = 1_000_000
    for n in range(10):
        assert len(_instant(svc, n, rng, receive_ns=n * 20 * ms)) == 2
    copy = frame(UNITS[1], 10, rng)[0]._replace(time_ns=11 * PERIOD_NS)
    svc.on_frame(copy, receive_ns=200 * ms)
    assert len(_instant(svc, 10, rng, receive_ns=200 * ms)) == 2
    assert svc.tick(200 * ms + DEADLINE_NS) == [] and svc.next_deadline_ns() == 200 * ms + MINORITY_DEADLINE_NS
    svc.windows.clear()
    poses = _instant(svc, 11, rng, receive_ns=220 * ms)
    assert [e.time_ns for e in poses] == [11 * PERIOD_NS] * 2 and all(e.seen == 0xFFFF for e in poses)
    assert svc.stats["late_frames"] == 0 and svc.stats["duplicate_frames"] == 1 and svc.stats["partial_instants"] == 0
    assert sorted(w.unit_id for w in svc.windows) == [0, 1, 1, 2, 3]  # unit 1's two frames of instant 11
    svc.on_frame(frame(UNITS[0], 13, rng)[0], receive_ns=230 * ms)
    assert svc.tick(230 * ms + MINORITY_DEADLINE_NS - 1) == []
    svc.tick(230 * ms + MINORITY_DEADLINE_NS)
    assert svc.stats["partial_instants"] == 1 and svc.next_deadline_ns() is None


def test_an_implausible_time_is_dropped_and_cannot_stop_the_poses():
    """A first frame stamped 2^64 - 1, then frames an hour ahead, 2^63 and 10 s behind the newest, each among
    good instants: every one is counted and dropped, and the good instant right after it gets both poses."""
    svc, rng = service(), np.random.default_rng(5)
    bad = frame(UNITS[0], 0, rng)[0]
    svc.on_frame(bad._replace(time_ns=2**64 - 1), receive_ns=0)
    assert svc.tick(0) == [] and svc.stats["bad_times"] == 1
    n = 500  # the units' clock at 10 s
    for k, time_ns in enumerate([n * PERIOD_NS + 3_600 * 10**9, 2**63, (n - 500) * PERIOD_NS]):
        assert len(_instant(svc, n, rng, receive_ns=n * 1_000_000)) == 2
        svc.on_frame(bad._replace(time_ns=time_ns), receive_ns=n * 1_000_000)
        assert svc.tick(n * 1_000_000) == [] and svc.stats["bad_times"] == 2 + k
        n += 1
        poses = _instant(svc, n, rng, receive_ns=n * 1_000_000)
        assert [e.time_ns for e in poses] == [n * PERIOD_NS] * 2
        assert all(np.linalg.norm(errors(e)[:3]) < 0.015 for e in poses)
        n += 1
    assert svc.stats["late_frames"] == 0 and svc.stats["resyncs"] == 0


def test_a_pause_and_a_restart_of_the_units_clock():
    """The units pause 5 s (caller's clock) and go on where their clock is: poses at once. Their clock then
    restarts from 0: those frames are late until a second of the caller's clock has passed without a frame
    taken, then the service takes the new time base (one resync) and the poses come again."""
    svc, rng = service(), np.random.default_rng(6)
    ms = 1_000_000
    for n in range(100, 110):
        assert len(_instant(svc, n, rng, receive_ns=n * 20 * ms)) == 2
    taken_ns = (109 * 20 + 5_000) * ms
    assert len(_instant(svc, 360, rng, receive_ns=taken_ns)) == 2  # 5 s later on both clocks
    for k in range(50):  # 20 ms apart, the last one second after the last frame taken
        assert _instant(svc, k, rng, receive_ns=taken_ns + (k + 1) * 20 * ms) == []
    assert svc.stats["resyncs"] == 0 and svc.stats["late_frames"] + svc.stats["bad_times"] == 4 * 50
    poses = _instant(svc, 50, rng, receive_ns=taken_ns + 1_001 * ms)
    assert [e.time_ns for e in poses] == [50 * PERIOD_NS] * 2 and svc.stats["resyncs"] == 1


def test_absurd_pixels_are_no_pose_and_do_not_poison_the_next():
    """300 instants of on-panel nonsense (random centres, every marker at one pixel, the panel's corners, areas
    1 and 65535): no exception, no pose sent from them (each counted inconsistent or unresolved); then real
    frames: both poses at once, within their noise, with the covariance of before."""
    svc, rng = service(), np.random.default_rng(7)
    before = _instant(svc, 0, rng, receive_ns=0)
    ids = [m for sid in VEHICLES for m in VEHICLES[sid].marker_ids]
    for n in range(1, 301):
        for unit in UNITS:
            kind = n % 3
            uv = (rng.uniform([0, 0], [320, 240], (8, 2)) if kind == 0 else np.full((8, 2), 100.0) if kind == 1
                  else rng.choice([0.0, 320.0], (8, 2)) * [1.0, 0.75])
            areas = rng.choice([1, 65535], 8)
            svc.on_frame(ReadingsFrame(unit.unit_id, n, n * PERIOD_NS, tuple(
                MarkerReading(m, float(u), float(v), int(a)) for m, (u, v), a in zip(ids, uv, areas))), n)
        svc.tick(n)
    assert svc.stats["poses"] - len(before) <= 3  # chance fits of 8 random markers, if any
    assert svc.stats["inconsistent"] > 0 and svc.stats["unresolved"] > 0
    poses = _instant(svc, 301, rng, receive_ns=301)
    assert [e.time_ns for e in poses] == [301 * PERIOD_NS] * 2
    assert all(np.linalg.norm(errors(e)[:3]) < 0.015 for e in poses)
    for a, b in zip(sorted(before, key=lambda e: e.system_id), sorted(poses, key=lambda e: e.system_id)):
        assert np.sqrt(np.diag(b.covariance)) == pytest.approx(np.sqrt(np.diag(a.covariance)), rel=0.5)
