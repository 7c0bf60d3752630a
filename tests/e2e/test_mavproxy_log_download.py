"""MAVProxy's own `log download` of a 3.4 MB log from `quadstack sitl` at speed 1, through a counting relay.

The relay in this file forwards every datagram both ways unchanged and counts the LOG_DATA the vehicle sends
(by offset): what was sent more than once is what MAVProxy re-requested. MAVProxy prints its own figure
("Finished downloading ... kbyte/sec N retries"). The log's bytes are random: the transfer never looks
inside, and the saved file must equal them byte for byte."""

import os
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
from sitl_helpers import free_udp_port

from flightstack.params import PARAMETERS

LOG_SIZE = 3_400_000  # bytes, the size of the log in the report
LOG_DATA_ID = 120
MIN_KBPS = 150  # what a busy 2-core machine still reaches (the target is 200 kB/s; measured figures are printed)
MAX_RESENT = 0.01  # the share of LOG_DATA sent more than once


def log_data_offsets(datagram: bytes) -> list[int]:
    """The `ofs` of every LOG_DATA in a datagram of MAVLink 2 frames (header 10 bytes, CRC 2, signature 13)."""
    out, k = [], 0
    while k + 12 <= len(datagram) and datagram[k] == 0xFD:
        length, incompat = datagram[k + 1], datagram[k + 2]
        msgid = int.from_bytes(datagram[k + 7:k + 10], "little")
        if msgid == LOG_DATA_ID:
            payload = datagram[k + 10:k + 10 + length].ljust(4, b"\0")
            out.append(struct.unpack_from("<I", payload)[0])
        k += 12 + length + (13 if incompat & 1 else 0)
    return out


class CountingRelay(threading.Thread):
    """`vehicle_side` is the sitl's --gcs; datagrams from it go to `client` (MAVProxy's udpin port) from
    `client_side`, and MAVProxy's answers back to the vehicle. Stops by itself after max_run_s."""

    def __init__(self, client: tuple[str, int], max_run_s: float = 120.0):
        super().__init__(daemon=True)
        self.client, self.max_run_s = client, max_run_s
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (self.vehicle_side, self.client_side):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            s.bind(("127.0.0.1", 0))
        self.port = self.vehicle_side.getsockname()[1]
        self.vehicle: tuple[str, int] | None = None  # learnt from its first datagram
        self.sent_offsets = Counter()  # LOG_DATA ofs -> times the vehicle sent it
        self.datagrams_down = 0
        self._halt = threading.Event()

    def run(self) -> None:
        end = time.monotonic() + self.max_run_s
        while not self._halt.is_set() and time.monotonic() < end:
            ready, _, _ = select.select([self.vehicle_side, self.client_side], [], [], 0.1)
            for s in ready:
                data, addr = s.recvfrom(65535)
                if s is self.vehicle_side:
                    self.vehicle = addr
                    self.datagrams_down += 1
                    self.sent_offsets.update(log_data_offsets(data))
                    self.client_side.sendto(data, self.client)
                elif self.vehicle is not None:
                    self.vehicle_side.sendto(data, self.vehicle)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
        self.vehicle_side.close()
        self.client_side.close()


def test_mavproxy_log_download_rate(start_sitl, tmp_path):
    """MAVProxy, typed at (`log list`, `log download 1 flight.bin`), lists the logs and downloads the 3.4 MB one: the saved file is
    the log, at MIN_KBPS or more by MAVProxy's own clock, with under 1 % of the LOG_DATA sent twice."""
    log_dir = tmp_path / "logs"
    (log_dir / "vehicle-1").mkdir(parents=True)
    content = np.random.default_rng(16).integers(0, 256, LOG_SIZE, dtype=np.uint8).tobytes()
    (log_dir / "vehicle-1" / "20261221T120000Z-flight1.mcap").write_bytes(content)
    proxy_port = free_udp_port()
    relay = CountingRelay(("127.0.0.1", proxy_port))
    relay.start()
    sitl = start_sitl(speed=1.0, gcs_ports=[relay.port], log_dir=log_dir)
    work = tmp_path / "mavproxy"
    work.mkdir()
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "HOME": str(work), "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    proxy = subprocess.Popen([sys.executable, str(bin_dir / "mavproxy.py"), f"--master=udpin:127.0.0.1:{proxy_port}"],
                             cwd=work, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proxy.stdout), daemon=True)
    reader.start()

    def wait_for(prefix: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not any(prefix in line for line in lines) and time.monotonic() < end and proxy.poll() is None:
            time.sleep(0.1)
        return any(prefix in line for line in lines)

    try:
        # typed at MAVProxy's prompt once it has the vehicle (a --cmd would go out before the link is up)
        if wait_for(f"Received {len(PARAMETERS)} parameters", 60):
            proxy.stdin.write("log list\n")
            proxy.stdin.flush()
            if wait_for("numLogs 1", 20):
                proxy.stdin.write("log download 1 flight.bin\n")
                proxy.stdin.flush()
                wait_for("Finished downloading", 90)
    finally:
        with open(f"/proc/{proxy.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        print("MAVPROXY CPU s", (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"))
        proxy.terminate()
        try:
            proxy.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proxy.kill()
            proxy.wait(timeout=10)
        reader.join(timeout=5)
        relay.stop()
    out = "".join(lines)
    finished = [line for line in lines if line.startswith("Finished downloading")]
    assert finished, out[-3000:]
    # "Finished downloading flight.bin (3400000 bytes 12.3 seconds, 276.4 kbyte/sec 0 retries)"
    words = finished[0].replace("(", " ").replace(",", " ").split()
    kbps = float(words[words.index("kbyte/sec") - 1])
    retries = int(words[words.index("retries)") - 1])
    bins = -(-LOG_SIZE // 90)
    sent = sum(count for ofs, count in relay.sent_offsets.items() if ofs < LOG_SIZE)
    resent = (sent - bins) / bins
    print(f"MAVProxy log download: {LOG_SIZE / 1e6:.1f} MB at {kbps:.0f} kB/s, {retries} re-requests, "
          f"{resent:.2%} of {bins} LOG_DATA sent again, {relay.datagrams_down} datagrams to MAVProxy")
    assert (work / "flight.bin").read_bytes() == content
    assert set(ofs for ofs in relay.sent_offsets if ofs < LOG_SIZE) == set(range(0, LOG_SIZE, 90))
    assert kbps >= MIN_KBPS, finished[0]
    assert resent < MAX_RESENT, finished[0]
    assert sitl.stop()[0] == 0
