"""Fixtures for multi-process tests: a `quadstack sitl` subprocess on free loopback ports."""

import signal
import socket
import subprocess
import sys
import time

import pytest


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


@pytest.fixture
def start_sitl(tmp_path):
    started: list[SitlProcess] = []

    def start(*, vehicles: int = 1, speed: float = 1.0, gcs_ports=(), seed: int = 1, params: dict | None = None):
        data_dir = tmp_path / f"sitl{len(started)}"
        if params:
            import json

            (data_dir / "params").mkdir(parents=True)
            for k in range(1, vehicles + 1):
                (data_dir / "params" / f"vehicle-{k}.json").write_text(json.dumps(params))
        base = free_udp_port()
        cmd = [sys.executable, "-m", "quadstack.cli", "sitl", "--vehicles", str(vehicles), "--speed", str(speed),
               "--seed", str(seed), "--base-port", str(base), "--data-dir", str(data_dir)]
        for port in gcs_ports:
            cmd += ["--gcs", f"udp:127.0.0.1:{port}"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        line = proc.stdout.readline()
        assert line.startswith("quadstack sitl:"), line + (proc.stdout.read() if proc.poll() is not None else "")
        s = SitlProcess(proc, base, data_dir)
        started.append(s)
        return s

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait(timeout=10)


def wait_until(predicate, timeout: float, interval: float = 0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise TimeoutError("condition not met")
