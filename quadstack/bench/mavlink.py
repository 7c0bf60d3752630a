"""`quadstack bench mavlink`: the MAVLink side measured from outside, as a ground station sees it.

- params: wall time of a full PARAM_REQUEST_LIST download on loopback, client in this process, vehicle in
  a `quadstack sitl` subprocess (target <= 0.5 s).
- attitude: ATTITUDE asked for at 100 Hz with SET_MESSAGE_INTERVAL, then received for `seconds`; gaps are
  judged on the vehicle's own time_boot_ms (a step of more than 10 ms is a gap), so a busy client cannot
  fake a clean stream.
- fleet: N vehicles in one in-process Sitl at full speed, telemetry at the default rates sent over real
  UDP sockets to a sink: the simulated/wall time ratio (target >= 1 for 25).
"""

import json
import socket
import subprocess
import tempfile
import time

from pymavlink import mavutil

from quadstack.bench.harness import free_port, quadstack_command
from quadstack.sitl import Sitl


def _client_measurements(seconds: float) -> dict:
    gcs_port, base = free_port(), free_port()
    with tempfile.TemporaryDirectory() as data_dir:
        proc = subprocess.Popen(quadstack_command("sitl", "--speed", "1", "--base-port", str(base),
                                                  "--gcs", f"udp:127.0.0.1:{gcs_port}", "--data-dir", data_dir,
                                                  "--duration", str(seconds + 30)), stdout=subprocess.DEVNULL)
        try:
            m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
            m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # a busy client loses nothing queued
            m.wait_heartbeat(timeout=300)  # the sitl's first heartbeat follows its numba compilation: minutes cold
            sysid = m.target_system
            time.sleep(1.0)
            while m.recv_match(blocking=False) is not None:  # drain what queued meanwhile
                pass
            start = time.perf_counter()
            m.mav.param_request_list_send(sysid, 1)
            seen, count = set(), None
            while count is None or len(seen) < count:
                msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
                if msg is None:
                    break
                seen.add(msg.param_index)
                count = msg.param_count
            params_s = time.perf_counter() - start

            m.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                    mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE, 10_000, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            stamps, deadline, next_hb = [], time.monotonic() + seconds, 0.0
            while time.monotonic() < deadline:
                if time.monotonic() > next_hb:
                    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    next_hb = time.monotonic() + 1.0
                msg = m.recv_match(type="ATTITUDE", blocking=True, timeout=1)
                if msg is not None:
                    stamps.append(msg.time_boot_ms)
            steps = [b - a for a, b in zip(stamps[5:], stamps[6:])]  # skip the switch-over
            span_s = (stamps[-1] - stamps[5]) / 1000 if len(stamps) > 6 else 0.0
        finally:
            proc.terminate()
            proc.wait(timeout=20)
    return {
        "params": len(seen),
        "param_count": count,
        "param_download_s": round(params_s, 4),
        "attitude_interval_ack": ack.result if ack else None,
        "attitude_messages": len(stamps),
        "attitude_span_s": round(span_s, 2),
        "attitude_rate_hz": round((len(steps)) / span_s, 2) if span_s else 0.0,
        "attitude_gaps": sum(1 for s in steps if s > 10),
        "attitude_max_step_ms": max(steps) if steps else None,
    }


def _fleet_realtime_factor(vehicles: int, sim_seconds: float) -> float:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    with tempfile.TemporaryDirectory() as data_dir:
        sitl = Sitl(vehicles, speed=0.0, gcs=[f"udp:127.0.0.1:{sink.getsockname()[1]}"], base_port=free_port(),
                    data_dir=data_dir)
        try:
            sitl.run(1.0)  # compiles or loads every kernel
            start, first = time.perf_counter(), sitl.sim_time_s
            end = first + sim_seconds
            while sitl.sim_time_s < end:
                sitl.step()
                try:
                    while True:
                        sink.recv(65535)
                except BlockingIOError:
                    pass
            wall = time.perf_counter() - start
        finally:
            sitl.close()
            sink.close()
    return sim_seconds / wall


def measure(vehicles: int = 25, seconds: float = 60.0) -> dict:
    result = {"bench": "mavlink"}
    result.update(_client_measurements(seconds))
    result["fleet_vehicles"] = vehicles
    result["fleet_realtime_factor"] = round(_fleet_realtime_factor(vehicles, 20.0), 2)
    return result


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=25, help="vehicles of the fleet measurement (default 25)")
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of 100 Hz ATTITUDE (default 60)")


def run(args) -> int:
    print(json.dumps(measure(args.vehicles, args.seconds)))
    return 0
