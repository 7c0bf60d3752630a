"""`quadstack bench mavlink-log`: a log download from `quadstack sitl` (speed 1) by the two ground stations that
pace it differently. MAVProxy (`log download`, typed at its prompt) asks for the whole log at once and for the
gaps after 0.7 s of silence; MAVSDK (the C++ library, its native Python binding) asks for 46 080-byte chunks,
one after the other. Both are third-party code run as users run them.

The log is `--log-bytes` of seeded random bytes (the transfer never looks inside) and each download must equal it.
Figures, medians over `--repeats` downloads each, kB = 1000 bytes:
- `mavproxy_kbps`: MAVProxy's own figure ("Finished downloading ... kbyte/sec"), its clock from its first request
  to the last byte;
- `mavproxy_rerequested_pct`: the bytes it asked for again (every LOG_REQUEST_DATA of its telemetry log after a
  download's first) over the log's size;
- `mavproxy_cpu_us_per_log_data`: MAVProxy's CPU time (user + system) during a download over the log's LOG_DATA;
- `mavsdk_kbps`: the size over the wall time from asking to MAVSDK's SUCCESS.
Targets: MAVProxy at least 200 kB/s with under 1 % asked again. The machine's load average (1 min, before the
MAVProxy downloads, between, after the MAVSDK ones) is printed with them: MAVProxy spends 150-250 us of CPU per
LOG_DATA, so its figure falls with the share of a core it gets."""

import asyncio
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from quadstack.bench.harness import Process, free_port, quadstack_command

LOG_BYTES = 3_400_000
REPEATS = 3
DATA_LEN = 90  # bytes of log in one LOG_DATA
TO_THE_END = 0xFFFFFFFF
STARTUP_S = 900.0  # the sitl compiles its numba kernels on a cold cache: minutes on a loaded machine
DOWNLOAD_S = 300.0  # wall seconds one download may take before the benchmark gives up
LOG_NAME = "20261221T120000Z-flight1.mcap"


def add_arguments(parser) -> None:
    parser.add_argument("--log-bytes", type=int, default=LOG_BYTES,
                        help=f"size of the log downloaded (default {LOG_BYTES})")
    parser.add_argument("--repeats", type=int, default=REPEATS,
                        help=f"downloads by each client, medians reported (default {REPEATS})")


def write_log(log_dir: Path, size: int, seed: int = 16) -> bytes:
    """Vehicle 1's one log, `size` seeded random bytes, under log_dir (the sitl's --log-dir); its content."""
    import numpy as np

    content = np.random.default_rng(seed).integers(0, 256, size, dtype=np.uint8).tobytes()
    (log_dir / "vehicle-1").mkdir(parents=True, exist_ok=True)
    (log_dir / "vehicle-1" / LOG_NAME).write_bytes(content)
    return content


def rerequested(tlog: Path, size: int) -> list[tuple[float, int]]:
    """Per download in MAVProxy's telemetry log (each starts with a LOG_REQUEST_DATA for offset 0 to the end):
    (bytes asked for again / size, its LOG_REQUEST_DATA after the first)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    downloads: list[list[int]] = []
    while (m := log.recv_match(type="LOG_REQUEST_DATA")) is not None:
        if m.ofs == 0 and m.count == TO_THE_END:
            downloads.append([])
        elif downloads:
            downloads[-1].append(min(m.count, max(size - m.ofs, 0)))
    return [(sum(again) / size, len(again)) for again in downloads]


def start_sitl(log_dir: Path, data_dir: Path, gcs_ports: list[int], base_port: int) -> Process:
    """`quadstack sitl` at speed 1 with one vehicle serving log_dir and sending to every gcs port, once ready."""
    cmd = quadstack_command("sitl", "--vehicles", "1", "--speed", "1", "--base-port", str(base_port),
                            "--data-dir", str(data_dir), "--log-dir", str(log_dir))
    for port in gcs_ports:
        cmd += ["--gcs", f"udp:127.0.0.1:{port}"]
    sitl = Process("sitl", cmd)
    try:
        sitl.wait_for_line("quadstack sitl:", STARTUP_S)
    except BaseException:
        sitl.stop()
        raise
    return sitl


def cpu_seconds(pid: int) -> float:
    """User and system CPU seconds process pid has used (Linux's /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime: fields 14 and 15


def parse_finished(line: str) -> tuple[float, int]:
    """(kB/s, retries) of MAVProxy's "Finished downloading f.bin (3400000 bytes 12.3 seconds, 276.4 kbyte/sec
    0 retries)"."""
    words = line.replace("(", " ").replace(",", " ").split()
    return float(words[words.index("kbyte/sec") - 1]), int(words[words.index("retries)") - 1])


def mavproxy_downloads(port: int, work: Path, content: bytes, repeats: int, parameters: int) -> list[dict]:
    """MAVProxy listening on udpin port, its HOME and files in `work`: once it has the vehicle's `parameters`,
    `log list`, then `log download 1 flight-K.bin` `repeats` times, each checked against content. Per
    download: kbps, retries, rerequested (share of the log), requests (LOG_REQUEST_DATA after the first)."""
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HOME": str(work), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    proxy = Process("mavproxy", [sys.executable, str(bin_dir / "mavproxy.py"), f"--master=udpin:127.0.0.1:{port}"],
                    cwd=work, env=env)
    results = []
    try:
        proxy.wait_for_text(f"Received {parameters} parameters", 300)  # typed once it has the vehicle
        proxy.type("log list")
        proxy.wait_for_text("numLogs 1", 30)
        for k in range(repeats):
            cpu_before = cpu_seconds(proxy.proc.pid)
            proxy.type(f"log download 1 flight-{k}.bin")
            kbps, retries = parse_finished(proxy.wait_for_text("Finished downloading", DOWNLOAD_S))
            cpu = cpu_seconds(proxy.proc.pid) - cpu_before
            if (work / f"flight-{k}.bin").read_bytes() != content:
                raise RuntimeError(f"MAVProxy's download {k} differs from the log")
            results.append({"kbps": kbps, "retries": retries, "cpu_s": cpu,
                            "cpu_us_per_log_data": 1e6 * cpu / math.ceil(len(content) / DATA_LEN)})
    finally:
        proxy.stop()
    for result, (share, requests) in zip(results, rerequested(work / "mav.tlog", len(content))):
        result.update(rerequested=share, requests=requests)
    return results


async def _mavsdk_downloads(port: int, work: Path, content: bytes, repeats: int) -> list[float]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.logging import LogLevel, log_subscribe

    log_subscribe(lambda level, message, file, line: level < LogLevel.WARN)  # True: not printed (its debug chatter)
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=60.0)
        if system is None:
            raise RuntimeError("MAVSDK heard no vehicle")
        logs = LogFilesAsync(system)
        (entry,) = await asyncio.wait_for(logs.get_entries(), 60)
        rates = []
        for k in range(repeats):
            path = work / f"mavsdk-{k}.bin"
            start = time.monotonic()
            async for _ in logs.download_log_file(entry, str(path)):
                pass
            took = time.monotonic() - start
            if path.read_bytes() != content:
                raise RuntimeError(f"MAVSDK's download {k} differs from the log")
            rates.append(len(content) / 1000.0 / took)
        return rates


def mavsdk_downloads(port: int, work: Path, content: bytes, repeats: int) -> list[float]:
    """MAVSDK listening on udpin port downloads log 1 `repeats` times into work, each checked against content:
    kB/s of each."""
    return asyncio.run(asyncio.wait_for(_mavsdk_downloads(port, work, content, repeats), DOWNLOAD_S * repeats))


def _loadavg() -> float:
    return os.getloadavg()[0]


def run(args) -> int:
    print(json.dumps(measure(args.log_bytes, args.repeats)))
    return 0


def measure(log_bytes: int, repeats: int) -> dict:
    """The benchmark of the module docstring: its figures."""
    from flightstack.params import PARAMETERS

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        content = write_log(tmp / "logs", log_bytes)
        proxy_port, sdk_port = free_port(), free_port()
        sitl = start_sitl(tmp / "logs", tmp / "data", [proxy_port, sdk_port], free_port())
        try:
            (tmp / "mavproxy").mkdir()
            load_before = _loadavg()
            proxy = mavproxy_downloads(proxy_port, tmp / "mavproxy", content, repeats, len(PARAMETERS))
            load_between = _loadavg()
            sdk = mavsdk_downloads(sdk_port, tmp, content, repeats)
            load_after = _loadavg()
        finally:
            sitl.stop()
    return {
        "bench": "mavlink-log",
        "log_bytes": log_bytes,
        "mavproxy_kbps": round(statistics.median(d["kbps"] for d in proxy), 1),
        "mavproxy_rerequested_pct": round(100 * statistics.median(d["rerequested"] for d in proxy), 2),
        "mavsdk_kbps": round(statistics.median(sdk), 1),
        "mavproxy_cpu_us_per_log_data": round(statistics.median(d["cpu_us_per_log_data"] for d in proxy), 1),
        "mavproxy_runs": [{"kbps": d["kbps"], "rerequested_pct": round(100 * d["rerequested"], 2),
                           "requests": d["requests"], "cpu_s": round(d["cpu_s"], 2)} for d in proxy],
        "mavsdk_runs_kbps": [round(r, 1) for r in sdk],
        "loadavg_1min": [round(load_before, 2), round(load_between, 2), round(load_after, 2)],
        "targets": {"mavproxy_kbps": 200, "mavproxy_rerequested_pct": 1.0},
    }
