"""The ground station's link sending first (--connect udpout:): its 1 Hz HEARTBEAT goes to the target before
anything is heard, and once a vehicle answers from there, once a second to it as to any vehicle."""

import socket

from pymavlink.dialects.v20 import common as M

from groundstation.link import GroundLink


def _heartbeats(sock: socket.socket, mav: M.MAVLink) -> list:
    out = []
    while True:
        try:
            data = sock.recv(65535)
        except (socket.timeout, BlockingIOError):
            return out
        out += [m for m in mav.parse_buffer(data) or [] if m.get_type() == "HEARTBEAT"]


def test_the_target_gets_the_heartbeat_until_and_after_it_answers():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    link = GroundLink(("127.0.0.1", 0), target=vehicle.getsockname())
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        link.poll(now_s=0.0)
        first = mav.parse_buffer(vehicle.recv(65535))[0]  # waits up to 2 s: a busy machine
        assert first.get_type() == "HEARTBEAT" and (first.get_srcSystem(), first.get_srcComponent()) == (255, 190)
        link.poll(now_s=0.5)  # not due yet
        vehicle.settimeout(0.2)
        assert _heartbeats(vehicle, mav) == []
        vehicle.sendto(mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav),
                       link.address)
        for _ in range(100):  # until the vehicle's heartbeat is in
            link.poll(now_s=0.9)
            if 1 in link.vehicles:
                break
        assert link.vehicles[1].state.address == vehicle.getsockname()
        _heartbeats(vehicle, mav)  # the stream requests (COMMAND_LONG) it sends on first hearing the vehicle
        link.poll(now_s=1.0)
        assert len(_heartbeats(vehicle, mav)) == 1  # as vehicle 1, not once more as the target
    finally:
        link.close()
        vehicle.close()
