"""The one parser of the project's UDP addresses (every --connect, --listen, --gcs, --vehicle, --positioning),
with pymavlink's mavutil and MAVSDK's meaning of the schemes:

- `udpin:HOST:PORT` listens: bind HOST:PORT and answer whoever sends (mavutil's input=True, MAVSDK's udpin://);
- `udpout:HOST:PORT` sends to HOST:PORT from an ephemeral port (mavutil's input=False, MAVSDK's udpout://);
- `udp:HOST:PORT` and a bare `HOST:PORT` take the direction the argument gives them (mavutil's legacy `udp:`,
  which lets the caller choose; MAVProxy's --out udp: sends; MAVSDK's deprecated udp:// listens): sending,
  except for a --listen address.

HOST is a dotted IPv4 address or a host name; PORT 0..65535 (0: any free port, only to listen). IPv4 only: the
project's sockets are AF_INET. Every malformed address raises AddressError with a one-line reason.
"""

import ipaddress
import re
from typing import NamedTuple

LISTEN, SEND = "listen", "send"
SCHEMES = {"udpin": LISTEN, "udpout": SEND}
_HOST_NAME = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)(\.(?!-)[A-Za-z0-9-]{1,63}(?<!-))*")


class AddressError(ValueError):
    """A malformed address, or one of the wrong direction for its argument."""


class Address(NamedTuple):
    direction: str  # LISTEN or SEND
    host: str
    port: int

    @property
    def endpoint(self) -> tuple[str, int]:
        """(host, port), as socket.bind and socket.sendto take it."""
        return self.host, self.port

    def __str__(self) -> str:
        return f"{'udpin' if self.direction == LISTEN else 'udpout'}:{self.host}:{self.port}"


def parse(text: str, legacy: str = SEND) -> Address:
    """The address in 'udpin:HOST:PORT', 'udpout:HOST:PORT', 'udp:HOST:PORT' or 'HOST:PORT'; `legacy` is the
    direction of the last two (LISTEN or SEND)."""
    parts = text.split(":")
    if len(parts) == 3 and parts[0] in (*SCHEMES, "udp"):
        direction, host, port = SCHEMES.get(parts[0], legacy), parts[1], parts[2]
    elif len(parts) == 2 and parts[0] not in (*SCHEMES, "udp"):
        direction, host, port = legacy, parts[0], parts[1]
    elif len(parts) == 3 and parts[0].isalpha():
        raise AddressError(f"{text!r}: scheme {parts[0]!r} unknown (udpin:, udpout: or udp:)")
    elif len(parts) > 3:
        raise AddressError(f"{text!r}: not [udpin:|udpout:|udp:]HOST:PORT (IPv6 is not supported)")
    else:
        raise AddressError(f"{text!r}: not [udpin:|udpout:|udp:]HOST:PORT, e.g. udp:127.0.0.1:14550")
    if not host:
        raise AddressError(f"{text!r}: no host (HOST:PORT, e.g. udp:127.0.0.1:14550)")
    if not _valid_host(host):
        raise AddressError(f"{text!r}: host {host!r} is neither an IPv4 address nor a host name")
    if not (port.isascii() and port.isdigit()) or not 0 <= int(port) <= 65535:
        raise AddressError(f"{text!r}: port {port!r} is not a number 0..65535")
    if int(port) == 0 and direction == SEND:
        raise AddressError(f"{text!r}: cannot send to port 0")
    return Address(direction, host, int(port))


def _valid_host(host: str) -> bool:
    if host.replace(".", "").isdigit():
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return False
        return True
    return _HOST_NAME.fullmatch(host) is not None and len(host) <= 253


def send_address(text: str) -> tuple[str, int]:
    """(host, port) to send to, from 'udp:HOST:PORT', 'udpout:HOST:PORT' or 'HOST:PORT'; udpin: is refused."""
    address = parse(text, SEND)
    if address.direction != SEND:
        raise AddressError(f"{text!r}: udpin: listens; this address is where to send (udp:HOST:PORT)")
    return address.endpoint


def listen_address(text: str) -> tuple[str, int]:
    """(host, port) to bind, from 'udp:HOST:PORT', 'udpin:HOST:PORT' or 'HOST:PORT'; udpout: is refused."""
    address = parse(text, LISTEN)
    if address.direction != LISTEN:
        raise AddressError(f"{text!r}: udpout: sends; this address is where to listen (udpin:HOST:PORT)")
    return address.endpoint


def vehicle_address(text: str) -> tuple[int, tuple[str, int]]:
    """(K, (host, port)) of 'K=udp:HOST:PORT': vehicle K (a MAVLink system id, 1..255) and where to send to it."""
    system_id, sep, address = text.partition("=")
    if not sep or not (system_id.isascii() and system_id.isdigit()) or not 1 <= int(system_id) <= 255:
        raise AddressError(f"{text!r}: not K=udp:HOST:PORT with K a system id 1..255")
    return int(system_id), send_address(address)
