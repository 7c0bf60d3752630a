"""`quadstack bench positioning-service`: the positioning service process under the load of N vehicles, measured
from outside.

N vehicles fly a circle 1.8 m about the room's centre, 1.5 m high, spread evenly around it (0.45 m/s, nose
along the path: at one height no vehicle hides another's markers from the units above). The room's sensor
units (quadstack/unit_emitter.py) read them; their frames are computed before the run and sent over loopback UDP at the units' 50 Hz of wall
time to `quadstack positioning serve --workers W` (a subprocess, which first simulates its calibration), whose
VISION_POSITION_ESTIMATEs arrive at N sockets of this process standing in for the vehicles. Latency: from the
instant's last frame leaving here to each pose arriving here (both on this process's monotonic clock); the
service's own figure (its LAT_MS_K health values, from its receive to its send) is reported beside it. Rate:
poses received per vehicle per second of the run. `sender_lateness_ms_p99` is how late this process itself
woke to send its frames: the machine's scheduling jitter, which the latency's tail carries too.

Targets: every vehicle at 50 Hz, and the poses (the median and the 99th percentile over all of them) within
5 ms of their readings. The machine's part of the tail is measured beside it: `sender_lateness_ms_p50/p90/p99`,
how late this process woke for its frames (a process that sleeps between frames, as the service does too, is
woken late by the same scheduler), and `load_average` (1 min, at the start and the end of the run).

`--vehicles 10,25,100` runs each size in turn and prints one JSON line per size.
"""

import gc
import json
import os
import re
import select
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.rotations import quat_from_euler
from positioning.readings_wire import encode
from quadstack.bench.harness import quadstack_command
from quadstack.commands.arguments import vehicle_counts
from quadstack.unit_emitter import FRAME_PERIOD_NS, UnitEmitter, room_sensor_units
from sim import dynamics

RADIUS_M, HEIGHT_M, SPEED_MPS, WARM_UP_FRAMES = 1.8, 1.5, 0.45, 30
TARGET_RATE_HZ, TARGET_LATENCY_MS = 50.0, 5.0  # the latency: the median over all poses


def _frames(vehicles: int, count: int) -> list[list[bytes]]:
    """The units' datagrams of `count` instants (after a warm-up in which the units lock on every marker)."""
    emitter = UnitEmitter(room_sensor_units(), list(range(1, vehicles + 1)), seed=1)
    out = []
    for n in range(count + WARM_UP_FRAMES):
        t = n * FRAME_PERIOD_NS * 1e-9
        states = {}
        for k in range(1, vehicles + 1):
            angle = 2 * np.pi * k / vehicles + SPEED_MPS / RADIUS_M * t
            x = np.zeros(dynamics.STATE_SIZE)
            x[dynamics.POS] = RADIUS_M * np.cos(angle), RADIUS_M * np.sin(angle), HEIGHT_M
            x[dynamics.QUAT] = quat_from_euler(0.0, 0.0, angle + np.pi / 2)
            states[k] = x
        datagrams = [encode(f) for f in emitter.frames(n * FRAME_PERIOD_NS, states)]
        if n >= WARM_UP_FRAMES:
            out.append(datagrams)
    return out


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds so far of a process and its children (Linux /proc)."""
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if stat.parent.name == str(pid) or fields[1] == str(pid):
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def measure(vehicles: int = 10, seconds: float = 10.0, workers: int = 1) -> dict:
    """The JSON line's figures; workers: the service's --workers."""
    count = int(round(seconds * 1e9 / FRAME_PERIOD_NS))
    frames = _frames(vehicles, count)
    units, gcs = _udp(), _udp()
    cars = {k: _udp() for k in range(1, vehicles + 1)}
    with tempfile.TemporaryDirectory() as data_dir:
        cmd = quadstack_command("positioning", "serve", "--listen", "udp:127.0.0.1:0",
                                "--gcs", f"udp:127.0.0.1:{gcs.getsockname()[1]}", "--data-dir", data_dir,
                                "--workers", str(workers))
        cmd += [f"--vehicle={k}=udp:127.0.0.1:{s.getsockname()[1]}" for k, s in cars.items()]
        service = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            ready = ""
            while not ready.startswith("quadstack positioning: serving"):
                ready = service.stdout.readline()
                if not ready:
                    raise RuntimeError("the positioning service did not start")
            address = ("127.0.0.1", int(re.search(r"units on udp [\d.]+:(\d+)", ready).group(1)))
            gc.collect()
            gc.freeze()  # no full collection of what is loaded while measuring
            load = [os.getloadavg()[0]]
            measured = _drive(frames, units, cars, gcs, address, service.pid)
            load.append(os.getloadavg()[0])
        finally:
            service.terminate()
            service.communicate(timeout=20)
    for s in [units, gcs, *cars.values()]:
        s.close()
    return _result(vehicles, seconds, count, *measured) | {"workers": workers, "load_average": load}


def _drive(frames, units, cars, gcs, address, pid):
    """Send each instant's frames on the 50 Hz schedule; stamp every datagram that comes back. Returns the
    arrivals (ns, vehicle, datagram), each instant's send time and lateness (ns), the health datagrams and the
    service's CPU use (cores)."""
    by_socket = {s: k for k, s in cars.items()}
    arrivals = []  # (receive ns, vehicle, datagram)
    health = []
    sent, late = np.zeros(len(frames), np.int64), np.zeros(len(frames), np.int64)
    period = FRAME_PERIOD_NS
    start = time.monotonic_ns() + 50_000_000
    cpu0 = _cpu_s(pid)
    n = 0
    readable = list(cars.values()) + [units, gcs]
    end = start + len(frames) * period + 1_000_000_000  # the last poses' grace
    while True:
        now = time.monotonic_ns()
        if n < len(frames) and now >= start + n * period:
            for datagram in frames[n]:
                units.sendto(datagram, address)
            sent[n] = time.monotonic_ns()
            late[n] = now - (start + n * period)
            n += 1
            continue
        if now >= end:
            break
        due = start + n * period if n < len(frames) else end
        ready, _, _ = select.select(readable, [], [], max(due - now, 0) * 1e-9)
        for s in ready:
            while True:
                try:
                    data = s.recv(65535)
                except BlockingIOError:
                    break
                stamp = time.monotonic_ns()
                if s in by_socket:
                    arrivals.append((stamp, by_socket[s], data))
                elif s is gcs:
                    health.append(data)
    return arrivals, sent, late, health, (_cpu_s(pid) - cpu0) / ((end - start) * 1e-9)


def _result(vehicles: int, seconds: float, count: int, arrivals, sent, late, health, cpu: float) -> dict:
    mav = M.MAVLink(None)
    mav.robust_parsing = True
    latencies, per_vehicle = [], {k: 0 for k in range(1, vehicles + 1)}
    per_vehicle_latency = {k: [] for k in per_vehicle}
    for stamp, k, data in arrivals:
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "VISION_POSITION_ESTIMATE":
                n = msg.usec * 1000 // FRAME_PERIOD_NS - WARM_UP_FRAMES
                per_vehicle[k] += 1
                latencies.append((stamp - sent[n]) * 1e-6)
                per_vehicle_latency[k].append(latencies[-1])
    service_latency = {}
    for data in health:
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "NAMED_VALUE_FLOAT" and msg.name.startswith("LAT_MS_") and np.isfinite(msg.value):
                service_latency.setdefault(msg.name, []).append(msg.value)
    rates = [c / seconds for c in per_vehicle.values()]
    lat = np.array(latencies) if latencies else np.array([np.nan])
    worst_service = max((float(np.median(v)) for v in service_latency.values()), default=float("nan"))
    result = {"bench": "positioning-service", "vehicles": vehicles, "seconds": seconds, "instants": count,
              "poses_expected": vehicles * count, "poses_received": sum(per_vehicle.values()),
              "rate_hz_min": min(rates), "rate_hz_mean": float(np.mean(rates)),
              "latency_ms_median": float(np.median(lat)), "latency_ms_p90": float(np.percentile(lat, 90)),
              "latency_ms_p99": float(np.percentile(lat, 99)), "latency_ms_max": float(lat.max()),
              "within_target_fraction": float(np.mean(lat < TARGET_LATENCY_MS)),
              "latency_ms_median_worst_vehicle": max((float(np.median(v)) for v in per_vehicle_latency.values() if v),
                                                     default=float("nan")),
              "service_latency_ms_median_worst_vehicle": worst_service, "service_cpu_cores": cpu,
              "sender_lateness_ms_p50": float(np.percentile(late, 50)) * 1e-6,
              "sender_lateness_ms_p90": float(np.percentile(late, 90)) * 1e-6,
              "sender_lateness_ms_p99": float(np.percentile(late, 99)) * 1e-6,
              "targets": {"rate_hz_min": TARGET_RATE_HZ, "latency_ms_median": TARGET_LATENCY_MS,
                          "latency_ms_p99": TARGET_LATENCY_MS}}
    result["targets"]["met"] = bool(result["rate_hz_min"] >= 0.99 * TARGET_RATE_HZ
                                    and result["latency_ms_median"] < TARGET_LATENCY_MS
                                    and result["latency_ms_p99"] < TARGET_LATENCY_MS)
    return result


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=vehicle_counts, default=(10,),
                        help="vehicles, or sizes run in turn, e.g. 10,25,100 (default 10)")
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds of frames sent (default 10)")
    parser.add_argument("--workers", type=int, default=1, help="the service's --workers (default 1)")


def run(args) -> int:
    for vehicles in args.vehicles:
        print(json.dumps(measure(vehicles, args.seconds, args.workers)), flush=True)
    return 0
