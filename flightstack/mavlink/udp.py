"""The UDP socket of one vehicle endpoint: bound on its own port; every configured ground-station address
(`--gcs`) is a link from the start, and every address it hears from becomes one (as PX4's SITL links do).
Each datagram goes to its own link's address. `UdpPoller` waits on many vehicles' sockets at once: a fleet
reads only the sockets that have datagrams, one system call per control period for all of them."""

import errno
import selectors
import socket

from flightstack.mavlink.endpoint import VehicleEndpoint

#: Bytes read per `poll` (once per control step) at most: a flooding client cannot stall the lockstep loop;
#: what is left waits in the socket's buffer, which the kernel bounds (and drops from when full).
RECEIVE_BYTES_PER_POLL = 64 * 1024


class UdpLink:
    def __init__(self, endpoint: VehicleEndpoint, bind: tuple[str, int], targets: list[tuple[str, int]]):
        self.endpoint = endpoint
        for target in targets:
            endpoint.add_link(target)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()

    def poll(self) -> int:
        """Read waiting datagrams into the endpoint, up to RECEIVE_BYTES_PER_POLL; returns how many."""
        n = received = 0
        while received < RECEIVE_BYTES_PER_POLL:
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
            received += len(data)
        return n

    def flush(self) -> None:
        """Send the endpoint's outbox, each datagram to its link."""
        out = self.endpoint.outbox
        for dest, data in out:
            try:
                self.sock.sendto(data, dest)
            except (BlockingIOError, ConnectionRefusedError):
                pass
        out.clear()

    def close(self) -> None:
        self.sock.close()


class UdpPoller:
    """One selector (epoll on Linux) over many UdpLinks' sockets: `poll` reads the ready ones only."""

    def __init__(self, links: list[UdpLink]):
        self.selector = selectors.DefaultSelector()
        for link in links:
            self.selector.register(link.sock, selectors.EVENT_READ, link)

    def poll(self) -> int:
        """Read every socket with datagrams waiting (UdpLink.poll, its per-poll bound each); returns how many
        datagrams."""
        return sum(key.data.poll() for key, _ in self.selector.select(0))

    def close(self) -> None:
        self.selector.close()
