"""`quadstack gcs` as a user starts it: with its web port taken it prints the URL it really serves (viser moves
on to the next port), a malformed --connect is one line and exit status 2, and --connect udpout: sends its
heartbeat to the vehicle's address and talks with whoever answers from there."""

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from sitl_helpers import free_tcp_port, free_udp_port

ROOT = Path(__file__).resolve().parents[2]


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _gcs(tmp_path, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "quadstack.cli", "gcs", "--no-telemetry-log", *args], cwd=tmp_path,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)  # a loaded machine: viser's shutdown took over 30 s


def _open_line(proc: subprocess.Popen, timeout: float = 120.0) -> str:
    """The gcs's 'open URL' line (a busy machine: viser and numpy take seconds to import)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "quadstack gcs: open" in line:
            return line
        if not line and proc.poll() is not None:
            raise AssertionError(f"gcs exited {proc.returncode}: {proc.stderr.read()}")
    raise TimeoutError("no 'open' line")


def test_the_printed_url_is_the_served_one_when_the_port_is_taken(tmp_path):
    busy = socket.create_server(("127.0.0.1", free_tcp_port()))  # someone else's web server
    taken = busy.getsockname()[1]
    gcs = _gcs(tmp_path, "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--port", str(taken))
    try:
        url = _open_line(gcs).split("open ", 1)[1].split()[0]
        assert url.startswith("http://127.0.0.1:") and int(url.rsplit(":", 1)[1]) != taken
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
    finally:
        _stop(gcs)
        busy.close()


@pytest.mark.parametrize("connect", ["udpin:127.0.0.1", "tcp:127.0.0.1:5760", "udp:[::1]:14550", "udpin::14550",
                                     "udpout:127.0.0.1:0", "udp:127.0.0.1:99999", "udpin:999.0.0.1:14550"])
def test_a_malformed_connect_is_one_line_and_exit_2(tmp_path, connect):
    gcs = _gcs(tmp_path, "--connect", connect, "--port", str(free_tcp_port()))
    out, err = gcs.communicate(timeout=120)
    assert gcs.returncode == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("quadstack gcs: error: argument --connect") and connect in err


def test_udpout_sends_its_heartbeat_and_talks_with_the_vehicle_there(tmp_path):
    """A socket standing for a vehicle at udpout:'s address gets the ground station's 1 Hz HEARTBEAT (system
    255, component 190) before it has said anything; once it sends its own HEARTBEAT as vehicle 1, the ground
    station asks it for its telemetry streams (SET_MESSAGE_INTERVAL) at the address it answers from."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(1.0)
    gcs = _gcs(tmp_path, "--connect", f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", "--port", str(free_tcp_port()))
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)

    def receive(wanted: str, timeout: float = 120.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                data, sender = vehicle.recvfrom(65535)
            except socket.timeout:
                assert gcs.poll() is None, gcs.stderr.read()
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == wanted:
                    return msg, sender
        raise TimeoutError(f"no {wanted}")
    try:
        assert "sending MAVLink to udp 127.0.0.1:" in _open_line(gcs)
        heartbeat, gcs_address = receive("HEARTBEAT")
        assert (heartbeat.get_srcSystem(), heartbeat.get_srcComponent()) == (255, 190)
        assert heartbeat.type == M.MAV_TYPE_GCS
        vehicle.sendto(mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0,
                                            M.MAV_STATE_STANDBY).pack(mav), gcs_address)
        command, _ = receive("COMMAND_LONG")
        assert command.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and command.target_system == 1
    finally:
        _stop(gcs)
        vehicle.close()
