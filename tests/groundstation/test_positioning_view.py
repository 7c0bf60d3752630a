"""The positioning service in the ground station (groundstation/positioning_view.py): the link hands its
messages over without taking it for a vehicle, its health is read from them, and the rays join each unit to
the markers it reports, at the vehicle's pose."""

import math
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.rotations import quat_from_euler, rot_from_quat
from groundstation.link import GroundLink
from groundstation.positioning_view import MARKERS_BODY, RAYS_REDRAW_S, PositioningHealth, PositioningView, rays
from groundstation.scene import SENSOR_UNITS

SERVICE = M.MAVLink(None, srcSystem=200, srcComponent=M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
VEHICLE = M.MAVLink(None, srcSystem=1, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)


def _service(*msgs):
    """The service's messages as a receiver decodes them."""
    return [M.MAVLink(None).parse_buffer(m.pack(SERVICE))[0] for m in msgs]


def test_the_link_routes_the_service_and_keeps_it_out_of_the_vehicles():
    heard = []
    link = GroundLink(("127.0.0.1", 0), on_component=lambda msg, now: heard.append(msg.get_type()))
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        out.sendto(SERVICE.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                   .pack(SERVICE), link.address)
        out.sendto(SERVICE.named_value_int_encode(0, b"SEEN_1", 5).pack(SERVICE), link.address)
        out.sendto(VEHICLE.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(VEHICLE),
                   link.address)
        end = time.monotonic() + 30  # wall seconds, ends on the condition: generous for a loaded machine
        while (len(heard) < 2 or 1 not in link.vehicles) and time.monotonic() < end:
            link.poll()
            time.sleep(0.01)
    finally:
        out.close()
        link.close()
    assert heard == ["HEARTBEAT", "NAMED_VALUE_INT"] and list(link.vehicles) == [1]


def test_health_from_the_service_messages():
    health = PositioningHealth()
    assert health.markdown(0.0) == "positioning service: not heard"
    other = M.MAVLink(None).parse_buffer(VEHICLE.named_value_float_encode(0, b"POS_HZ", 1.0).pack(VEHICLE))[0]
    assert not health.handle(other, 0.0) and math.isnan(health.rate_hz)
    for msg in _service(SERVICE.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                        SERVICE.named_value_float_encode(0, b"POS_HZ", 49.5),
                        SERVICE.named_value_float_encode(0, b"POS_LAT_MS", 2.25),
                        SERVICE.named_value_float_encode(0, b"HZ_3", 50.0),
                        SERVICE.named_value_float_encode(0, b"LAT_MS_3", 1.5),
                        SERVICE.named_value_int_encode(0, b"SEEN_3", 0b0001_0000_0011)):
        assert health.handle(msg, 10.0)
    v = health.vehicles[3]
    assert (health.system_id, health.rate_hz, health.latency_ms) == (200, 49.5, 2.25)
    assert (v.rate_hz, v.latency_ms, v.seen, v.seen_s) == (50.0, 1.5, 0b1_0000_0011, 10.0)
    assert v.markers_seen() == 2  # markers 0 and 1; unit 2 sees marker 0 again
    assert "| 3 | 50.0 Hz | 1.50 ms | 2/4 | 3 |" in health.markdown(11.0)
    assert "rejected" not in health.markdown(11.0)
    for msg in _service(SERVICE.named_value_int_encode(0, b"REJ_WIRE", 7),
                        SERVICE.named_value_int_encode(0, b"LATE", 2),
                        SERVICE.named_value_int_encode(0, b"REJ_TIME", 1)):
        assert health.handle(msg, 12.0)
    assert list(health.vehicles) == [3]  # no vehicle "WIRE" or "TIME"
    assert "frames rejected: 7 malformed, 1 implausible time, 0 unknown unit, 2 late" in health.markdown(12.0)
    assert "outliers" not in health.markdown(12.0)
    for msg in _service(SERVICE.named_value_int_encode(0, b"REJ_READ", 4)):
        assert health.handle(msg, 13.0)
    assert list(health.vehicles) == [3] and "readings left out as outliers: 4" in health.markdown(13.0)


def test_rays_join_the_units_to_the_markers_they_see():
    """Bit 4 s + m: unit s to marker m placed at the vehicle's pose (K_E)."""
    position, q = np.array([0.5, -0.2, 1.5]), quat_from_euler(0.1, -0.05, 1.0)
    markers = position + MARKERS_BODY @ rot_from_quat(q).T
    segments, owners = rays(SENSOR_UNITS, {4: (position, q)}, {4: 1 << (4 * 1 + 2) | 1 << (4 * 3 + 0)})
    np.testing.assert_allclose(segments, [[SENSOR_UNITS[1], markers[2]], [SENSOR_UNITS[3], markers[0]]])
    assert owners == [4, 4]
    assert rays(SENSOR_UNITS, {}, {4: 0xFFFF})[0].shape == (0, 2, 3)  # no pose yet: nothing to draw


class FakeScene:
    def __init__(self):
        self.drawn = []

    def add_line_segments(self, name, points, colors, thickness):
        self.drawn.append((name, points.shape, colors.shape))
        scene = self

        class Handle:
            def remove(self):
                scene.drawn.append(("removed",))
        return Handle()


def test_the_view_redraws_at_most_ten_times_a_second_and_drops_stale_rays():
    scene = FakeScene()
    view = PositioningView(scene)
    view.handle(_service(SERVICE.named_value_int_encode(0, b"SEEN_1", 0xFFFF))[0], 0.0)
    poses = {1: (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))}
    view.draw(poses, 0.0)
    view.draw(poses, RAYS_REDRAW_S / 2)
    assert scene.drawn == [("/positioning/rays", (16, 2, 3), (16, 2, 3))]
    view.draw(poses, 10.0)  # SEEN is 10 s old: the service has gone
    assert scene.drawn[-1] == ("removed",)
