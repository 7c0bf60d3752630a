"""The vehicle's UDP socket (flightstack/mavlink/udp.py) on loopback, with a real endpoint: a configured
ground address gets telemetry before it speaks, an answer goes back to the address that asked, and one
poll reads at most RECEIVE_BYTES_PER_POLL, leaving the rest for the next."""

import select
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Commander
from flightstack.mavlink.endpoint import VehicleEndpoint
from flightstack.mavlink.udp import RECEIVE_BYTES_PER_POLL, UdpLink, UdpPoller
from flightstack.onboard import FlightStack

WAIT_S = 30.0  # generous: the machine is shared


def client_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(WAIT_S)
    return sock


@pytest.fixture
def sockets():
    opened = []

    def make() -> socket.socket:
        opened.append(client_socket())
        return opened[-1]

    yield make
    for sock in opened:
        sock.close()


def vehicle_link(targets) -> UdpLink:
    endpoint = VehicleEndpoint(1, Commander(FlightStack()))
    return UdpLink(endpoint, ("127.0.0.1", 0), targets)


def parse(data: bytes) -> list:
    parser = M.MAVLink(None)
    return parser.parse_buffer(data) or []


def test_a_configured_ground_address_gets_the_heartbeat_before_it_speaks(sockets):
    gcs = sockets()
    link = vehicle_link([gcs.getsockname()])
    try:
        link.endpoint.tick(0)
        link.flush()
        assert not link.endpoint.outbox
        messages = parse(gcs.recvfrom(65535)[0])
        assert messages[0].get_type() == "HEARTBEAT" and messages[0].get_srcSystem() == 1
    finally:
        link.close()


def test_a_ping_is_answered_to_the_address_it_came_from(sockets):
    gcs, other = sockets(), sockets()
    link = vehicle_link([])
    try:
        mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        other.sendto(mav.ping_encode(123456, 42, 0, 0).pack(mav), link.address)
        assert select.select([link.sock], [], [], WAIT_S)[0]
        assert link.poll() == 1
        link.flush()
        reply = parse(other.recvfrom(65535)[0])
        assert [(m.get_type(), m.seq, m.target_system, m.target_component) for m in reply] == [("PING", 42, 255, 190)]
        gcs.settimeout(0.2)  # nothing was meant for it: it never spoke and is not configured
        with pytest.raises(socket.timeout):
            gcs.recvfrom(65535)
    finally:
        link.close()


def test_one_poll_reads_at_most_64_kb_and_the_next_reads_the_rest(sockets):
    """100 datagrams of 40 GCS heartbeats (840 bytes each, 84 kB): the first poll stops once 64 kB are read
    (79 datagrams), the second reads the other 21; every heartbeat reaches the endpoint."""
    gcs = sockets()
    link = vehicle_link([])
    try:
        mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        datagram = b"".join(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
                            for _ in range(40))
        for _ in range(100):
            gcs.sendto(datagram, link.address)
        assert select.select([link.sock], [], [], WAIT_S)[0]
        first = link.poll()
        assert first == -(-RECEIVE_BYTES_PER_POLL // len(datagram)) == 79
        assert link.poll() == 100 - first
        assert link.endpoint.received == 100 * 40
    finally:
        link.close()


def test_one_poller_reads_only_the_sockets_with_datagrams(sockets):
    """Three vehicles' sockets under one UdpPoller: a datagram to the second is read into its endpoint alone,
    and a poll with nothing waiting reads nothing."""
    links = [vehicle_link([]) for _ in range(3)]
    poller = UdpPoller(links)
    try:
        assert poller.poll() == 0
        client = sockets()
        mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        client.sendto(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav),
                      links[1].address)
        end = time.monotonic() + WAIT_S
        read = 0
        while read == 0 and time.monotonic() < end:  # loopback delivers at once, a loaded kernel soon
            read = poller.poll()
        assert read == 1 and [link.endpoint.received for link in links] == [0, 1, 0]
        assert poller.poll() == 0
    finally:
        poller.close()
        for link in links:
            link.close()
