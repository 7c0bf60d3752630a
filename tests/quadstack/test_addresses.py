"""The one address parser (quadstack/addresses.py): udpin: listens, udpout: sends, udp: and bare HOST:PORT take
the argument's direction (as pymavlink's mavutil has them); every malformed address is one AddressError line."""

import pytest

from quadstack.addresses import (
    LISTEN,
    SEND,
    Address,
    AddressError,
    listen_address,
    parse,
    send_address,
    vehicle_address,
)


@pytest.mark.parametrize("text, legacy, expected", [
    ("udpin:127.0.0.1:14550", SEND, Address(LISTEN, "127.0.0.1", 14550)),
    ("udpin:0.0.0.0:0", SEND, Address(LISTEN, "0.0.0.0", 0)),
    ("udpout:127.0.0.1:14601", LISTEN, Address(SEND, "127.0.0.1", 14601)),
    ("udp:localhost:14540", SEND, Address(SEND, "localhost", 14540)),
    ("udp:127.0.0.1:14590", LISTEN, Address(LISTEN, "127.0.0.1", 14590)),
    ("10.0.0.7:65535", SEND, Address(SEND, "10.0.0.7", 65535)),
    ("gcs-1.lab.example:14550", LISTEN, Address(LISTEN, "gcs-1.lab.example", 14550)),
])
def test_schemes_and_their_directions(text, legacy, expected):
    address = parse(text, legacy)
    assert address == expected
    assert parse(str(address)) == address  # the canonical text names its direction


@pytest.mark.parametrize("text, reason", [
    ("", "not \\[udpin"),
    ("udpin:127.0.0.1", "not \\[udpin"),
    ("udp:14550", "not \\[udpin"),
    ("127.0.0.1", "not \\[udpin"),
    ("udpin:127.0.0.1:14550:1", "IPv6"),
    ("udp:[::1]:14550", "IPv6"),
    ("tcp:127.0.0.1:5760", "scheme 'tcp' unknown"),
    ("udpin::14550", "no host"),
    ("udp:256.0.0.1:14550", "neither an IPv4 address nor a host name"),
    ("udp:1.2.3:14550", "neither an IPv4 address nor a host name"),
    ("udp:bad_host:14550", "neither an IPv4 address nor a host name"),
    ("udp:-bad:14550", "neither an IPv4 address nor a host name"),
    ("udp:127.0.0.1:", "port '' is not a number"),
    ("udp:127.0.0.1:65536", "port '65536' is not a number 0..65535"),
    ("udp:127.0.0.1:-1", "port '-1'"),
    ("udp:127.0.0.1:14550x", "port '14550x'"),
    ("udp:127.0.0.1:١٤٥٥٠", "is not a number"),  # Arabic-Indic digits: isdigit() but not a port
    ("udpout:127.0.0.1:0", "cannot send to port 0"),
])
def test_malformed_addresses_are_one_line_errors(text, reason):
    with pytest.raises(AddressError, match=reason) as err:
        parse(text)
    assert "\n" not in str(err.value) and repr(text) in str(err.value)


def test_each_argument_takes_its_direction_only():
    assert send_address("udp:127.0.0.1:14550") == send_address("udpout:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert listen_address("udp:127.0.0.1:14590") == listen_address("udpin:127.0.0.1:14590") == ("127.0.0.1", 14590)
    assert listen_address("127.0.0.1:0") == ("127.0.0.1", 0)
    with pytest.raises(AddressError, match="udpin: listens"):
        send_address("udpin:127.0.0.1:14550")
    with pytest.raises(AddressError, match="udpout: sends"):
        listen_address("udpout:127.0.0.1:14590")


def test_vehicle_addresses():
    assert vehicle_address("3=udp:127.0.0.1:14603") == (3, ("127.0.0.1", 14603))
    for text in ("udp:127.0.0.1:14603", "=udp:127.0.0.1:1", "0=udp:127.0.0.1:1", "256=udp:127.0.0.1:1",
                 "x=udp:127.0.0.1:1", "1=udpin:127.0.0.1:1", "1=udp:127.0.0.1"):
        with pytest.raises(AddressError):
            vehicle_address(text)


def test_the_fuzzer_s_target_goes_through_the_same_parser():
    from quadstack.fuzz.udp import loopback_address

    assert loopback_address("127.0.0.1:14601") == loopback_address("udp:127.0.0.1:14601") == ("127.0.0.1", 14601)
    for text, says in (("192.0.2.1:14601", "loopback addresses only"), ("127.0.0.1:99999", "0..65535"),
                       ("udpin:127.0.0.1:14601", "udpin: listens"), ("127.0.0.1:0", "port 0")):
        with pytest.raises(ValueError, match=says):
            loopback_address(text)
