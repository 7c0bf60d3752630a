"""Helpers for multi-process tests: free loopback ports and a `quadstack sitl` subprocess handle."""

import signal
import socket
import subprocess
import time


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SitlProcess:
    def __init__(self, proc: subprocess.Popen, base_port: int, data_dir):
        self.proc, self.base_port, self.data_dir = proc, base_port, data_dir

    def vehicle_port(self, system_id: int) -> int:
        return self.base_port + system_id

    def stop(self) -> tuple[int, str]:
        """SIGTERM, as a service manager would; returns (exit code, stdout)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, _ = self.proc.communicate(timeout=20)
        return self.proc.returncode, out


def wait_until(predicate, timeout: float, interval: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise TimeoutError("condition not met")


class MavSocket:
    """A MAVLink 2 client (pymavlink's common dialect) on its own 127.0.0.1 UDP socket, talking to one
    remote address. Unlike mavutil's connections it keeps each datagram's source address, and it can send
    a GCS HEARTBEAT once per `heartbeat_period` wall seconds from inside its receive loops."""

    def __init__(self, remote: tuple[str, int], source_system: int = 255, source_component: int = 190,
                 heartbeat_period: float | None = None):
        from pymavlink.dialects.v20 import common as mavlink

        self.M = mavlink
        self.remote = remote
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.address = self.sock.getsockname()
        self.mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.heartbeat_period = heartbeat_period
        self._last_heartbeat = -float("inf")
        self.sent = 0
        self.received: list[tuple[tuple[str, int], object]] = []  # (source address, message), if `keep`
        self.keep = False

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.remote)
        self.sent += 1

    def _heartbeat_if_due(self) -> None:
        if self.heartbeat_period is not None and time.monotonic() - self._last_heartbeat >= self.heartbeat_period:
            self._last_heartbeat = time.monotonic()
            self.send(self.mav.heartbeat_encode(self.M.MAV_TYPE_GCS, self.M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def poll(self, timeout: float):
        """Messages of the next datagram as [(source address, message)], [] when none came within timeout."""
        self._heartbeat_if_due()
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return []
        out = [(addr, m) for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        if self.keep:
            self.received += out
        return out

    def wait(self, predicate, timeout: float):
        """The first message for which predicate(message) is true, or None after `timeout` wall seconds."""
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            for _addr, msg in self.poll(min(left, 0.1)):
                if predicate(msg):
                    return msg
        return None

    def wait_type(self, kind: str, timeout: float, condition=lambda m: True):
        return self.wait(lambda m: m.get_type() == kind and condition(m), timeout)

    def close(self) -> None:
        self.sock.close()
