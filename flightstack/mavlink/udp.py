"""The UDP socket of one vehicle endpoint: bound on its own port, sending to the configured ground-station
addresses and to every peer it has heard from (as PX4's SITL links do)."""

import errno
import socket

from flightstack.mavlink.vehicle import VehicleEndpoint


class UdpLink:
    def __init__(self, endpoint: VehicleEndpoint, bind: tuple[str, int], targets: list[tuple[str, int]]):
        self.endpoint = endpoint
        self.targets = list(targets)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def poll(self) -> int:
        """Read every waiting datagram into the endpoint; returns how many."""
        n = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return n
            except OSError as err:  # ICMP port unreachable from a peer that went away
                if err.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            self.endpoint.receive(data, addr)
            n += 1

    def flush(self) -> None:
        """Send the endpoint's outbox to the targets and the peers."""
        out = self.endpoint.outbox
        if not out:
            return
        destinations = set(self.targets) | self.endpoint.peers
        for data in out:
            for dest in destinations:
                try:
                    self.sock.sendto(data, dest)
                except (BlockingIOError, ConnectionRefusedError):
                    pass
        out.clear()

    def close(self) -> None:
        self.sock.close()
