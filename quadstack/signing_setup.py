"""`quadstack signing setup|off`: give one vehicle a MAVLink 2 signing key, or turn its signing off, and
confirm it. The key is the SHA-256 of a passphrase, as MAVProxy's `signing setup PASSPHRASE` makes it, so
MAVProxy (`signing key PASSPHRASE`) and `quadstack gcs --signing-passphrase` can then talk to the vehicle.

From a socket of its own it sends GCS HEARTBEATs (accepted unsigned) until the vehicle answers, then one
SETUP_SIGNING, signed with the current key when the vehicle already signs (it refuses an unsigned one
then), and waits for the vehicle's STATUSTEXT: "signing on" in a frame signed with the new key, or
"signing off". The vehicle accepts SETUP_SIGNING only from its own machine: the key travels in clear.
"""

import socket
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.signing import Signer, frame_signature, key_from_passphrase, signature_valid, signing_time

GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, 190


class SigningSetupError(RuntimeError):
    """The vehicle did not answer, or refused the SETUP_SIGNING (its STATUSTEXT is the message)."""


def key_from(passphrase: str | None, key_file: str | None) -> bytes | None:
    """The key of a passphrase given as text or as the first line of a file; None when neither is given."""
    if key_file is not None:
        lines = Path(key_file).read_text().splitlines()
        passphrase = lines[0] if lines else ""
    if passphrase is None:
        return None
    if not passphrase:
        raise ValueError("an empty passphrase is no key")
    return key_from_passphrase(passphrase)


def signing_options(args) -> list[str]:
    """The command-line options that give another quadstack process the key `args` give (--signing-key FILE
    or --signing-passphrase TEXT)."""
    if args.signing_key:
        return ["--signing-key", args.signing_key]
    return ["--signing-passphrase", args.signing_passphrase] if args.signing_passphrase else []


def set_up(vehicle: tuple[str, int], key: bytes | None, current_key: bytes | None = None,
           timeout_s: float = 10.0) -> str:
    """Send SETUP_SIGNING with `key` (None: the all-zero key, signing off) to the vehicle at `vehicle`
    (host, port), signed with `current_key`; returns the vehicle's confirmation. Raises SigningSetupError."""
    mav = M.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    mav.robust_parsing = True
    signer = Signer(current_key)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1" if vehicle[0] in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
        sock.settimeout(0.1)
        end = time.monotonic() + timeout_s
        system_id, next_heartbeat = None, 0.0
        while time.monotonic() < end:
            if system_id is None and time.monotonic() >= next_heartbeat:
                next_heartbeat = time.monotonic() + 1.0
                sock.sendto(signer.pack(mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0), mav),
                            vehicle)
            try:
                data, _ = sock.recvfrom(65535)
            except (socket.timeout, ConnectionRefusedError):
                continue
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA" or msg.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1:
                    continue
                if system_id is None and msg.get_type() == "HEARTBEAT":
                    system_id = msg.get_srcSystem()
                    setup = mav.setup_signing_encode(system_id, M.MAV_COMP_ID_AUTOPILOT1, list(key or bytes(32)),
                                                     signing_time(time.time()) if key else 0)
                    sock.sendto(signer.pack(setup, mav), vehicle)
                elif system_id is not None and msg.get_type() == "STATUSTEXT":
                    if "SETUP_SIGNING" in msg.text and "refused" in msg.text:
                        raise SigningSetupError(f"vehicle {system_id}: {msg.text}")
                    if key is None and msg.text == "signing off":
                        return f"vehicle {system_id}: signing off"
                    frame = msg.get_msgbuf()
                    if key is not None and msg.text.startswith("signing on") and frame_signature(frame) is not None \
                            and signature_valid(frame, key):
                        return f"vehicle {system_id}: {msg.text}, its frames signed with the new key"
    raise SigningSetupError(f"no confirmation from {vehicle[0]}:{vehicle[1]} within {timeout_s:.0f} s" + (
        " (no HEARTBEAT heard)" if system_id is None else
        " (if the vehicle signs already, give its current passphrase)" if current_key is None else ""))
