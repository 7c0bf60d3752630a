"""Fixtures for multi-process tests: a `quadstack sitl` subprocess on free loopback ports."""

import json
import sys

import pytest
from sitl_helpers import SitlProcess, start_process

from quadstack.bench.harness import free_base_port


@pytest.fixture
def start_sitl(tmp_path):
    started: list[SitlProcess] = []

    def start(*, vehicles: int = 1, speed: float = 1.0, gcs_ports=(), seed: int = 1, params: dict | None = None,
              log_dir=None, truth=None):
        data_dir = tmp_path / f"sitl{len(started)}"
        if params:
            (data_dir / "params").mkdir(parents=True)
            for k in range(1, vehicles + 1):
                (data_dir / "params" / f"vehicle-{k}.json").write_text(json.dumps(params))
        base = free_base_port(vehicles)
        cmd = [sys.executable, "-m", "quadstack.cli", "sitl", "--vehicles", str(vehicles), "--speed", str(speed),
               "--seed", str(seed), "--base-port", str(base), "--data-dir", str(data_dir)]
        for port in gcs_ports:
            cmd += ["--gcs", f"udp:127.0.0.1:{port}"]
        if log_dir is not None:
            cmd += ["--log-dir", str(log_dir)]
        if truth is not None:
            cmd += ["--truth", str(truth)]
        proc, output = start_process(cmd, "quadstack sitl:")
        s = SitlProcess(proc, base, data_dir, output)
        started.append(s)
        return s

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait(timeout=10)
