"""What a fleet's SITL adds to one vehicle's (quadstack/sitl.py): MAVLink system ids within the 254 a network has,
the loop's statistics (stepping apart from the rest), and the frame counting of `bench sitl`."""

import socket
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as M

from quadstack.bench.sitl import count_frames
from quadstack.sitl import MAX_SYSTEM_ID, Sitl, mavlink_system_id


def test_system_ids_stay_within_mavlinks_range_and_repeat_after_it():
    assert [mavlink_system_id(k) for k in (1, 2, 254, 255, 256, 1000)] == [1, 2, 254, 1, 2, 1000 - 3 * 254]
    assert {mavlink_system_id(k) for k in range(1, 1001)} == set(range(1, MAX_SYSTEM_ID + 1))


def test_the_loop_statistics_split_the_steps_time(tmp_path):
    """After reset_loop_stats, 50 steps of 3 vehicles: the steps counted are those, the stepping's and the rest's
    wall time add up to the steps' (busy) time, and so do their CPU times."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        base = probe.getsockname()[1]
    sitl = Sitl(3, speed=0.0, gcs=["udp:127.0.0.1:9"], base_port=base + 100, data_dir=tmp_path)
    try:
        sitl.step()  # compiles or loads the kernels: not counted
        sitl.reset_loop_stats()
        for _ in range(50):
            sitl.step()
        stats = sitl.loop_stats(wall_s=1.0)
    finally:
        sitl.close()
    assert stats["steps"] == 50 and stats["late_steps"] == 0 and stats["realtime_factor"] == 0.5
    busy_us = sitl.busy_ns / 1e3 / (50 * 3)
    assert stats["stepping_us_per_vehicle_step"] + stats["rest_us_per_vehicle_step"] == pytest.approx(busy_us, abs=0.02)
    assert stats["stepping_us_per_vehicle_step"] > 0 and stats["rest_us_per_vehicle_step"] > 0
    cpu_us = sitl.busy_cpu_ns / 1e3 / (50 * 3)
    assert (stats["stepping_cpu_us_per_vehicle_step"] + stats["rest_cpu_us_per_vehicle_step"]
            == pytest.approx(cpu_us, abs=0.02))


def test_frames_are_counted_by_system_and_message_from_their_headers():
    """Two systems' frames in one datagram, one of them signed, with a stray byte between: each counted once."""
    one, two = M.MAVLink(None, srcSystem=1, srcComponent=1), M.MAVLink(None, srcSystem=2, srcComponent=1)
    two.signing.secret_key = bytes(32)
    two.signing.link_id = 0
    two.signing.timestamp = 1
    two.signing.sign_outgoing = True
    heartbeat = one.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(one)
    attitude = one.attitude_encode(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(one)
    signed = two.local_position_ned_encode(10, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0).pack(two)
    assert len(signed) == len(two.local_position_ned_encode(10, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0).pack(one)) + 13
    counts = Counter()
    count_frames(heartbeat + b"\x00" + signed + attitude, counts)
    assert counts == {(1, M.MAVLINK_MSG_ID_HEARTBEAT): 1, (2, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED): 1,
                      (1, M.MAVLINK_MSG_ID_ATTITUDE): 1}
