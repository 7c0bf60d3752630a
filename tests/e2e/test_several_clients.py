"""MAVSDK and MAVProxy on one `quadstack sitl` vehicle at the same time, each on its own link (its own --gcs
port): each keeps its own stream rates and hears only its own answers. MAVSDK both ways: the gRPC wrapper
(`mavsdk_grpc`, mavsdk_server in its own process) and the native 4.x binding (`mavsdk`, the C++ library in
this process). MAVProxy is the real program; its `--out` copies every message it receives to a socket here.

MAVProxy asks for all streams at 4 Hz (REQUEST_DATA_STREAM) 15 s after its start and every 15 s after;
MAVSDK, connected once MAVProxy's link runs at 4 Hz, sets ATTITUDE to 50 Hz (SET_MESSAGE_INTERVAL). Over
20 s, which hold one of MAVProxy's repeats, MAVSDK's attitude must come at
50 Hz and MAVProxy's at 4 Hz, counted on the vehicle's clock (time_boot_ms), so a busy machine does not bend
the figures. MAVSDK downloads the parameters and lists the logs: MAVProxy must see neither, nor MAVSDK's
COMMAND_ACKs."""

import asyncio
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from sitl_helpers import free_tcp_port, free_udp_port, stop_process

from flightstack.params import PARAMETERS

WINDOW_S = 20.0  # wall seconds of attitude counted (speed 1): MAVProxy repeats its stream request every 15 s
MAVPROXY_SYSTEM = 255


class Tap(threading.Thread):
    """A socket MAVProxy's --out sends to: every message MAVProxy received, as (wall time, message)."""

    def __init__(self, max_run_s: float = 180.0):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.mav = M.MAVLink(None)
        self.mav.robust_parsing = True
        self.heard: list = []
        self.max_run_s = max_run_s
        self._halt = threading.Event()

    def run(self) -> None:
        end = time.monotonic() + self.max_run_s
        while not self._halt.is_set() and time.monotonic() < end:
            try:
                data = self.sock.recv(65535)
            except socket.timeout:
                continue
            now = time.monotonic()
            self.heard += [(now, m) for m in self.mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
        self.sock.close()


def rate_hz(times_ms) -> float:
    """Messages per second of the vehicle's clock, from their time_boot_ms."""
    times = np.asarray(times_ms, dtype=float)
    return (len(times) - 1) / ((times[-1] - times[0]) / 1000.0)


async def _grpc_client(port: int) -> dict:
    import mavsdk_grpc as mavsdk

    drone = mavsdk.System(port=free_tcp_port())
    await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    await drone.telemetry.set_rate_attitude_euler(50.0)
    every = await asyncio.wait_for(drone.param.get_all_params(), 30)
    entries = await asyncio.wait_for(drone.log_files.get_entries(), 30)
    out = {"params": len(every.float_params) + len(every.int_params), "logs": len(entries),
           "window_start": time.monotonic()}
    return await _attitude_window(out, drone.telemetry.attitude_euler())


async def _attitude_window(out: dict, angles) -> dict:
    """out with the attitude stamps (ms) of the stream `angles` over WINDOW_S wall seconds and the window's end."""
    stamps = []
    end = time.monotonic() + WINDOW_S
    async for angle in angles:
        stamps.append(angle.timestamp_us / 1000.0)
        if time.monotonic() > end:
            break
    out["attitude_ms"] = stamps
    out["window_end"] = time.monotonic()
    return out


async def _native_client(port: int) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None
        telemetry = TelemetryAsync(system)
        await telemetry.set_rate_attitude_euler(50.0)
        every = await asyncio.wait_for(ParamAsync(system).get_all_params(), 30)
        entries = await asyncio.wait_for(LogFilesAsync(system).get_entries(), 30)
        out = {"params": len(every.float_params) + len(every.int_params), "logs": len(entries),
               "window_start": time.monotonic()}
        return await _attitude_window(out, telemetry.subscribe_attitude_euler())


@pytest.mark.parametrize("binding", ["grpc", "native"])
def test_mavsdk_and_mavproxy_each_keep_their_rates_and_answers(start_sitl, tmp_path, binding):
    log_dir = tmp_path / "logs"
    (log_dir / "vehicle-1").mkdir(parents=True)
    (log_dir / "vehicle-1" / "20261221T120000Z-flight1.mcap").write_bytes(bytes(1000))
    sdk_port, proxy_port = free_udp_port(), free_udp_port()
    sitl = start_sitl(speed=1.0, gcs_ports=[sdk_port, proxy_port], log_dir=log_dir)
    tap = Tap()
    tap.start()
    work = tmp_path / "mavproxy"
    work.mkdir()
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HOME": str(work), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    proxy = subprocess.Popen([sys.executable, str(bin_dir / "mavproxy.py"), f"--master=udpin:127.0.0.1:{proxy_port}",
                              f"--out=udp:127.0.0.1:{tap.port}", "--daemon", "--non-interactive"], cwd=work, env=env,
                             stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proxy.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 60
        while not any(f"Received {len(PARAMETERS)} parameters" in line for line in lines):
            assert time.monotonic() < end and proxy.poll() is None, "".join(lines)
            time.sleep(0.1)
        # MAVProxy's first REQUEST_DATA_STREAM goes out 15 s after its start: from then on its ATTITUDE is 4 Hz
        while not np.array_equal(np.diff([m.time_boot_ms for _, m in tap.heard if m.get_type() == "ATTITUDE"][-4:]),
                                 [250, 250, 250]):
            assert time.monotonic() < end + 30, "MAVProxy's link never went to 4 Hz"
            time.sleep(0.1)
        client = _grpc_client if binding == "grpc" else _native_client
        out = asyncio.run(asyncio.wait_for(client(sdk_port), 120))
    finally:
        stop_process(proxy, reader)
        tap.stop()
    heard = [(t, m) for t, m in tap.heard if out["window_start"] <= t <= out["window_end"]]
    proxy_attitude = [m.time_boot_ms for _, m in heard if m.get_type() == "ATTITUDE"]
    sdk_hz, proxy_hz = rate_hz(out["attitude_ms"]), rate_hz(proxy_attitude)
    print(f"{binding}: MAVSDK ATTITUDE {sdk_hz:.1f} Hz, MAVProxy ATTITUDE {proxy_hz:.2f} Hz over {WINDOW_S:.0f} s")
    assert out["params"] == len(PARAMETERS) and out["logs"] == 1
    assert 45.0 <= sdk_hz <= 55.0
    assert 3.5 <= proxy_hz <= 4.5
    foreign_acks = [m for _, m in tap.heard if m.get_type() == "COMMAND_ACK" and m.target_system != MAVPROXY_SYSTEM]
    assert foreign_acks == []
    assert [m for _, m in tap.heard if m.get_type() == "LOG_ENTRY"] == []
    assert not [line for line in lines if "numLogs" in line or "No logs" in line]
    assert len([m for _, m in tap.heard if m.get_type() == "PARAM_VALUE"]) == len(PARAMETERS)  # its own fetch
    assert [m for _, m in tap.heard if m.get_type() == "HEARTBEAT"]
    assert sitl.stop()[0] == 0
