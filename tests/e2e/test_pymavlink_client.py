"""End to end with pymavlink's own connection object as the ground station, opened the way MAVProxy opens
its master (`udpin:`, system 255, component 190), against `quadstack sitl` in its own process."""

import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sitl_helpers import free_udp_port, stop_process

from flightstack.params import PARAMETERS

M = mavutil.mavlink
GCS_SYS, GCS_COMP = 255, 190
NAN = float("nan")


def _as_int(wire: float) -> int:
    """PX4's bytewise encoding: an INT32 parameter's bits travel in PARAM_VALUE's float."""
    return struct.unpack("<i", struct.pack("<f", wire))[0]


def _f32(x: float) -> float:
    return float(np.float32(x))


class Gcs:
    """A mavutil connection plus what a GCS does in the background: a HEARTBEAT every second of wall time
    (without it the vehicle's link-loss failsafe may act) and a log of every STATUSTEXT. Its socket holds 2 MiB
    (the kernel doubles the 1 MiB asked): at speed 8 the vehicle sends about 700 datagrams per wall second (89 per
    simulated second, measured), which the default 208 kB buffer holds for a fraction of a second of this process
    left unscheduled on a loaded machine (the losses show as RcvbufErrors in /proc/net/snmp); the test is about
    the vehicle, not this socket."""

    def __init__(self, port: int):
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=GCS_SYS,
                                            source_component=GCS_COMP)
        self.m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.texts: list[str] = []
        self.last_boot_ms = 0  # the vehicle's clock, from the last message that carried time_boot_ms
        self._beat = -math.inf

    def beat(self) -> None:
        if time.monotonic() - self._beat >= 1.0:
            self._beat = time.monotonic()
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def messages(self, timeout: float):
        """Every message that arrives within `timeout` wall seconds."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            self.beat()
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.1))
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)
            if hasattr(msg, "time_boot_ms"):
                self.last_boot_ms = msg.time_boot_ms
            yield msg

    def wait(self, kind: str, condition=lambda m: True, timeout: float = 10.0):
        for msg in self.messages(timeout):
            if msg.get_type() == kind and condition(msg):
                return msg
        return None

    def command(self, command: int, *params: float, timeout: float = 15.0):
        """COMMAND_LONG to system 1 / component 1; its COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda a: a.command == command, timeout)

    def param_value(self, condition, timeout: float = 10.0):
        return self.wait("PARAM_VALUE", condition, timeout)


@pytest.fixture
def gcs_and_sitl(start_sitl):
    def start(speed: float):
        port = free_udp_port()
        sitl = start_sitl(speed=speed, gcs_ports=[port])
        gcs = Gcs(port)
        hb = gcs.m.wait_heartbeat(timeout=60)
        assert hb is not None, "no HEARTBEAT within 60 s"
        return gcs, sitl, hb
    return start


def test_identity_and_every_parameter(gcs_and_sitl):
    """HEARTBEAT says PX4 quadrotor and pymavlink's own decoder names the mode; PARAM_REQUEST_LIST returns
    every parameter once (indices 0..count-1, unique names, the registry's declared defaults on a fresh
    data dir, INT32 bytewise), and each equals what PARAM_REQUEST_READ by name and by index returns, bit for
    bit (a vehicle answers one parameter one way only); PARAM_SET is echoed, an out-of-range one echoes the
    old value with a STATUSTEXT and a PARAM_ERROR addressed to us."""
    gcs, sitl, hb = gcs_and_sitl(8.0)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert mavutil.mode_string_v10(hb) in ("LOITER", "AUTO.LOITER"), mavutil.mode_string_v10(hb)

    # No re-requests by index here (test_lossy_link has them): this is the vehicle's answer to one list request,
    # which must arrive whole on loopback; a client that filled the gaps would hide a vehicle that drops replies.
    t0 = time.monotonic()
    gcs.m.mav.param_request_list_send(1, 1)
    listed: dict[int, object] = {}
    counts = set()
    for msg in gcs.messages(60.0):
        if msg.get_type() == "PARAM_VALUE":
            assert msg.param_index not in listed, f"index {msg.param_index} sent twice"
            listed[msg.param_index] = msg
            counts.add(msg.param_count)
            if len(listed) == msg.param_count:
                break
    download_s = time.monotonic() - t0
    declared = {p.name: p for p in PARAMETERS}
    assert counts == {len(declared)}, counts
    assert sorted(listed) == list(range(len(declared)))
    names = [listed[i].param_id for i in range(len(declared))]
    assert len(set(names)) == len(names) and set(names) == set(declared)
    for msg in listed.values():
        p = declared[msg.param_id]
        if p.kind is int:
            assert msg.param_type == M.MAV_PARAM_TYPE_INT32 and _as_int(msg.param_value) == p.default, msg
        else:
            assert msg.param_type == M.MAV_PARAM_TYPE_REAL32 and msg.param_value == _f32(p.default), msg
    assert _as_int(listed[names.index("BS_FULL_MODEL")].param_value) == 1

    def fingerprint(msg):
        return msg.param_id, struct.pack("<f", msg.param_value), msg.param_type, msg.param_count, msg.param_index

    t1 = time.monotonic()
    for index, name in enumerate(names):
        gcs.m.mav.param_request_read_send(1, 1, name.encode(), -1)
        by_name = gcs.param_value(lambda m: m.param_id == name)
        gcs.m.mav.param_request_read_send(1, 1, b"", index)
        by_index = gcs.param_value(lambda m: m.param_index == index)
        assert by_name is not None and by_index is not None, (index, name)
        assert fingerprint(by_name) == fingerprint(by_index) == fingerprint(listed[index])
    reads_s = time.monotonic() - t1
    print(f"\nPARAM_REQUEST_LIST: {len(listed)} values in {download_s * 1000:.0f} ms wall; "
          f"{2 * len(names)} single reads in {reads_s:.2f} s")

    a1 = names.index("BS_POS_A1")
    gcs.m.mav.param_set_send(1, 1, b"BS_POS_A1", 0.75, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.param_value(lambda m: m.param_id == "BS_POS_A1")
    assert echo is not None and echo.param_value == 0.75 and echo.param_index == a1

    gcs.texts.clear()
    gcs.m.mav.param_set_send(1, 1, b"BS_POS_A1", 1000.0, M.MAV_PARAM_TYPE_REAL32)
    seen = {}
    for msg in gcs.messages(15.0):
        if msg.get_type() in ("PARAM_VALUE", "PARAM_ERROR") and msg.param_id == "BS_POS_A1":
            seen[msg.get_type()] = msg
        if msg.get_type() == "STATUSTEXT" and "BS_POS_A1" in msg.text:
            seen["STATUSTEXT"] = msg
        if len(seen) == 3:
            break
    assert set(seen) == {"PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT"}, (seen, gcs.texts)
    assert seen["PARAM_VALUE"].param_value == 0.75
    err = seen["PARAM_ERROR"]
    assert err.error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE and err.param_index == a1
    assert (err.target_system, err.target_component) == (GCS_SYS, GCS_COMP)
    gcs.m.mav.param_request_read_send(1, 1, b"BS_POS_A1", -1)
    assert gcs.param_value(lambda m: m.param_id == "BS_POS_A1").param_value == 0.75


def test_commands_and_message_rates(gcs_and_sitl):
    """An unknown command is answered UNSUPPORTED (not silently dropped, so a GCS does not retry it);
    REQUEST_MESSAGE(AUTOPILOT_VERSION) brings the capability bits MAVSDK/QGC look at; PING is answered to
    us; SET_MESSAGE_INTERVAL(ATTITUDE, 20000 us) gives 50 Hz on the vehicle's clock (a 10 s window of
    time_boot_ms holds 500 +- 5: telemetry is scheduled in simulation time, loopback loses nothing) and leaves
    ATTITUDE_QUATERNION at its 20 Hz default; interval 0 restores ATTITUDE's default 20 Hz."""
    gcs, sitl, _ = gcs_and_sitl(8.0)
    ack = gcs.command(M.MAV_CMD_DO_FENCE_ENABLE, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)

    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    version = gcs.wait("AUTOPILOT_VERSION", timeout=15)
    assert version is not None
    for bit in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "SET_POSITION_TARGET_LOCAL_NED"):
        assert version.capabilities & getattr(M, "MAV_PROTOCOL_CAPABILITY_" + bit), bit

    gcs.m.mav.ping_send(123_456_789, 42, 0, 0)
    pong = gcs.wait("PING", lambda m: m.seq == 42, timeout=15)
    assert pong is not None and pong.time_usec == 123_456_789
    assert (pong.target_system, pong.target_component) == (GCS_SYS, GCS_COMP)

    def rate_window(span_ms: int) -> dict[str, int]:
        """Messages per type whose time_boot_ms falls in [t0, t0 + span_ms) of the vehicle's clock."""
        first = gcs.wait("ATTITUDE", timeout=15)
        assert first is not None, "no ATTITUDE"
        start = first.time_boot_ms + 200  # skip what was already in flight
        counts = {"ATTITUDE": 0, "ATTITUDE_QUATERNION": 0}
        for msg in gcs.messages(120.0):  # ends on the vehicle's clock; wall time only bounds a failure
            if msg.get_type() in counts and start <= msg.time_boot_ms < start + span_ms:
                counts[msg.get_type()] += 1
            if msg.get_type() == "ATTITUDE_QUATERNION" and msg.time_boot_ms >= start + span_ms + 100:
                break
        return counts

    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    fast = rate_window(10_000)
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    default = rate_window(5_000)
    print(f"\n10 s of vehicle time at 50 Hz requested: {fast}; 5 s after reset: {default}")
    assert abs(fast["ATTITUDE"] - 500) <= 5, fast
    assert abs(fast["ATTITUDE_QUATERNION"] - 200) <= 2, fast
    assert abs(default["ATTITUDE"] - 100) <= 1, default


def test_timesync_is_answered(gcs_and_sitl):
    """TIMESYNC with tc1 = 0 is a request: the vehicle answers tc1 = its time in ns, ts1 echoed (MAVSDK and
    MAVProxy use it to estimate the link's delay). The vehicle must also survive the request."""
    gcs, sitl, _ = gcs_and_sitl(8.0)
    gcs.wait("ATTITUDE", timeout=15)
    gcs.m.mav.timesync_send(0, 987_654_321)
    reply = gcs.wait("TIMESYNC", lambda m: m.tc1 != 0, timeout=15)
    alive = sitl.proc.poll() is None
    log = "" if alive else sitl.stop()[1]
    assert alive, f"the sitl exited (code {sitl.proc.returncode}) after one TIMESYNC request:\n{log[-1500:]}"
    assert reply is not None and reply.ts1 == 987_654_321
    assert abs(reply.tc1 / 1e6 - gcs.last_boot_ms) < 2000  # the vehicle's clock in ns


def test_arm_takeoff_land(gcs_and_sitl):
    """Arm (ACCEPTED once SYS_STATUS reports the pre-arm check healthy), NAV_TAKEOFF with param7 = 1.5 read
    as relative (MAVProxy's `takeoff 1.5`): relative_alt reaches 1.5 m and, from the first sample above 1.4 m
    until the LAND command 6 s of vehicle time later, stays within 1.5 +- 0.1 m (the spec'd bound; measured
    overshoot about 6 cm); EXTENDED_SYS_STATE says IN_AIR. NAV_LAND: LANDING, then ON_GROUND, relative_alt
    near 0 and the vehicle disarms by itself. With 1 Hz GCS heartbeats the link-loss failsafe never speaks."""
    gcs, sitl, _ = gcs_and_sitl(4.0)
    ok = gcs.wait("SYS_STATUS", lambda s: s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 60)
    assert ok is not None, gcs.texts
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, gcs.texts
    assert gcs.wait("HEARTBEAT", lambda h: h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 15) is not None

    ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1.5)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, gcs.texts
    reached_ms = None
    hover = []
    states = set()
    for msg in gcs.messages(120.0):  # ends on the vehicle's clock
        if msg.get_type() == "EXTENDED_SYS_STATE":
            states.add(msg.landed_state)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            if reached_ms is None and msg.relative_alt > 1400:
                reached_ms = msg.time_boot_ms
            if reached_ms is not None:
                hover.append(msg.relative_alt / 1000)
                if msg.time_boot_ms > reached_ms + 6000 and M.MAV_LANDED_STATE_IN_AIR in states:
                    break
    assert reached_ms is not None, (gcs.texts, states)
    print(f"\ntake-off to 1.5 m: {len(hover)} samples above 1.4 m, from {min(hover):.3f} to {max(hover):.3f} m,"
          f" last {hover[-1]:.3f} m")
    assert all(1.4 <= h <= 1.6 for h in hover), (min(hover), max(hover))
    assert hover[-1] == pytest.approx(1.5, abs=0.1)
    assert M.MAV_LANDED_STATE_IN_AIR in states

    ack = gcs.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, gcs.texts
    states.clear()
    last_alt = None
    disarmed = None
    for msg in gcs.messages(120.0):  # ends when the vehicle has disarmed
        kind = msg.get_type()
        if kind == "EXTENDED_SYS_STATE":
            states.add(msg.landed_state)
        elif kind == "GLOBAL_POSITION_INT":
            last_alt = msg.relative_alt / 1000
        elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1 and M.MAV_LANDED_STATE_ON_GROUND in states:
            if not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                disarmed = msg
                break
    assert M.MAV_LANDED_STATE_LANDING in states and M.MAV_LANDED_STATE_ON_GROUND in states, (states, gcs.texts)
    assert disarmed is not None, gcs.texts
    assert abs(last_alt) < 0.05
    assert not [t for t in gcs.texts if "ground station lost" in t], gcs.texts
    code, _ = sitl.stop()
    assert code == 0


def test_mavproxy_fetches_every_parameter(start_sitl, tmp_path):
    """MAVProxy itself (`--daemon --non-interactive`, HOME and working directory in tmp_path so no user
    configuration applies) detects vehicle 1:1, decodes the PX4 mode, downloads every parameter and saves
    them; its mav.parm equals the declared defaults (float32 values to its 6 printed decimals, INT32 decoded
    bytewise, as MAVProxy does for PX4)."""
    names = [p.name for p in PARAMETERS]
    port = free_udp_port()
    sitl = start_sitl(speed=4.0, gcs_ports=[port])
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HOME": str(tmp_path), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    proxy = subprocess.Popen([sys.executable, str(bin_dir / "mavproxy.py"), f"--master=udpin:127.0.0.1:{port}",
                              "--daemon", "--non-interactive", "--cmd=param fetch"], cwd=tmp_path, env=env,
                             stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proxy.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 180  # wall seconds: MAVProxy starts in several seconds even on a quiet machine
        while not any(line.startswith(f"Saved {len(names)} parameters") for line in lines) and time.monotonic() < end:
            if proxy.poll() is not None:
                break
            time.sleep(0.1)
    finally:
        stop_process(proxy, reader)
    out = "".join(lines)
    assert "Detected vehicle 1:1" in out and "Mode LOITER" in out, out
    assert f"Received {len(names)} parameters" in out, out
    saved = dict(line.split() for line in (tmp_path / "mav.parm").read_text().splitlines() if line.strip())
    declared = {p.name: p for p in PARAMETERS}
    assert set(saved) == set(declared)
    for name, text in saved.items():
        p = declared[name]
        if p.kind is int:
            assert int(text) == p.default, (name, text)
        else:
            assert abs(float(text) - _f32(p.default)) <= 5.1e-7, (name, text, p.default)  # "%f" of a float32
    assert sitl.proc.poll() is None
    assert sitl.stop()[0] == 0


def test_every_parameter_under_cpu_load(gcs_and_sitl):
    """With three processes burning both cores, and a client the scheduler holds back (it stops reading for
    STALL_S, asks for the list, and reads only STALL_S later, while telemetry at speed 8 keeps arriving), five
    full downloads in a row each get every parameter: the link packs each period's messages into a few
    datagrams, so the client's socket buffer, which the kernel counts per datagram, does not overflow (one
    datagram per message overflowed it: a client lost the last 10 of 74)."""
    stall_s = 0.2
    gcs, sitl, _ = gcs_and_sitl(8.0)
    burn = "import time\nend = time.monotonic() + 60\nwhile time.monotonic() < end:\n    pass\n"
    burners = [subprocess.Popen([sys.executable, "-c", burn]) for _ in range(3)]
    try:
        for attempt in range(5):
            time.sleep(stall_s)
            gcs.m.mav.param_request_list_send(1, 1)
            time.sleep(stall_s)
            listed = set()
            for msg in gcs.messages(10.0):
                if msg.get_type() == "PARAM_VALUE":
                    listed.add(msg.param_index)
                    if len(listed) == msg.param_count:
                        break
            assert listed == set(range(len(PARAMETERS))), (attempt, sorted(set(range(len(PARAMETERS))) - listed))
    finally:
        for b in burners:
            b.kill()
            b.wait(timeout=10)
    assert sitl.stop()[0] == 0
