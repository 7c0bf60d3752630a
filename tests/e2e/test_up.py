"""`quadstack up` (what `make demo` runs): SITL, positioning service and ground station start with one command,
the URL is printed and serves the page, and Ctrl-C (SIGINT to the terminal's process group) stops everything
cleanly."""

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

from sitl_helpers import free_tcp_port, free_udp_port, wait_until


def test_up_serves_the_page_and_ctrl_c_stops_everything(tmp_path):
    web, mavlink = free_tcp_port(), free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "quadstack.cli", "up", "--vehicles", "2", "--port", str(web),
                             "--mavlink-port", str(mavlink), "--base-port", str(free_udp_port()), "--data-dir", str(tmp_path),
                             "--positioning-port", str(free_udp_port())],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        wait_until(lambda: lines.append(proc.stdout.readline()) or any("quadstack sitl:" in x for x in lines)
                   and any(f"open http://127.0.0.1:{web}" in x for x in lines)
                   and any("quadstack positioning: serving 2 vehicle(s)" in x for x in lines), 60)
        page = urllib.request.urlopen(f"http://127.0.0.1:{web}", timeout=10).read().decode()
        assert "<html" in page.lower()
        time.sleep(2.0)
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = "".join(lines) + proc.stdout.read()
    assert "parameters saved" in out and "quadstack up: stopped" in out, out
    served = re.search(r"quadstack positioning: stopped after (\d+) poses", out)
    assert served and int(served.group(1)) > 0, out  # the SITL's units reached it, its poses left
    assert (tmp_path / "positioning" / "calibration.json").exists()  # simulated, there being none
    assert (tmp_path / "params" / "vehicle-2.json").exists()
    # nothing of the session is left running: its process group is empty
    try:
        os.killpg(proc.pid, 0)
        survivors = True
    except ProcessLookupError:
        survivors = False
    assert not survivors
