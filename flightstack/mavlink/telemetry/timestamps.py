"""The time fields of telemetry, from the endpoint's simulated time."""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


def time_boot_ms(ep: "VehicleEndpoint") -> int:
    """Simulated time (ms), wrapped into MAVLink's uint32 time_boot_ms."""
    return (ep.now_ns // 1_000_000) & 0xFFFFFFFF


def time_usec(ep: "VehicleEndpoint") -> int:
    """Simulated time (us)."""
    return ep.now_ns // 1000
