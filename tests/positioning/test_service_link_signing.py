"""The positioning service signs (positioning/service_link.py with a signing key): its poses verify under
the key in pymavlink's verifier, and a vehicle that signs with that key admits them while it refuses the
unsigned poses of a service without the key."""

from pymavlink.dialects.v20 import common as M
from test_service_link import _drain, _serve_instant, _socket

from flightstack.mavlink.signing import VehicleSigning, key_from_passphrase
from positioning.camera import default_units
from positioning.service import PositioningService
from positioning.service_link import ServiceLink
from sim.sensor_units import thesis_vehicle

KEY = key_from_passphrase("positioning")


def _poses(signing_key: bytes | None) -> list[bytes]:
    """The datagrams vehicle 1 gets from a service (optionally signing) over three instants."""
    car, gcs, unit = _socket(), _socket(), _socket()
    core = PositioningService(default_units(), {sid: thesis_vehicle(sid - 1).marker_ids for sid in (1, 2)})
    link = ServiceLink(core, ("127.0.0.1", 0), {1: car.getsockname(), 2: _socket().getsockname()},
                       [gcs.getsockname()], signing_key=signing_key)
    try:
        for n in range(3):
            _serve_instant(link, unit, n)
        return _drain(car)
    finally:
        link.close()
        for s in (car, gcs, unit):
            s.close()


def _vehicle_admits(datagrams: list[bytes]) -> tuple[list[str], VehicleSigning]:
    signing = VehicleSigning(1, lambda severity, text: None)
    signing.signer.key = KEY
    parser = M.MAVLink(None)
    admitted = [m.get_type() for d in datagrams for m in parser.parse_buffer(d) or [] if signing.admit(m)]
    return admitted, signing


def test_a_signing_service_s_poses_verify_and_are_admitted():
    datagrams = _poses(KEY)
    verifier = M.MAVLink(None)
    verifier.signing.secret_key = KEY
    verified = [m for d in datagrams for m in verifier.parse_buffer(d) or []]
    assert sorted(m.get_type() for m in verified) == ["HEARTBEAT"] + ["VISION_POSITION_ESTIMATE"] * 3
    assert all(m.get_signed() for m in verified)
    admitted, signing = _vehicle_admits(datagrams)
    assert admitted.count("VISION_POSITION_ESTIMATE") == 3 and signing.refused == 0


def test_an_unsigned_service_s_poses_are_refused_by_a_signing_vehicle():
    admitted, signing = _vehicle_admits(_poses(None))
    assert admitted == ["HEARTBEAT"] and signing.refused_by_reason == {"unsigned": 3}
