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
