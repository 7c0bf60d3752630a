"""`quadstack fuzz --udp`: hostile datagrams into a running `quadstack sitl` vehicle over loopback UDP, and the
vehicle's reject counters read back from its SYS_STATUS; a non-loopback address is refused."""

import json

import pytest
from sitl_helpers import free_udp_port

from quadstack.cli import main


def test_fuzzing_a_sitl_vehicle_over_udp_reports_its_reject_counters(start_sitl, capsys):
    """200 datagrams at 20/s (seed 1) into vehicle 1 of a real-time SITL, once its HEARTBEAT is heard: the
    intact commands addressed to it are counted against the COMMAND_ACKs heard, and its SYS_STATUS (2 Hz)
    shows the corrupt frames it counted (errors_comm). (Known: seed 1's datagram ~40 hangs a vehicle at rest
    with issue 16's defects, so only the first seconds' counters are asserted; the run then reports it.)"""
    sitl = start_sitl()
    status = main(["fuzz", "--udp", f"127.0.0.1:{sitl.vehicle_port(1)}", "--datagrams", "200", "--rate", "20",
                   "--seconds", "30", "--seed", "1"])
    result = json.loads(capsys.readouterr().out.strip())
    udp = result["targets"]["udp"]
    assert sum(udp["sent"].values()) == 200 and udp["heartbeats"] > 0 and udp["commands"] > 0
    rejects = udp["vehicle_rejects"]
    assert rejects["corrupt"] > 0 and rejects["drop_rate_comm_cpct"] > 0, rejects
    assert status == (0 if result["ok"] else 1)


def test_fuzzing_an_address_where_no_vehicle_answers_is_an_error(monkeypatch):
    """No HEARTBEAT within the connect timeout: exit with a message, nothing fuzzed."""
    from quadstack.fuzz import udp

    monkeypatch.setattr(udp, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(SystemExit, match="no HEARTBEAT from system 1"):
        main(["fuzz", "--udp", f"127.0.0.1:{free_udp_port()}", "--datagrams", "10"])


def test_a_non_loopback_address_is_refused():
    with pytest.raises(SystemExit, match="loopback addresses only"):
        main(["fuzz", "--udp", "192.0.2.1:14601", "--datagrams", "1"])
