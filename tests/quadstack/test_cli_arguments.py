"""Every `quadstack` subcommand's bad arguments and bad input files: one line on stderr and exit status 2
(argparse's), never a traceback; addresses of the wrong direction are bad arguments too."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from e2e.sitl_helpers import free_udp_port
from positioning.calibration_file import FORMAT, VERSION
from positioning.camera import default_units
from quadstack.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("argv", [
    ["sitl", "--gcs", "udpin:127.0.0.1:14550"],
    ["sitl", "--gcs", "udp:127.0.0.1"],
    ["sitl", "--positioning", "udp:localhost:port"],
    ["positioning", "serve", "--listen", "udpout:127.0.0.1:14590"],
    ["positioning", "serve", "--listen", "tcp:127.0.0.1:14590"],
    ["positioning", "serve", "--vehicle", "1=udp:127.0.0.1:x"],
    ["positioning", "serve", "--vehicle", "udp:127.0.0.1:14601"],
    ["positioning", "serve", "--vehicle", "300=udp:127.0.0.1:14601"],
    ["positioning", "serve", "--gcs", "nonsense"],
    ["gcs", "--connect", "udp:127.0.0.1:65536"],
    ["gcs", "--connect", "udpin:127.0.0.1"],
    ["gcs", "--port", "http"],
    ["up", "--port", "-1"],
    ["up", "--mavlink-port", "70000"],
    ["replay", "flight.mcap", "--port", "x"],
])
def test_a_bad_argument_is_one_line_and_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.splitlines()) == 1
    assert err.startswith(f"quadstack {' '.join(argv[:2] if argv[0] == 'positioning' else argv[:1])}: error: "
                          f"argument {argv[-2]}")


def _calibration(path: Path) -> Path:
    """A calibration file of the default units (what positioning serve reads of it)."""
    units = [{"K": c.K.tolist(), "R": c.R.tolist(), "c": c.c.tolist()} for c in default_units()]
    path.write_text(json.dumps({"format": FORMAT, "version": VERSION, "metadata": {}, "sensor_units": units}))
    return path


@pytest.mark.parametrize("content", ["", "not json", "[1, 2]", '{"format": "x"}',
                                     json.dumps({"format": FORMAT, "version": VERSION, "sensor_units": [{}]})])
def test_positioning_serve_refuses_a_bad_calibration_file(tmp_path, capsys, content):
    path = tmp_path / "calibration.json"
    path.write_text(content)
    assert main(["positioning", "serve", "--calibration", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith(f"quadstack positioning serve: {path}: not a readable")


def test_busy_ports_are_one_line_and_exit_2(tmp_path, capsys):
    """The positioning service's --listen and the ground station's udpin: port already bound by another."""
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        assert main(["positioning", "serve", "--listen", f"udp:127.0.0.1:{port}", "--calibration",
                     str(_calibration(tmp_path / "c.json")), "--vehicle", f"1=udp:127.0.0.1:{free_udp_port()}",
                     "--gcs", f"udp:127.0.0.1:{free_udp_port()}"]) == 2
        err = capsys.readouterr().err
        assert err == f"quadstack positioning serve: --listen udp:127.0.0.1:{port}: Address already in use\n"
        assert main(["gcs", "--connect", f"udpin:127.0.0.1:{port}", "--port", "0", "--no-telemetry-log"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"quadstack gcs: --connect udpin:127.0.0.1:{port}") and "in use" in err
        assert len(err.splitlines()) == 1
    finally:
        busy.close()


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def _busy_pair() -> tuple[socket.socket, int]:
    """A UDP socket bound on 127.0.0.1 to a port whose predecessor is free: (the socket, its port)."""
    while True:
        busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as before:
            try:
                before.bind(("127.0.0.1", port - 1))
                return busy, port
            except OSError:
                busy.close()


@pytest.mark.e2e
def test_sitl_on_a_busy_port_is_one_line_and_exit_2(tmp_path):
    """`quadstack sitl --vehicles 2` as a process, vehicle 2's port bound by another: one line on stderr that
    names the vehicle and its port, exit status 2, no traceback, and it says so before compiling anything.
    A --base-port that puts vehicle 1 beyond port 65535 is refused the same way."""
    busy, port = _busy_pair()
    try:
        for base, vehicle, where, why in ((port - 2, 2, port, "Address already in use"),
                                          (65535, 1, 65536, "port must be 0-65535")):
            run = subprocess.run([sys.executable, "-m", "quadstack.cli", "sitl", "--vehicles", "2", "--base-port",
                                  str(base), "--gcs", f"udp:127.0.0.1:{free_udp_port()}", "--data-dir",
                                  str(tmp_path / "data")], capture_output=True, text=True, env=_env(), cwd=tmp_path,
                                 timeout=300)
            assert run.returncode == 2 and run.stdout == "" and "Traceback" not in run.stderr, run.stderr
            assert len(run.stderr.splitlines()) == 1
            assert run.stderr.startswith(f"quadstack sitl: vehicle {vehicle}: udp 127.0.0.1:{where}: ")
            assert why in run.stderr
    finally:
        busy.close()


@pytest.mark.e2e
def test_the_real_command_line_says_one_line(tmp_path):
    env = _env()
    run = subprocess.run([sys.executable, "-m", "quadstack.cli", "positioning", "serve", "--vehicle", "1=udp:host"],
                         capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert run.returncode == 2 and run.stdout == "" and "Traceback" not in run.stderr
    assert run.stderr.splitlines() == ["quadstack positioning serve: error: argument --vehicle: 'udp:host': not "
                                       "[udpin:|udpout:|udp:]HOST:PORT, e.g. udp:127.0.0.1:14550 (see quadstack "
                                       "positioning serve --help)"]
