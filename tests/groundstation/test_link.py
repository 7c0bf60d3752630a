"""The ground station's link and state layers, without a browser, against in-process SITL vehicles on
real loopback sockets: vehicles appear by system id, state arrives in K_E, parameters download and sets
are confirmed only by the vehicle's echo, commands report their COMMAND_ACK."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from groundstation.link import GroundLink
from groundstation.vehicle_state import SERIES
from quadstack.bench.harness import free_base_port
from quadstack.sitl import Sitl, spawn_positions

NOW_PER_STEP = 0.01  # the test's ground-station clock follows simulated time


@pytest.fixture
def setup(tmp_path):
    statuses = []
    link = GroundLink(("127.0.0.1", 0), on_status=lambda sid, line: statuses.append((sid, line.text)))
    sitl = Sitl(2, speed=0.0, gcs=[f"udp:127.0.0.1:{link.address[1]}"], base_port=free_base_port(2), data_dir=tmp_path)
    clock = {"t": 0.0}

    def run(seconds: float):
        for _ in range(int(seconds * 100)):
            sitl.step()
            clock["t"] += NOW_PER_STEP
            link.poll(clock["t"])

    yield link, sitl, run, clock, statuses
    sitl.close()
    link.close()


def test_vehicles_appear_with_their_state_in_world_frame(setup):
    """Two vehicles, system ids 1 and 2, at their spawn points (K_E, from LOCAL_POSITION_NED), on the
    ground, disarmed, in HOLD, positioning and estimator healthy, no packet lost on loopback."""
    link, sitl, run, _, _ = setup
    run(3.0)
    assert sorted(link.vehicles) == [1, 2]
    for sid, (x, y) in zip((1, 2), spawn_positions(2)):
        s = link.vehicles[sid].state
        np.testing.assert_allclose(s.position[:2], [x, y], atol=0.02)
        assert s.position[2] == pytest.approx(0.08, abs=0.02)
        assert not s.armed and s.mode == "HOLD" and s.landed == "on ground"
        assert s.positioning_ok and s.estimator_ok and s.prearm_ok
        assert s.battery_voltage == pytest.approx(16.8, abs=0.1)
        assert abs(s.attitude[0]) < 0.02 and abs(s.attitude[1]) < 0.02
        assert s.received > 100 and s.lost == 0


def test_parameter_download_and_confirmed_sets(setup):
    """Download all with progress to 1.0, values equal the vehicle's registry; a set is confirmed by the
    echo within 2 control periods; an out-of-range set is reported refused and the value stays."""
    link, sitl, run, clock, _ = setup
    run(0.5)
    v = link.vehicles[1]
    v.params.download(clock["t"])
    run(0.2)
    registry = sitl.vehicles[0].vehicle.stack.params
    assert v.params.complete and v.params.progress == 1.0 and len(v.params.values) == len(registry)
    for name, p in v.params.values.items():
        assert p.value == pytest.approx(registry[name], rel=1e-6)
        assert p.index == registry.index(name)
    results = []
    v.params.set("BS_POS_A1", 0.8, clock["t"], lambda ok, why: results.append((ok, why, clock["t"])))
    start = clock["t"]
    run(0.05)
    assert results and results[0][0] and results[0][2] - start <= 0.02 + 1e-9
    assert registry["BS_POS_A1"] == pytest.approx(0.8)
    v.params.set("BS_POS_A1", 1000.0, clock["t"], lambda ok, why: results.append((ok, why, clock["t"])))
    run(0.05)
    assert results[1][0] is False and registry["BS_POS_A1"] == pytest.approx(0.8)
    v.params.set("BS_FULL_MODEL", 0, clock["t"], lambda ok, why: results.append((ok, why, clock["t"])))
    run(0.05)
    assert results[2][0] and registry["BS_FULL_MODEL"] == 0  # an INT32, bytewise both ways


def test_commands_report_their_ack_and_fly(setup):
    """Arm and take off through the command client: ACCEPTED results, the vehicle climbs in the state,
    the other vehicle stays disarmed; STATUSTEXT lines arrive; an unsupported command says so."""
    link, sitl, run, clock, statuses = setup
    run(3.0)
    v = link.vehicles[2]
    results = []
    v.commands.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], clock["t"], lambda r, t: results.append(t))
    run(0.1)
    v.commands.command(M.MAV_CMD_NAV_TAKEOFF, [math.nan] * 6 + [1.5], clock["t"], lambda r, t: results.append(t))
    run(8.0)
    assert results == ["accepted", "accepted"]
    assert v.state.armed and v.state.position[2] > 1.4 and v.state.landed == "in air"
    # the vehicle's setpoint (POSITION_TARGET_LOCAL_NED) is the prefilter's reference, in K_E
    reference = sitl.vehicles[1].vehicle.stack.prefilter.state[0, :3]
    np.testing.assert_allclose(v.state.setpoint, reference, atol=0.01)
    for series in SERIES:  # every tuning-plot series has recent samples in flight
        t, value = v.state.series[series][-1]
        assert t > 10.0 and np.all(np.isfinite(value)), series
    stack = sitl.vehicles[1].vehicle.stack
    _, thrust = v.state.series["thrust"][-1]
    _, thrust_sp = v.state.series["thrust_sp"][-1]
    assert thrust * stack.max_lift == pytest.approx(stack.control.mass * 9.81, rel=0.05)  # hovering: f = m g
    assert thrust_sp == pytest.approx(thrust, rel=0.05)
    _, attitude_sp = v.state.series["attitude_sp"][-1]
    assert attitude_sp[2] == pytest.approx(stack.output.attitude_ref[2], abs=0.01)  # yaw, ENU
    assert not link.vehicles[1].state.armed
    assert (2, "armed") in statuses and (2, "mode TAKEOFF") in statuses
    v.commands.command(M.MAV_CMD_DO_FENCE_ENABLE, [1], clock["t"], lambda r, t: results.append(t))
    run(0.1)
    assert results[-1] == "unsupported"


def test_a_poll_reads_at_most_the_datagrams_it_is_given():
    """A steady stream cannot keep one poll reading: the rest waits for the next (a formation run's setpoints
    go out between polls)."""
    import socket

    link = GroundLink(("127.0.0.1", 0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = M.MAVLink(None, srcSystem=3, srcComponent=1)
    try:
        for k in range(5):
            sender.sendto(mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav),
                          link.address)
        received = []
        for _ in range(200):  # the datagrams arrive on loopback within a few polls
            received.append(link.poll(0.0, max_datagrams=2))
            if sum(received) == 5:
                break
        assert sum(received) == 5 and max(received) == 2
    finally:
        sender.close()
        link.close()
