"""MAVLink 2 signing end to end against `quadstack sitl` in its own process: pymavlink (mavutil's
setup_signing) sets a key up and then arms and sets a parameter signed, while the same from an unsigned
client is refused; MAVProxy's signing module (`signing setup`, `signing key`) sets up signing and sets a
parameter, an unsigned client's is refused; `quadstack signing setup` gives the key MAVProxy then uses; a
signing vehicle flying on the positioning service's poses keeps them when the service signs."""

import json
import math
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from sitl_helpers import MavSocket, free_udp_port, stop_process, wait_until

from flightstack.mavlink.signing import key_from_passphrase, signing_time

M = mavutil.mavlink
PASSPHRASE = "indoor-quadrotor-formation"  # one word: MAVProxy takes only the first
KEY = key_from_passphrase(PASSPHRASE)


class SignedGcs:
    """A mavutil connection (system 255, component 190) that beats a GCS HEARTBEAT every wall second."""

    def __init__(self, port: int):
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        self.texts: list[str] = []
        self._beat = 0.0

    def wait(self, kind: str, condition=lambda m: True, timeout: float = 10.0):
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            if time.monotonic() - self._beat >= 1.0:
                self._beat = time.monotonic()
                self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.1))
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)
            if msg.get_type() == kind and condition(msg):
                return msg
        return None


def param_value(messages, name: str, value: float) -> bool:
    return any(m.get_type() == "PARAM_VALUE" and m.param_id == name and abs(m.param_value - value) < 1e-6
               for _addr, m in messages)


def refused_unsigned(client: MavSocket, send, kind: str, timeout: float = 15.0) -> list:
    """`send()` every 0.5 s until the vehicle's STATUSTEXT says an unsigned `kind` was refused (its notices
    are one a second); every message the client got meanwhile."""
    seen, end, next_send = [], time.monotonic() + timeout, 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_send:
            next_send = time.monotonic() + 0.5
            send()
        got = client.poll(0.1)
        seen += got
        if any(m.get_type() == "STATUSTEXT" and m.text.startswith(f"unsigned {kind} from") for _a, m in got):
            return seen
    raise AssertionError(f"no refusal of an unsigned {kind} within {timeout} s")


def test_pymavlink_sets_up_signing_then_arms_and_sets_a_parameter_signed_and_unsigned_ones_are_refused(
        start_sitl):
    """SETUP_SIGNING (unsigned: signing was off), then mavutil's setup_signing with the key: the vehicle's
    "signing on" passes mavutil's verifier. An unsigned client's PARAM_SET and ARM are refused (no echo,
    no COMMAND_ACK, a STATUSTEXT each); the signed PARAM_SET is echoed and the signed ARM ACCEPTED. At
    SIGTERM the key file is DATA_DIR/params/vehicle-1.key, mode 0600."""
    port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[port])
    gcs = SignedGcs(port)
    assert gcs.m.wait_heartbeat(timeout=30) is not None
    gcs.m.mav.setup_signing_send(1, 1, list(KEY), signing_time(time.time()))
    gcs.m.setup_signing(KEY, sign_outgoing=True)  # from now on unsigned frames are BAD_DATA to this parser
    assert gcs.wait("STATUSTEXT", lambda m: m.text.startswith("signing on"), 15) is not None, gcs.texts

    unsigned = MavSocket(("127.0.0.1", sitl.vehicle_port(1)), source_system=254)
    try:
        seen = refused_unsigned(unsigned, lambda: unsigned.send(unsigned.mav.param_set_encode(
            1, 1, b"WPT_RADIUS", 0.45, M.MAV_PARAM_TYPE_REAL32)), "PARAM_SET")
        seen += refused_unsigned(unsigned, lambda: unsigned.send(unsigned.mav.command_long_encode(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)), "COMMAND_LONG")
        assert not param_value(seen, "WPT_RADIUS", 0.45)
        assert not [m for _a, m in seen if m.get_type() == "COMMAND_ACK"]

        gcs.m.mav.param_set_send(1, 1, b"WPT_RADIUS", 0.35, M.MAV_PARAM_TYPE_REAL32)
        echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "WPT_RADIUS", 10)
        assert echo is not None and abs(echo.param_value - 0.35) < 1e-6
        ack = None
        end = time.monotonic() + 30  # arming waits for the estimator to settle after start
        while time.monotonic() < end and (ack is None or ack.result != M.MAV_RESULT_ACCEPTED):
            gcs.m.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = gcs.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM, 3)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, gcs.texts
        assert gcs.m.mav.signing.goodsig_count > 50
    finally:
        unsigned.close()
    code, _ = sitl.stop()
    assert code == 0
    key_file = Path(sitl.data_dir) / "params" / "vehicle-1.key"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert json.loads(key_file.read_text())["secret_key"] == KEY.hex()
    assert saved_param(sitl, "WPT_RADIUS") == pytest.approx(0.35, abs=1e-6)


class MavProxy:
    """mavproxy.py as a subprocess, driven through its stdin (HOME and working directory in tmp_path, so no
    user configuration applies); `lines` collects its output."""

    def __init__(self, port: int, home: Path):
        bin_dir = Path(sys.executable).parent
        env = {**os.environ, "HOME": str(home), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
        self.proc = subprocess.Popen([sys.executable, str(bin_dir / "mavproxy.py"), f"--master=udpin:127.0.0.1:{port}"],
                                     cwd=home, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self.reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True)
        self.reader.start()

    def wait_for(self, text: str, timeout: float = 30.0) -> None:
        try:
            wait_until(lambda: any(text in line for line in self.lines) or self.proc.poll() is not None, timeout)
        except TimeoutError:
            pass
        assert any(text in line for line in self.lines), f"no {text!r} from MAVProxy:\n" + "".join(self.lines)

    def command(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        stop_process(self.proc, self.reader)


def saved_param(sitl, name: str) -> float:
    """Vehicle 1's parameter as its parameter file holds it (the SITL saves it on every change); NaN before."""
    path = Path(sitl.data_dir) / "params" / "vehicle-1.json"
    return json.loads(path.read_text()).get(name, math.nan) if path.exists() else math.nan


def test_mavproxy_signing_setup_then_its_parameter_set_is_accepted_and_an_unsigned_one_refused(start_sitl,
                                                                                                tmp_path):
    """MAVProxy's `signing setup PASSPHRASE` gives the vehicle SHA-256(PASSPHRASE): the vehicle says
    "signing on" and keeps the key; MAVProxy's `param set` then reaches the parameter file; an unsigned
    pymavlink client's PARAM_SET of the same parameter is refused and leaves the file as it is."""
    port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[port])
    proxy = MavProxy(port, tmp_path)
    unsigned = MavSocket(("127.0.0.1", sitl.vehicle_port(1)), source_system=254)
    try:
        proxy.wait_for("Detected vehicle 1:1")
        proxy.command("param fetch")
        proxy.wait_for("Received ")
        proxy.command(f"signing setup {PASSPHRASE}")
        proxy.wait_for("Setup signing key")
        proxy.wait_for("signing on")
        proxy.command("param set WPT_RADIUS 0.4")
        wait_until(lambda: abs(saved_param(sitl, "WPT_RADIUS") - 0.4) < 1e-6, 20)

        seen = refused_unsigned(unsigned, lambda: unsigned.send(unsigned.mav.param_set_encode(
            1, 1, b"WPT_RADIUS", 0.2, M.MAV_PARAM_TYPE_REAL32)), "PARAM_SET")
        assert not param_value(seen, "WPT_RADIUS", 0.2)
        assert saved_param(sitl, "WPT_RADIUS") == pytest.approx(0.4, abs=1e-6)
    finally:
        unsigned.close()
        proxy.close()
    key_file = Path(sitl.data_dir) / "params" / "vehicle-1.key"
    assert json.loads(key_file.read_text())["secret_key"] == KEY.hex()
    assert sitl.stop()[0] == 0


def test_quadstack_signing_setup_then_mavproxy_signing_key_sets_a_parameter(start_sitl, tmp_path):
    """`quadstack signing setup --passphrase P` gives the vehicle the key and confirms it from a frame signed
    with it; MAVProxy with only `signing key P` (the vehicle's key, no SETUP_SIGNING) sets a parameter that
    reaches the parameter file; `quadstack signing off` without the current passphrase is refused (the
    vehicle signs), with it signing goes off and the key file is removed."""
    port = free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[port])
    vehicle = f"udp:127.0.0.1:{sitl.vehicle_port(1)}"
    cli = [sys.executable, "-m", "quadstack.cli", "signing"]
    done = subprocess.run(cli + ["setup", "--vehicle", vehicle, "--passphrase", PASSPHRASE, "--timeout", "30"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "signing on" in done.stdout, done.stdout + done.stderr
    proxy = MavProxy(port, tmp_path)
    try:
        proxy.wait_for("Detected vehicle 1:1")
        proxy.command(f"signing key {PASSPHRASE}")
        proxy.wait_for("Setup signing key")
        proxy.command("param fetch")
        proxy.wait_for("Received ")
        proxy.command("param set WPT_RADIUS 0.45")
        wait_until(lambda: abs(saved_param(sitl, "WPT_RADIUS") - 0.45) < 1e-6, 20)
    finally:
        proxy.close()
    refused = subprocess.run(cli + ["off", "--vehicle", vehicle, "--timeout", "5"], capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 1, refused.stdout + refused.stderr
    off = subprocess.run(cli + ["off", "--vehicle", vehicle, "--current-passphrase", PASSPHRASE, "--timeout", "30"],
                         capture_output=True, text=True, timeout=60)
    assert off.returncode == 0 and "signing off" in off.stdout, off.stdout + off.stderr
    assert not (Path(sitl.data_dir) / "params" / "vehicle-1.key").exists()
    assert sitl.stop()[0] == 0


def test_a_signing_vehicle_keeps_fusing_the_signing_positioning_services_poses(tmp_path):
    """`quadstack sitl --positioning` (POS_SOURCE = 1: the service's poses are the vehicle's only positioning)
    and `quadstack positioning serve --signing-passphrase P`; `quadstack signing setup --passphrase P` turns
    the vehicle's signing on. For 15 s after, the ground station (signing with P) sees the vehicle's
    positioning healthy in every SYS_STATUS, and the vehicle refuses nothing from the service."""
    from groundstation.link import GroundLink

    link = GroundLink(("127.0.0.1", 0), signing_key=KEY)
    units, base = free_udp_port(), free_udp_port()
    gcs = f"udp:127.0.0.1:{link.address[1]}"
    cli = [sys.executable, "-m", "quadstack.cli"]
    procs = []

    def start(args: list[str], ready: str) -> None:
        proc = subprocess.Popen(cli + args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        lines = []
        while not (lines and lines[-1].startswith(ready)):
            line = proc.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)

    def poll_for(seconds: float, predicate=lambda: False) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            link.poll()
            if predicate():
                return True
            time.sleep(0.005)
        return False

    try:
        start(["positioning", "serve", "--listen", f"udp:127.0.0.1:{units}", "--vehicle",
               f"1=udp:127.0.0.1:{base + 1}", "--gcs", gcs, "--data-dir", str(tmp_path), "--signing-passphrase",
               PASSPHRASE], "quadstack positioning: serving")
        start(["sitl", "--speed", "1", "--base-port", str(base), "--data-dir", str(tmp_path), "--gcs", gcs,
               "--positioning", f"udp:127.0.0.1:{units}"], "quadstack sitl:")
        assert poll_for(30, lambda: 1 in link.vehicles and link.vehicles[1].state.positioning_ok), "no positioning"
        done = subprocess.run(cli + ["signing", "setup", "--vehicle", f"udp:127.0.0.1:{base + 1}", "--passphrase",
                                     PASSPHRASE, "--timeout", "30"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stdout + done.stderr
        state = link.vehicles[1].state
        healthy = []
        end = time.monotonic() + 15
        while time.monotonic() < end:
            received = state.received
            poll_for(0.5, lambda: state.received > received)
            healthy.append(state.positioning_ok)
        assert healthy and all(healthy), healthy
        texts = [line.text for line in state.statustext]
        assert any(t.startswith("signing on") for t in texts), texts
        assert not [t for t in texts if "refused" in t], texts
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=20)
        link.close()
