"""`quadstack up` (what `make demo` runs): SITL, positioning service and ground station start with one command,
the URL is printed and serves the page, and Ctrl-C (SIGINT to the terminal's process group) stops everything
cleanly; a part that cannot start stops the rest."""

import os
import re
import signal
import socket
import subprocess
import sys
import urllib.request

from pymavlink.dialects.v20 import common as M
from sitl_helpers import STARTUP_S, MavSocket, free_tcp_port, free_udp_port, start_process


def _poses_arrive(vehicle_port: int, timeout: float) -> bool:
    """The vehicle on `vehicle_port` reports its positioning healthy (SYS_STATUS: a pose fused within
    FS_POS_TIMEOUT), the service's poses being its only ones here."""
    link = MavSocket(("127.0.0.1", vehicle_port), heartbeat_period=1.0)
    try:
        return link.wait_type("SYS_STATUS", timeout, lambda s: s.onboard_control_sensors_health
                              & M.MAV_SYS_STATUS_SENSOR_GPS) is not None
    finally:
        link.close()



def session_alive(group: int) -> bool:
    """Whether any process of the process group (a session started with start_new_session) still runs."""
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True

def test_up_serves_the_page_and_ctrl_c_stops_everything(tmp_path):
    web, mavlink, base = free_tcp_port(), free_udp_port(), free_udp_port()
    proc, output = start_process([sys.executable, "-m", "quadstack.cli", "up", "--vehicles", "2", "--port", str(web),
                                  "--mavlink-port", str(mavlink), "--base-port", str(base), "--data-dir",
                                  str(tmp_path), "--positioning-port", str(free_udp_port())],
                                 f"open http://127.0.0.1:{web}", start_new_session=True)
    try:
        output.wait_for("quadstack sitl:", STARTUP_S)
        output.wait_for("quadstack positioning: serving 2 vehicle(s)", STARTUP_S)
        page = urllib.request.urlopen(f"http://127.0.0.1:{web}", timeout=60).read().decode()
        assert "<html" in page.lower()
        assert _poses_arrive(base + 1, 120), output.text()  # the units reached the service, its poses left
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = output.finish()
    assert "parameters saved" in out and "quadstack up: stopped" in out, out
    served = re.search(r"quadstack positioning: stopped after (\d+) poses", out)
    assert served and int(served.group(1)) > 0, out  # the SITL's units reached it, its poses left
    assert (tmp_path / "positioning" / "calibration.json").exists()  # simulated, there being none
    assert (tmp_path / "params" / "vehicle-2.json").exists()
    assert not session_alive(proc.pid)  # nothing of the session is left running


def test_up_with_a_vehicle_port_taken_says_why_and_stops_everything(tmp_path):
    """Vehicle 1's UDP port bound by another: the SITL says so in one line, `quadstack up` says it stops, exits
    with status 1, no traceback, and nothing of its session is left running (the positioning service
    included)."""
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        proc = subprocess.Popen([sys.executable, "-m", "quadstack.cli", "up", "--port", str(free_tcp_port()),
                                 "--mavlink-port", str(free_udp_port()), "--base-port", str(port - 1), "--data-dir",
                                 str(tmp_path), "--positioning-port", str(free_udp_port())],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=STARTUP_S)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    finally:
        busy.close()
    assert proc.returncode == 1 and "Traceback" not in err, err
    assert err.splitlines() == [f"quadstack sitl: vehicle 1: udp 127.0.0.1:{port}: Address already in use",
                                "quadstack up: the SITL exited (status 2); stopping"]
    assert not session_alive(proc.pid)
