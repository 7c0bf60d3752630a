"""The vehicles of one instant in one compiled call (positioning/fleet_fit.py) against the per-vehicle path
(PositioningService(compiled=False), the reference): every decision, count and SEEN mask the same, and the poses,
covariances, variance factors and predicted windows within the tolerances below, on seeded instants of 1, 10 and
100 vehicles, on the corrupted and absurd readings of tests/positioning/test_service.py, and on the
fuzzer's hostile frames."""

import numpy as np
import pytest

from frames.rotations import quat_from_euler
from positioning.readings_wire import MarkerReading, ReadingsFrame, WireError, decode
from positioning.service import PositioningService
from quadstack.fuzz.readings_inputs import ReadingsInputs
from quadstack.positioning_calibrate import ROOM_SEED, room_units
from quadstack.unit_emitter import UnitEmitter, marker_frequencies, room_sensor_units
from sim import dynamics
from tests.positioning.test_service import UNITS, VEHICLES, frame, service

#: The compiled call's linear algebra is its own (explicit loops, another summation order than LAPACK's), so its
#: results agree with the reference's to rounding times the pose's conditioning: the penalty step's system weighs
#: pairs (c = 1e4, midpoints 1e5) against rays of mean weight 1, condition up to ~1e7, so eps 1e-16 on markers 2 m
#: from the origin becomes up to ~1e-9 m (measured on these sets: 7e-10 m, covariances 1e-9 relative). Tolerances
#: ten times that: poses 1e-8 m and 1e-8 (quaternions, rad), covariances and variance factors 1e-8 relative (to the
#: matrix's largest entry), window centres 1e-5 px (1e-8 m at 1 m is 3e-6 px through the units' 320 px optics;
#: measured 6e-9 px); every decision, count and SEEN mask identical.
POSE_TOLERANCE = 1e-8
RELATIVE_TOLERANCE = 1e-8
WINDOW_TOLERANCE_PX = 1e-5


def _pair(cameras, vehicles) -> tuple[PositioningService, PositioningService]:
    return (PositioningService(cameras, vehicles), PositioningService(cameras, vehicles, compiled=False))


def _relative(a, b) -> float:
    """The largest difference of two arrays over the largest magnitude of b."""
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-300))


def _tick_both(compiled, reference, now_ns: int) -> tuple[list, list, dict]:
    """Both services ticked and compared: the compiled one's poses and predicted-windows frames, and the
    largest differences (pose m and rad, covariance and variance relative, window px)."""
    got, want = compiled.tick(now_ns), reference.tick(now_ns)
    assert [(e.system_id, e.time_ns, e.seen, e.ready_ns) for e in got] == \
        [(e.system_id, e.time_ns, e.seen, e.ready_ns) for e in want]
    worst = dict.fromkeys(("pose", "covariance", "variance", "window"), 0.0)
    for a, b in zip(got, want):
        for name in ("position", "quaternion", "attitude"):
            worst["pose"] = max(worst["pose"], float(np.max(np.abs(getattr(a, name) - getattr(b, name)))))
        worst["covariance"] = max(worst["covariance"], _relative(a.covariance, b.covariance))
    assert compiled.stats == reference.stats and compiled.seen == reference.seen
    assert np.array_equal(np.isnan(compiled.variance), np.isnan(reference.variance))
    known = ~np.isnan(reference.variance)
    if known.any():
        worst["variance"] = float(np.max(np.abs(compiled.variance[known] - reference.variance[known])
                                         / reference.variance[known]))
    assert np.array_equal(compiled._outliers, reference._outliers)
    assert [w[:3] for w in compiled.windows] == [w[:3] for w in reference.windows]
    for a, b in zip(compiled.windows, reference.windows):
        assert [w.marker_id for w in a.windows] == [w.marker_id for w in b.windows]
        worst["window"] = max([worst["window"]] + [max(abs(p.u - q.u), abs(p.v - q.v))
                                                   for p, q in zip(a.windows, b.windows)])
    assert worst["pose"] <= POSE_TOLERANCE and worst["window"] <= WINDOW_TOLERANCE_PX, worst
    assert worst["covariance"] <= RELATIVE_TOLERANCE and worst["variance"] <= RELATIVE_TOLERANCE, worst
    windows = list(compiled.windows)
    compiled.windows.clear()
    reference.windows.clear()
    return got, windows, worst


def _fleet_states(vehicles: int, time_s: float) -> dict[int, np.ndarray]:
    """Vehicles on a grid 0.35 m apart, 1.2 to 1.8 m high, each its own seeded yaw, turning at 0.2 rad/s and
    drifting 5 cm to and fro."""
    side = int(np.ceil(np.sqrt(vehicles)))
    layout = np.random.default_rng(vehicles).random((vehicles, 2))
    states = {}
    for k in range(1, vehicles + 1):
        row, col = divmod(k - 1, side)
        x = np.zeros(dynamics.STATE_SIZE)
        x[dynamics.POS] = (0.35 * (col - (side - 1) / 2) + 0.05 * np.sin(time_s + k), 0.35 * (row - (side - 1) / 2),
                           1.2 + 0.6 * layout[k - 1, 0])
        x[dynamics.QUAT] = quat_from_euler(0.0, 0.0, 2 * np.pi * layout[k - 1, 1] + 0.2 * time_s)
        states[k] = x
    return states


@pytest.mark.parametrize("vehicles", [1, 10, 100])
def test_a_fleet_equals_one_vehicle_at_a_time(vehicles):
    """40 seeded instants of the room's units reading 1, 10 and 100 vehicles (from nothing tracked; hiding each
    other's markers, the units locking them again on the predicted windows): equal results, most vehicles
    posed, windows predicted."""
    ids = list(range(1, vehicles + 1))
    compiled, reference = _pair(room_units(ROOM_SEED), {k: marker_frequencies(k) for k in ids})
    emitter = UnitEmitter(room_sensor_units(), ids, seed=vehicles)
    poses = windows = 0
    worst = {}
    for n in range(40):
        for f in emitter.frames(n * 20_000_000, _fleet_states(vehicles, n * 0.02)):
            compiled.on_frame(f, n)
            reference.on_frame(f, n)
        got, answers, difference = _tick_both(compiled, reference, n)
        worst = {name: max(worst.get(name, 0.0), value) for name, value in difference.items()}
        for answer in answers:
            emitter.apply(answer)
        poses += len(got)
        windows += sum(len(a.windows) for a in answers)
    print(f"\n{vehicles} vehicles: {poses} poses, {windows} predicted windows, largest differences {worst}")
    assert poses >= 0.5 * 40 * vehicles and (windows > 0 or vehicles == 1)


def _corrupted(n: int, rng, unit_id: int, corrupt) -> list[ReadingsFrame]:
    """test_service's instant n with unit unit_id's readings of vehicle 1 through corrupt."""
    frames = [frame(unit, n, rng)[0] for unit in UNITS]
    bad = frames[unit_id]
    frames[unit_id] = bad._replace(readings=tuple(corrupt(r) if r.marker_id in VEHICLES[1].marker_ids else r
                                                  for r in bad.readings))
    return frames


def _absurd(n: int, rng) -> list[ReadingsFrame]:
    """test_service's on-panel nonsense: random centres, every marker at one pixel, the panel's corners."""
    ids = [m for sid in VEHICLES for m in VEHICLES[sid].marker_ids]
    frames = []
    for unit in UNITS:
        uv = (rng.uniform([0, 0], [320, 240], (8, 2)) if n % 3 == 0 else np.full((8, 2), 100.0) if n % 3 == 1
              else rng.choice([0.0, 320.0], (8, 2)) * [1.0, 0.75])
        frames.append(ReadingsFrame(unit.unit_id, n, n * 20_000_000, tuple(
            MarkerReading(m, float(u), float(v), int(a)) for m, (u, v), a in zip(ids, uv, rng.choice([1, 65535], 8)))))
    return frames


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_outlying_and_absurd_readings_are_decided_alike(seed):
    """After 50 clean instants: a reading 40 px off, one 3 px off, a unit reading nonsense (each rejected), 60
    instants of absurd pixels (inconsistent, unresolved, the average forgotten after 25), then clean ones again:
    every decision and count the same."""
    compiled, reference = _pair(service().cameras, {sid: v.marker_ids for sid, v in VEHICLES.items()})
    rng = np.random.default_rng(seed)
    front = VEHICLES[1].marker_ids[0]
    plan = ([lambda n: [frame(unit, n, rng)[0] for unit in UNITS]] * 50
            + [lambda n: _corrupted(n, rng, 1, lambda r: r._replace(u=r.u + 40.0) if r.marker_id == front else r),
               lambda n: _corrupted(n, rng, 1, lambda r: r._replace(u=r.u + 3.0) if r.marker_id == front else r),
               lambda n: _corrupted(n, rng, 2, lambda r: r._replace(u=float(rng.uniform(0, 320)),
                                                                     v=float(rng.uniform(0, 240))))]
            + [lambda n: _absurd(n, rng)] * 60 + [lambda n: [frame(unit, n, rng)[0] for unit in UNITS]] * 10)
    for n, make in enumerate(plan):
        for f in make(n):
            compiled.on_frame(f, n)
            reference.on_frame(f, n)
        _tick_both(compiled, reference, n)
    stats = compiled.stats
    print(f"\nseed {seed}: {stats}")
    assert stats["rejected_readings"] >= 6 and stats["inconsistent"] >= 25 and stats["unresolved"] > stats["inconsistent"]


def test_the_fuzzers_hostile_frames_are_decided_alike():
    """3000 datagrams of the fuzzer's seeded instants (hostile frames among the good ones), decoded as the
    service's loop does: the same poses, windows and counts."""
    compiled, reference = _pair(service().cameras, {sid: v.marker_ids for sid, v in VEHICLES.items()})
    instant = None
    for _, d in zip(range(3000), ReadingsInputs(5).instants()):
        if instant is not None and d.instant != instant:
            _tick_both(compiled, reference, instant * 20_000_000 + compiled.deadline_ns)
        instant = d.instant
        try:
            msg = decode(d.data)
        except WireError:
            continue
        if isinstance(msg, ReadingsFrame):
            compiled.on_frame(msg, d.receive_ns)
            reference.on_frame(msg, d.receive_ns)
    print(f"\n{compiled.stats}")
    assert compiled.stats["poses"] > 100 and compiled.stats["unknown_markers"] > 0


def test_a_service_of_no_vehicles_answers_and_counts():
    """No vehicles: every frame answered without windows, its readings counted as unknown markers."""
    svc = PositioningService(service().cameras, {})
    for unit in UNITS:
        svc.on_frame(frame(unit, 0, np.random.default_rng(1))[0], 0)
    assert svc.tick(0) == [] and svc.stats["unknown_markers"] == 32 and svc.stats["instants"] == 1
    assert [(w.unit_id, w.windows) for w in svc.windows] == [(s, ()) for s in range(len(UNITS))]
