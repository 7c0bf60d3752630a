"""`quadstack fuzz --udp`: hostile datagrams into a running `quadstack sitl` vehicle over loopback UDP, and the
vehicle's reject counters read back from its SYS_STATUS; a non-loopback address is refused."""

import json

import pytest

from quadstack.cli import main


def test_fuzzing_a_sitl_vehicle_over_udp_reports_its_reject_counters(start_sitl, capsys):
    """400 datagrams at 200/s (seed 1) into vehicle 1 of a real-time SITL: its HEARTBEATs arrive, the intact
    commands addressed to it are counted against the COMMAND_ACKs heard, and its last SYS_STATUS shows
    corrupt, refused and not-for-us input counted (errors_comm, errors_count1, errors_count3)."""
    sitl = start_sitl()
    status = main(["fuzz", "--udp", f"127.0.0.1:{sitl.vehicle_port(1)}", "--datagrams", "400", "--rate", "200",
                   "--seconds", "30", "--seed", "1"])
    result = json.loads(capsys.readouterr().out.strip())
    udp = result["targets"]["udp"]
    assert sum(udp["sent"].values()) == 400 and udp["heartbeats"] > 0
    assert udp["commands"] > 0 and udp["acks"] > 0
    rejects = udp["vehicle_rejects"]
    assert rejects["corrupt"] > 0 and rejects["refused"] > 0 and rejects["not_for_us"] > 0, rejects
    assert status == (0 if result["ok"] else 1)


def test_a_non_loopback_address_is_refused():
    with pytest.raises(SystemExit, match="loopback addresses only"):
        main(["fuzz", "--udp", "192.0.2.1:14601", "--datagrams", "1"])
