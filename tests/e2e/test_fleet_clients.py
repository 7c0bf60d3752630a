"""MAVSDK and MAVProxy at once on a 50-vehicle `quadstack sitl` (a UDP port per vehicle, README "MAVLink"):
MAVSDK (the native binding) listens on a --gcs port, where every vehicle sends, and sees all 50 systems; it
sets a parameter of vehicle 23, which MAVSDK routes to that system's address. MAVProxy, meanwhile, connects
to vehicle 41's own port (`--master udpout:...`), hears that vehicle alone, fetches its parameters and sets
one. Each change reaches its vehicle only: the parameter files all 50 vehicles save say so."""

import asyncio
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sitl_helpers import free_udp_port, stop_process, wait_until

from flightstack.params import PARAMETERS

VEHICLES = 50
SDK_TARGET, PROXY_TARGET = 23, 41
NAME = "MIS_TAKEOFF_ALT"
SDK_VALUE, PROXY_VALUE = 1.3, 1.7  # m; saved as the float32 PARAM_SET carried
WAIT_S = 240.0  # wall seconds for each step: 50 vehicles at speed 1 on a loaded machine run slowly


async def _mavsdk(port: int) -> list[int]:
    """The system ids MAVSDK discovers on `port` (all VEHICLES of them), after setting NAME on SDK_TARGET."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.param import ParamAsync

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        end = time.monotonic() + WAIT_S
        while await sdk.system_count() < VEHICLES:
            assert time.monotonic() < end, f"MAVSDK found {await sdk.system_count()} systems"
            await asyncio.sleep(0.5)
        systems = {await s.get_system_id(): s for s in await sdk.get_systems()}
        await asyncio.wait_for(ParamAsync(systems[SDK_TARGET]).set_param_float(NAME, SDK_VALUE), 60)
        return sorted(systems)


def _saved(data_dir: Path, vehicle: int) -> float | None:
    path = data_dir / "params" / f"vehicle-{vehicle}.json"
    return json.loads(path.read_text()).get(NAME) if path.exists() else None


def test_mavsdk_on_the_gcs_port_and_mavproxy_on_one_vehicles_port_reach_their_vehicles_only(start_sitl, tmp_path):
    sdk_port = free_udp_port()
    sitl = start_sitl(vehicles=VEHICLES, speed=1.0, gcs_ports=[sdk_port])
    work = tmp_path / "mavproxy"
    work.mkdir()
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HOME": str(work), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    proxy = subprocess.Popen([sys.executable, str(bin_dir / "mavproxy.py"),
                              f"--master=udpout:127.0.0.1:{sitl.vehicle_port(PROXY_TARGET)}"], cwd=work, env=env,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proxy.stdout), daemon=True)
    reader.start()

    def proxy_says(text: str) -> bool:
        assert proxy.poll() is None, "".join(lines)
        return any(text in line for line in lines)

    try:
        systems = asyncio.run(asyncio.wait_for(_mavsdk(sdk_port), 2 * WAIT_S))  # MAVProxy connects meanwhile
        wait_until(lambda: proxy_says(f"Received {len(PARAMETERS)} parameters"), WAIT_S, what="MAVProxy's fetch")
        proxy.stdin.write(f"param set {NAME} {PROXY_VALUE}\n")
        proxy.stdin.flush()
        wait_until(lambda: _saved(sitl.data_dir, PROXY_TARGET) == pytest.approx(PROXY_VALUE), WAIT_S,
                   what="MAVProxy's change saved")
        wait_until(lambda: _saved(sitl.data_dir, SDK_TARGET) == pytest.approx(SDK_VALUE), WAIT_S,
                   what="MAVSDK's change saved")
    finally:
        stop_process(proxy, reader)
    assert sitl.stop()[0] == 0  # every vehicle saves its parameters at exit
    detected = sorted({line.split("Detected vehicle ")[1].split(":")[0] for line in lines if "Detected vehicle" in line})
    assert systems == list(range(1, VEHICLES + 1))
    assert detected == [str(PROXY_TARGET)], "".join(lines)
    saved = {k: _saved(sitl.data_dir, k) for k in range(1, VEHICLES + 1)}
    assert saved.pop(SDK_TARGET) == pytest.approx(SDK_VALUE) and saved.pop(PROXY_TARGET) == pytest.approx(PROXY_VALUE)
    default = next(p.default for p in PARAMETERS if p.name == NAME)
    assert set(saved.values()) == {default}
