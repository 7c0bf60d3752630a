"""`quadstack bench sitl`: a fleet's SITL as a ground station sees it, one JSON line per fleet size.

For each size N, `quadstack sitl --vehicles N --speed 1 --log-dir ...` runs as a process (its flight-log writers
started, no vehicle armed) sending to a socket of this process. Over a window after it is ready: every vehicle's
HEARTBEAT, ATTITUDE and LOCAL_POSITION_NED received per wall second (the slowest vehicle's, against the default
rates), counted from the frames' headers (MAVLink 2, unsigned: no full parse, so that the listener keeps up with
1000 vehicles); the SITL's and its writers' memory (RSS, and PSS, which shares the pages forked writers inherit
among them). At the end the SITL's own loop statistics (its last line, `quadstack sitl: loop {...}`): the share
of late steps, the achieved real-time factor, and the wall time per vehicle-step of the stepping
(LockstepVehicle.step) and of everything else, in wall and in CPU time, from which the non-stepping CPU cost per
vehicle per simulated second.
"""

import json
import os
import select
import socket
import tempfile
import time
from collections import Counter

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.telemetry.streams import DEFAULT_RATES_HZ
from quadstack.bench.harness import Process, free_base_port, free_port, quadstack_command
from quadstack.commands.arguments import vehicle_counts
from quadstack.lockstep import CONTROL_PERIOD_NS

STARTUP_S = 900.0  # s for the SITL to be ready: numba's cache cold on a loaded machine
WARMUP_S = 3.0  # s after ready before counting (the links' first slots, the machine settling)
WATCHED = {"heartbeat": M.MAVLINK_MSG_ID_HEARTBEAT, "attitude": M.MAVLINK_MSG_ID_ATTITUDE,
           "local_position": M.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
_V2_HEADER = 10  # magic, length, incompat and compat flags, sequence, system, component, 3-byte message id
_V2_CHECKSUM, _V2_SIGNATURE = 2, 13


def count_frames(datagram: bytes, counts: Counter) -> None:
    """Count each MAVLink 2 frame of a datagram by (system id, message id); a byte that starts no frame is
    skipped, as a parser resynchronises."""
    i, n = 0, len(datagram)
    while i + _V2_HEADER <= n:
        if datagram[i] != 0xFD:
            i += 1
            continue
        length, incompat = datagram[i + 1], datagram[i + 2]
        counts[datagram[i + 5], int.from_bytes(datagram[i + 7:i + 10], "little")] += 1
        i += _V2_HEADER + length + _V2_CHECKSUM + (_V2_SIGNATURE if incompat & 1 else 0)


def _memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of a process in MB; zeros once it is gone."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
    except OSError:
        return 0.0, 0.0
    return int(fields["Rss"].split()[0]) / 1024, int(fields["Pss"].split()[0]) / 1024


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


def measure(vehicles: int, seconds: float) -> dict:
    """One fleet size: the SITL at speed 1 for WARMUP_S + seconds of counting, listened to from here."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sink.bind(("127.0.0.1", free_port()))
    sink.setblocking(False)
    counts: Counter = Counter()
    with tempfile.TemporaryDirectory() as data_dir:
        sitl = Process("sitl", quadstack_command(
            "sitl", "--vehicles", str(vehicles), "--speed", "1", "--base-port", str(free_base_port(vehicles)),
            "--gcs", f"udp:127.0.0.1:{sink.getsockname()[1]}", "--data-dir", data_dir,
            "--log-dir", os.path.join(data_dir, "logs"), "--duration", str(3600)))
        try:
            sitl.wait_for_line("quadstack sitl:", STARTUP_S)
            start = time.monotonic()
            counting_from, end = start + WARMUP_S, start + WARMUP_S + seconds
            memory = None
            while (now := time.monotonic()) < end:
                sitl.check()
                select.select([sink], [], [], 0.05)
                try:
                    while True:
                        data = sink.recv(65535)
                        if now >= counting_from:
                            count_frames(data, counts)
                except BlockingIOError:
                    pass
                if memory is None and now > counting_from + seconds / 2:
                    memory = [_memory_mb(sitl.proc.pid), [_memory_mb(p) for p in _children(sitl.proc.pid)]]
        finally:
            sitl.stop()
            sink.close()
    loop_line = next((line for line in reversed(sitl.tail) if line.startswith("quadstack sitl: loop ")), None)
    loop = json.loads(loop_line.removeprefix("quadstack sitl: loop ")) if loop_line else {}
    (sitl_rss, sitl_pss), writers = memory or [(0.0, 0.0), []]
    result = {"bench": "sitl", "vehicles": vehicles, "speed": 1.0, "seconds": seconds,
              "load_average_1min": round(os.getloadavg()[0], 1),
              "late_step_fraction": loop.get("late_step_fraction"), "realtime_factor": loop.get("realtime_factor"),
              "sitl_cpu_fraction": loop.get("cpu_fraction")}
    heard = {system for system, _ in counts}
    result["vehicles_heard"] = len(heard)
    for name, message_id in WATCHED.items():
        rates = [counts[system, message_id] / seconds for system in range(1, vehicles + 1)]
        result[f"{name}_hz_min"] = round(min(rates), 2)
        result[f"{name}_hz_default"] = DEFAULT_RATES_HZ[message_id]
    steps_per_s = 1e9 / CONTROL_PERIOD_NS
    for key in ("stepping_us_per_vehicle_step", "rest_us_per_vehicle_step", "stepping_cpu_us_per_vehicle_step",
                "rest_cpu_us_per_vehicle_step"):
        result[key] = loop.get(key)
    rest_cpu = loop.get("rest_cpu_us_per_vehicle_step")
    result.update({
        "rest_cpu_ms_per_vehicle_per_sim_second": None if rest_cpu is None else round(rest_cpu * steps_per_s / 1e3, 3),
        "sitl_rss_mb": round(sitl_rss, 1), "sitl_pss_mb": round(sitl_pss, 1),
        "writers": len(writers), "writers_rss_mb": round(sum(r for r, _ in writers), 1),
        "writers_pss_mb": round(sum(p for _, p in writers), 1),
        "pss_mb_per_vehicle": round((sitl_pss + sum(p for _, p in writers)) / vehicles, 3),
    })
    return result


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=vehicle_counts, default=(25, 100), help="fleet sizes, comma-separated (default 25,100)")
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds counted per size (default 10)")


def run(args) -> int:
    for n in args.vehicles:
        print(json.dumps(measure(n, args.seconds)), flush=True)
    return 0
