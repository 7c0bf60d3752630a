"""The service's sockets (positioning/service_link.py) on loopback: VISION_POSITION_ESTIMATE in NED from the
service's own identity, an answer to every unit frame, health to the ground station; and two workers behind
a Relay answering each frame once, with both workers' windows."""

import math
import socket
import struct
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from scipy.spatial.transform import Rotation

from frames.ned import enu_to_ned
from positioning.camera import default_units
from positioning.readings_wire import MarkerReading, ReadingsFrame, WindowsFrame, decode, encode
from positioning.service import PositioningService
from positioning.service_link import SERVICE_COMPONENT_ID, SERVICE_SYSTEM_ID, Relay, ServiceLink
from sim.sensor_units import corner_units, thesis_vehicle

POSES = {1: (np.array([0.8, 1.1, 2.2]), Rotation.from_euler("z", 0.7).as_matrix()),
         2: (np.array([-1.0, -0.4, 1.0]), Rotation.from_euler("z", -2.0).as_matrix())}


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.01)
    return s


def _frames(n: int, drop_unit0: bool = False) -> list[bytes]:
    """The four units' datagrams of instant n; unit 0 without vehicle 2's front marker if drop_unit0."""
    rng = np.random.default_rng(n)
    out = []
    for unit in corner_units():
        readings = [MarkerReading(r.marker_id, r.u, r.v, r.area) for sid, (p, R) in POSES.items()
                    for r in unit.observe(None, thesis_vehicle(sid - 1), p, R, rng)[0]]
        if drop_unit0 and unit.unit_id == 0:
            readings = [r for r in readings if r.marker_id != thesis_vehicle(1).marker_ids[0]]
        out.append(encode(ReadingsFrame(unit.unit_id, n, n * 20_000_000, tuple(readings))))
    return out


def _drain(sock) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except (socket.timeout, BlockingIOError):
            return out


def _serve_instant(link: ServiceLink, unit, n: int) -> list:
    """Send instant n's four unit frames and step the service until it has answered each (the answers, decoded);
    a wall-clock deadline bounds only a failure."""
    frames = _frames(n)
    for data in frames:
        unit.sendto(data, link.address)
    answers, end = [], time.monotonic() + 60
    while len(answers) < len(frames):
        assert time.monotonic() < end, f"instant {n}: {len(answers)} of {len(frames)} frames answered"
        link.step(max_wait_s=0.05)
        answers += [decode(d) for d in _drain(unit)]
    return answers


def _service(vehicles: dict, gcs) -> ServiceLink:
    core = PositioningService(default_units(), {sid: thesis_vehicle(sid - 1).marker_ids for sid in vehicles})
    return ServiceLink(core, ("127.0.0.1", 0), {sid: s.getsockname() for sid, s in vehicles.items()},
                       [gcs.getsockname()])


def test_poses_answers_and_health_on_loopback():
    cars, gcs, unit = {1: _socket(), 2: _socket()}, _socket(), _socket()
    link = _service(cars, gcs)
    mav = M.MAVLink(None)
    try:
        answers = [a for n in range(3) for a in _serve_instant(link, unit, n)]
        for sid, car in cars.items():
            got = [m for d in _drain(car) for m in mav.parse_buffer(d) or []]
            assert sorted(m.get_type() for m in got) == ["HEARTBEAT"] + ["VISION_POSITION_ESTIMATE"] * 3
            got = [m for m in got if m.get_type() == "VISION_POSITION_ESTIMATE"]
            assert all((m.get_srcSystem(), m.get_srcComponent()) == (SERVICE_SYSTEM_ID, SERVICE_COMPONENT_ID)
                       for m in got)
            vpe = got[-1]
            assert vpe.usec == 2 * 20_000
            np.testing.assert_allclose([vpe.x, vpe.y, vpe.z], enu_to_ned(POSES[sid][0]), atol=0.01)
            yaw_enu = Rotation.from_matrix(POSES[sid][1]).as_euler("ZYX")[0]
            assert (vpe.yaw - (np.pi / 2 - yaw_enu) + np.pi) % (2 * np.pi) - np.pi == pytest.approx(0, abs=0.1)
            cov = np.array(vpe.covariance)
            assert len(cov) == 21 and np.all(cov[[0, 6, 11, 15, 18, 20]] > 0)  # the diagonal of the triangle
            assert np.sqrt(cov[[0, 6, 11]]).max() < 0.01 and np.sqrt(cov[[15, 18, 20]]).max() < np.radians(5)
        assert sorted((a.frame, a.unit_id) for a in answers) == [(n, s) for n in range(3) for s in range(4)]
        assert all(isinstance(a, WindowsFrame) and not a.windows for a in answers)  # every marker reported
        health = {m.name: m.value for d in _drain(gcs) for m in mav.parse_buffer(d) or []
                  if m.get_type().startswith("NAMED_VALUE")}
        assert health["SEEN_1"] == health["SEEN_2"] == 0xFFFF
        assert {"POS_HZ", "POS_LAT_MS", "HZ_1", "LAT_MS_1", "HZ_2", "LAT_MS_2"} <= set(health)
    finally:
        link.close()
        for s in [unit, gcs, *cars.values()]:
            s.close()


def test_two_workers_behind_a_relay():
    """Vehicle 1 in one worker, vehicle 2 in the other: both get their poses, each unit gets one answer per
    frame, and unit 0's answer carries the window worker 2 predicted for the marker it did not report."""
    cars, gcs, unit = {1: _socket(), 2: _socket()}, _socket(), _socket()
    workers = [_service({1: cars[1]}, gcs), _service({2: cars[2]}, gcs)]
    relay = Relay(("127.0.0.1", 0), [w.address for w in workers], units=4)
    mav = M.MAVLink(None)
    try:
        for data in _frames(0, drop_unit0=True):
            unit.sendto(data, relay.address)
        for _ in range(5):
            relay.step(max_wait_s=0.01)
            for w in workers:
                w.step(max_wait_s=0.01)
        for sid, car in cars.items():
            kinds = [m.get_type() for d in _drain(car) for m in mav.parse_buffer(d) or []]
            assert kinds.count("VISION_POSITION_ESTIMATE") == 1, (sid, kinds)
        answers = sorted((decode(d) for d in _drain(unit)), key=lambda a: a.unit_id)
        assert [a.unit_id for a in answers] == [0, 1, 2, 3]
        assert [w.marker_id for w in answers[0].windows] == [thesis_vehicle(1).marker_ids[0]]
        assert all(not a.windows for a in answers[1:])
    finally:
        relay.close()
        for w in workers:
            w.close()
        for s in [unit, gcs, *cars.values()]:
            s.close()


def _garbage(good: bytes) -> tuple[list[bytes], list[bytes], list[bytes]]:
    """From one unit's good datagram: (malformed ones, well-formed ones with an implausible time, one from an
    unknown unit), every header and record field broken in turn."""
    header, record = good[:19], good[19:31]
    body = good[19:]

    def with_header(**fields) -> bytes:
        names = ("magic", "version", "kind", "unit", "n", "frame", "time")
        values = dict(zip(names, struct.unpack("<2sBBBHIQ", header)))
        values.update(fields)
        return struct.pack("<2sBBBHIQ", *values.values()) + body

    def with_reading(u=None, v=None, area=None) -> bytes:
        marker, u0, v0, area0 = struct.unpack("<HffH", record)
        return header + struct.pack("<HffH", marker, u0 if u is None else u, v0 if v is None else v,
                                    area0 if area is None else area) + good[31:]
    malformed = [b"", good[:1], good[:18], header, good[:-1], good + b"\0", good + bytes(65000), bytes(len(good)),
                 with_header(magic=b"UQ"), with_header(version=0), with_header(version=1), with_header(version=255), with_header(kind=0),
                 with_header(kind=2), with_header(kind=255), with_header(n=0), with_header(n=255), with_header(n=65535),
                 with_header(n=(len(body) // 12) + 1)]
    for value in (math.nan, math.inf, -math.inf, -1.0, -1e30, 1e30, 3.4e38, 320.001 * 2):
        malformed += [with_reading(u=value), with_reading(v=value)]
    malformed += [with_reading(area=0), header + record + record + good[43:]]  # an empty window, a marker twice
    bad_times = [with_header(time=2**64 - 1), with_header(time=2**63), with_header(time=2**62),
                 with_header(time=struct.unpack("<Q", header[11:19])[0] + 3_600 * 10**9)]
    return malformed, bad_times, [with_header(unit=255)]


def test_garbage_in_every_field_is_counted_and_the_poses_go_on():
    """Three good instants; then every field of the units' datagram broken in turn (sizes, magic, version,
    kind, counts, NaN, inf, huge, negative and off-panel centres, an empty window, a duplicate marker, the times
    2^64 - 1, 2^63, 2^62 and an hour ahead, an unknown unit); then good frames: each pose of the next instant
    arrives at once, the health report counts every rejected frame by kind (REJ_WIRE, REJ_TIME, REJ_UNIT) and
    the console says so in one line."""
    cars, gcs, unit = {1: _socket(), 2: _socket()}, _socket(), _socket()
    now = [0]
    console = []
    core = PositioningService(default_units(), {sid: thesis_vehicle(sid - 1).marker_ids for sid in cars})
    link = ServiceLink(core, ("127.0.0.1", 0), {sid: s.getsockname() for sid, s in cars.items()},
                       [gcs.getsockname()], clock=lambda: now[0], console=console.append)
    mav = M.MAVLink(None)

    def instant(n: int, extra=()) -> list:
        for data in [*extra, *_frames(n)]:
            unit.sendto(data, link.address)
        deadline = time.monotonic() + 10.0
        poses = []
        while len(poses) < 2 and time.monotonic() < deadline:  # a busy machine: wait for the datagrams
            link.step(max_wait_s=0.05)
            poses += [m for car in cars.values() for d in _drain(car) for m in mav.parse_buffer(d) or []
                      if m.get_type() == "VISION_POSITION_ESTIMATE"]
        now[0] += 20_000_000
        return poses
    try:
        for n in range(3):
            assert len(instant(n)) == 2
        malformed, bad_times, unknown = _garbage(_frames(3)[0])
        for n, data in enumerate([*malformed, *bad_times, *unknown]):
            poses = instant(3 + n, extra=[data])
            assert [m.usec for m in poses] == [(3 + n) * 20_000] * 2, n
        now[0] += 1_000_000_000  # the next health report
        link.step(max_wait_s=0.01)
        health = {m.name: m.value for d in _drain(gcs) for m in mav.parse_buffer(d) or []
                  if m.get_type() == "NAMED_VALUE_INT"}
        assert link.rejected() == {"REJ_WIRE": len(malformed), "REJ_TIME": len(bad_times), "REJ_UNIT": 1, "LATE": 0,
                                   "REJ_READ": 0}
        assert {k: health[k] for k in link.rejected()} == link.rejected()
        assert len(console) >= 1 and f"{len(malformed)} malformed" in console[-1] and "\n" not in console[-1]
    finally:
        link.close()
        for s in [unit, gcs, *cars.values()]:
            s.close()
