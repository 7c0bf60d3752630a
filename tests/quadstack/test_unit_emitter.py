"""The SITL's sensor units (quadstack/unit_emitter.py): the room the calibration simulates, one LED frequency
per marker across vehicles, occlusion by another vehicle's body, lockstep with the service, POS_SOURCE."""

import json
import socket

import numpy as np
import pytest

from positioning.readings_wire import ReadingsFrame, Window, WindowsFrame, decode, encode
from quadstack import unit_emitter
from quadstack.bench.harness import free_base_port
from quadstack.positioning_calibrate import ROOM_SEED, room_units, simulate_procedure
from quadstack.sitl import Sitl
from quadstack.unit_emitter import FRAME_PERIOD_NS, UnitEmitter, UnitLink, marker_frequencies, room_sensor_units
from sim import dynamics
from sim.sensor_units import UnitSpec


def state(position, yaw: float = 0.0) -> np.ndarray:
    x = np.zeros(dynamics.STATE_SIZE)
    x[dynamics.POS] = position
    x[dynamics.QUAT] = np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)
    return x


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_room_is_the_calibrated_one_and_frequencies_are_unique():
    """The SITL's units are the true units of the simulated calibration of ROOM_SEED; vehicle K's LEDs are
    2000 + 100 (4 (K - 1) + j) Hz, no frequency shared by two markers of 25 vehicles."""
    _, true_units, _ = simulate_procedure(ROOM_SEED, readings_per_vertex=3)
    for got, true in zip(room_units(), true_units, strict=True):
        np.testing.assert_array_equal(got.K, true.K)
        np.testing.assert_array_equal(got.R, true.R)
    assert marker_frequencies(1) == (2000, 2100, 2200, 2300) and marker_frequencies(3)[0] == 2800
    every = [f for k in range(1, 26) for f in marker_frequencies(k)]
    assert len(set(every)) == len(every)


def test_another_vehicle_hides_a_marker_and_the_unit_loses_it():
    """Vehicle 2's hub on the ray from vehicle 1's front marker to unit 0: unit 0 does not read that marker,
    the other units do; when vehicle 2 has gone the unit scans (acquire_frames frames without it), then reads
    it again."""
    units = room_sensor_units()
    emitter = UnitEmitter(units, [1, 2], seed=1)
    one = state([0.0, 0.0, 1.5])
    marker = one[dynamics.POS] + emitter.vehicles[1].markers_body[0]
    front = marker_frequencies(1)[0]
    blocking = state(marker + 0.4 * (units[0].c - marker))
    away = state([-2.0, 2.0, 0.5])

    def read(n, two):
        return {f.unit_id: {r.marker_id for r in f.readings} for f in emitter.frames(n * FRAME_PERIOD_NS, {1: one, 2: two})}
    for n in range(30):  # lock on every marker
        seen = read(n, away)
    assert all(front in ids for ids in seen.values())
    seen = read(30, blocking)
    assert front not in seen[0] and all(front in seen[s] for s in (1, 2, 3))
    scans = [front in read(31 + k, away)[0] for k in range(UnitSpec().acquire_frames + 1)]
    assert scans == [False] * UnitSpec().acquire_frames + [True]


def test_lockstep_with_the_service(monkeypatch):
    """The units wait for the service's answers once it has answered a frame in full, apply its predicted
    windows at the next frame, and stop waiting when it does not answer within SYNC_TIMEOUT_S."""
    monkeypatch.setattr(unit_emitter, "SYNC_TIMEOUT_S", 0.05)
    service = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    service.bind(("127.0.0.1", 0))
    service.settimeout(2.0)
    link = UnitLink(UnitEmitter(room_sensor_units(), [1], seed=1), service.getsockname())
    applied = []
    link.emitter.apply = lambda w: applied.append(w)  # what reaches the units
    x = {1: state([0.0, 0.0, 1.0])}
    try:
        link.step(10_000_000, x)  # not a frame instant
        link.step(FRAME_PERIOD_NS, x)
        frames, source = [], None
        for _ in range(4):
            data, source = service.recvfrom(65535)
            frames.append(decode(data))
        assert [f.unit_id for f in frames] == [0, 1, 2, 3] and all(isinstance(f, ReadingsFrame) for f in frames)
        assert not link.synced  # nobody has answered yet: the first frame is not waited for
        for f in frames:
            service.sendto(encode(WindowsFrame(f.unit_id, f.frame, f.time_ns, (Window(2000, 1.0, 2.0),))), source)
        link.step(FRAME_PERIOD_NS + 10_000_000, x)
        assert link.synced and len(applied) == 4
        link.step(2 * FRAME_PERIOD_NS, x)  # unanswered: waits 0.05 s, then gives up
        assert not link.synced and link.missed == 1
    finally:
        link.close()
        service.close()


@pytest.mark.parametrize("positioning", [True, False])
def test_pos_source(tmp_path, positioning):
    """With --positioning every vehicle starts with POS_SOURCE = 1 whatever its file says; without it, a
    file's POS_SOURCE = 1 is kept and warned about."""
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "vehicle-2.json").write_text(json.dumps({"POS_SOURCE": 1}))
    sitl = Sitl(2, speed=0.0, gcs=[], base_port=free_base_port(2), data_dir=tmp_path,
                positioning=f"udp:127.0.0.1:{free_port()}" if positioning else None)
    try:
        sources = [v.vehicle.stack.params["POS_SOURCE"] for v in sitl.vehicles]
        warned = [any("POS_SOURCE = 1" in w for w in v.load_warnings) for v in sitl.vehicles]
        assert sources == ([1, 1] if positioning else [0, 1])
        assert warned == [False, not positioning]
    finally:
        sitl.close()
