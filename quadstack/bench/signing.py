"""`quadstack bench signing`: what MAVLink 2 signing costs per frame, best of 5 runs of `frames` frames each:
an ATTITUDE packed unsigned and signed (the vehicle's send path; pymavlink signs), and the vehicle's accept
rule on a signed HEARTBEAT (SHA-256 and the stream's timestamp); and what the signing costs a vehicle that
sends the default telemetry (flightstack/mavlink/telemetry/streams.py DEFAULT_RATES_HZ), in percent of one core."""

import json
import timeit

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.signing import Signer, VehicleSigning, key_from_passphrase
from flightstack.mavlink.telemetry.streams import DEFAULT_RATES_HZ


def measure(frames: int = 20_000) -> dict:
    key = key_from_passphrase("bench")
    vehicle_mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    attitude = vehicle_mav.attitude_encode(1, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    unsigned, signed = Signer(), Signer(key)
    pack_unsigned = min(timeit.repeat(lambda: unsigned.pack(attitude, vehicle_mav), number=frames, repeat=5)) / frames
    pack_signed = min(timeit.repeat(lambda: signed.pack(attitude, vehicle_mav), number=frames, repeat=5)) / frames

    gcs_mav, gcs_signer = M.MAVLink(None, srcSystem=255, srcComponent=190), Signer(key)
    heartbeat = gcs_mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    admit = float("inf")
    for _ in range(5):
        received = [gcs_mav.parse_buffer(gcs_signer.pack(heartbeat, gcs_mav))[0] for _ in range(frames)]
        signing = VehicleSigning(1, lambda severity, text: None)
        signing.signer.key = key
        messages = iter(received)
        admit = min(admit, timeit.timeit(lambda: signing.admit(next(messages), ("127.0.0.1", 14550)),
                                         number=frames) / frames)
        assert signing.refused == 0
    telemetry_hz = sum(DEFAULT_RATES_HZ.values())
    return {"pack_unsigned_us": round(pack_unsigned * 1e6, 2), "pack_signed_us": round(pack_signed * 1e6, 2),
            "admit_signed_us": round(admit * 1e6, 2), "default_telemetry_hz": telemetry_hz,
            "signing_core_percent_per_vehicle": round((pack_signed - pack_unsigned) * telemetry_hz * 100, 3)}


def add_arguments(parser) -> None:
    """No arguments."""


def run(args) -> int:
    print(json.dumps(measure()))
    return 0
