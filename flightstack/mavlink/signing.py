"""MAVLink 2 message signing on the vehicle: its signer, its signing state and accept rule, its key file.

A signed frame ends in 13 bytes: the link id, a 48-bit timestamp (10 us units since 2015-01-01 UTC) and the
first 6 bytes of SHA-256(secret key + the frame up to and including the timestamp). Timestamps come from the
wall clock (as mavutil and MAVProxy take them), at least one more than the last one sent or accepted.

The vehicle verifies frames here rather than in pymavlink's parser: pymavlink's check_signature records a
stream's timestamp before it checks the signature (one forged frame with a late timestamp would lock the
ground station's stream out), and refuses with a BAD_DATA that no longer says what or why. Order and
windows follow the C library: signature, then the stream's last timestamp (link id, system, component),
a new stream at most one minute behind. pymavlink packs and signs outgoing frames (`Signer.pack`); the
MAVLink object keeps no key between frames, so its parser verifies nothing.

With signing on, only authentic messages reach the endpoint, except ALLOW_UNSIGNED. SETUP_SIGNING is handled
here: from this machine only (the key travels in clear), and with signing on it must be signed with the
current key, like every other message; an all-zero key turns signing off. The key, the last timestamp and
every stream's last timestamp are kept in a key file (mode 0600), saved on every change of key, once a
minute of timestamps and when the vehicle stops, and loaded at start.
"""

import hashlib
import hmac
import ipaddress
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import common as M

EPOCH_2015_S = 1_420_070_400  # 2015-01-01T00:00:00Z in Unix seconds
TICKS_PER_S = 100_000  # signing timestamps count 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a stream not seen before may be this far behind our timestamp
SAVE_EVERY = 60 * TICKS_PER_S  # the spec: store the timestamp at least once a minute
NOTICE_INTERVAL_S = 1.0  # at most one STATUSTEXT about refused messages per second (wall clock)
KEY_BYTES = 32
SIGNATURE_BYTES = 13  # link id, timestamp (6), signature (6)

#: Accepted unsigned (or badly signed) while signing is on. HEARTBEAT lets a ground station without the key
#: see the vehicle and read why it is refused (only a signed GCS HEARTBEAT holds off the link-loss failsafe,
#: see `trusted`); RADIO_STATUS comes from radios that do not sign; ADSB_VEHICLE and COLLISION are traffic
#: reports, accepted unsigned as PX4 does. None of them commands, configures or feeds the flight stack.
ALLOW_UNSIGNED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS,
                            M.MAVLINK_MSG_ID_ADSB_VEHICLE, M.MAVLINK_MSG_ID_COLLISION})


class SigningKeyError(ValueError):
    """A key file that cannot be read: the vehicle does not start rather than start with signing off."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: its SHA-256, as MAVProxy's `signing setup PASSPHRASE` makes it."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def signing_time(unix_s: float) -> int:
    """A signing timestamp (10 us units since 2015-01-01 UTC) of a Unix time in seconds."""
    return int((max(unix_s, EPOCH_2015_S) - EPOCH_2015_S) * TICKS_PER_S)


def frame_signature(frame) -> tuple[int, int] | None:
    """(link id, timestamp) of a MAVLink 2 frame's signature block, None when the frame is not signed."""
    if len(frame) < 12 + SIGNATURE_BYTES or frame[0] != M.PROTOCOL_MARKER_V2 or not frame[2] & M.MAVLINK_IFLAG_SIGNED:
        return None
    return frame[-13], int.from_bytes(frame[-12:-6], "little")


def signature_valid(frame, key: bytes) -> bool:
    """Whether a signed frame's 6 signature bytes are those of `key`."""
    digest = hashlib.sha256(key + bytes(frame[:-6])).digest()[:6]
    return hmac.compare_digest(digest, bytes(frame[-6:]))


class Signer:
    """Signs outgoing frames with one key on one link id; None: frames go out unsigned."""

    def __init__(self, key: bytes | None = None, link_id: int = 0, clock: Callable[[], float] = time.time):
        self.key = key
        self.link_id = link_id
        self.clock = clock  # Unix seconds
        self.timestamp = 0  # the last one used (sent or accepted), 10 us units since 2015

    def now(self) -> int:
        """The timestamp the next frame would carry: the clock's, or one more than the last one used."""
        return max(self.timestamp + 1, signing_time(self.clock()))

    def pack(self, msg, mav: M.MAVLink) -> bytes:
        """`msg` packed by `mav` (its sequence number and ids), signed when there is a key."""
        if self.key is None:
            return msg.pack(mav)
        self.timestamp = self.now()
        s = mav.signing
        s.secret_key, s.link_id, s.timestamp, s.sign_outgoing = self.key, self.link_id, self.timestamp, True
        try:
            return msg.pack(mav)
        finally:
            s.secret_key, s.sign_outgoing = None, False


def _local(address) -> bool:
    """A peer on this machine (a loopback address), or None: delivered in process."""
    if address is None:
        return True
    try:
        return ipaddress.ip_address(address[0]).is_loopback
    except ValueError:
        return False


class VehicleSigning:
    """One vehicle's signing: off until a SETUP_SIGNING (or a key file) gives it a key. `admit` decides every
    parsed message, `pack` signs every sent one, `notify(severity, text)` sends a STATUSTEXT."""

    def __init__(self, system_id: int, notify: Callable[[int, str], None], clock: Callable[[], float] = time.time):
        self.system_id = system_id
        self.notify = notify
        self.signer = Signer(clock=clock)
        self.streams: dict[tuple[int, int, int], int] = {}  # (link id, system, component) -> last timestamp
        self.key_file: Path | None = None
        self.refused = 0  # messages refused since start
        self.refused_by_reason: Counter = Counter()
        self._saved_timestamp = 0
        self._next_notice_s = -float("inf")

    @property
    def on(self) -> bool:
        return self.signer.key is not None

    # ----- the endpoint's hooks -----
    def admit(self, msg, address=None) -> bool:
        """Whether the endpoint may handle `msg`, from `address` ((host, port); None: in process). With signing
        on: signed with the key and newer than its stream's last timestamp, or in ALLOW_UNSIGNED. SETUP_SIGNING
        is handled here and never passed on. BAD_DATA passes (the endpoint drops it)."""
        if msg.get_type() == "BAD_DATA":
            return True
        if self.on:
            refusal = self._authenticate(msg)
            if refusal is not None and msg.get_msgId() not in ALLOW_UNSIGNED:
                self._refuse(msg, refusal)
                return False
        if msg.get_msgId() == M.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._setup(msg, address)
            return False
        return True

    def trusted(self, msg) -> bool:
        """Whether an admitted message may act as its sender's word (e.g. a GCS HEARTBEAT for the link-loss
        failsafe): signing is off, or the message was signed with the key."""
        return not self.on or msg.get_signed()

    def pack(self, msg, mav: M.MAVLink) -> bytes:
        """`msg` packed by `mav`, signed when signing is on."""
        data = self.signer.pack(msg, mav)
        if self.on and self.key_file is not None and self.signer.timestamp - self._saved_timestamp >= SAVE_EVERY:
            self.save()
        return data

    # ----- accept rule -----
    def _authenticate(self, msg) -> str | None:
        """None when `msg` is authentic (it is then marked signed and its stream advanced), else why not."""
        frame = msg.get_msgbuf()
        signature = frame_signature(frame)
        if signature is None:
            return "unsigned"
        if not signature_valid(frame, self.signer.key):
            return "wrong signature"
        link_id, stamp = signature
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is not None and stamp <= last:
            return "replayed"
        if last is None and stamp + NEW_STREAM_WINDOW < self.signer.now():
            return "stale"
        self.streams[stream] = stamp
        self.signer.timestamp = max(self.signer.timestamp, stamp)
        msg._signed, msg._link_id = True, link_id  # as pymavlink's parser marks a verified message
        return None

    def _refuse(self, msg, reason: str) -> None:
        self.refused += 1
        self.refused_by_reason[reason] += 1
        now = self.signer.clock()
        if now >= self._next_notice_s:
            self._next_notice_s = now + NOTICE_INTERVAL_S
            self.notify(M.MAV_SEVERITY_WARNING, f"{reason} {msg.get_type()} from {msg.get_srcSystem()}/"
                                                f"{msg.get_srcComponent()} refused ({self.refused})")

    # ----- SETUP_SIGNING -----
    def _setup(self, msg, address) -> None:
        if msg.target_system != self.system_id or msg.target_component not in (0, M.MAV_COMP_ID_AUTOPILOT1):
            return
        if not _local(address):  # the key travels in clear
            self.notify(M.MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: not from this machine")
            return
        key = bytes(msg.secret_key)
        self.streams.clear()
        if not any(key):
            self.signer.key = None
            self.save()
            self.notify(M.MAV_SEVERITY_NOTICE, "signing off")
            return
        self.signer.key = key
        self.signer.timestamp = max(msg.initial_timestamp, signing_time(self.signer.clock()))
        self.save()
        self.notify(M.MAV_SEVERITY_NOTICE, f"signing on (key from {msg.get_srcSystem()}/{msg.get_srcComponent()})")

    # ----- the key file -----
    def use_key_file(self, path: Path) -> None:
        """Keep the key in `path` from now on and load it if it exists (timestamp: the stored one plus a
        minute, the longest it may lag, or the clock's if later). Raises SigningKeyError on a bad file."""
        self.key_file = Path(path)
        if not self.key_file.exists():
            return
        try:
            record = json.loads(self.key_file.read_text())
            key = bytes.fromhex(record["secret_key"])
            timestamp = int(record["timestamp"])
            streams = {(int(link), int(system), int(component)): int(stamp)
                       for link, system, component, stamp in record["streams"]}
            if len(key) != KEY_BYTES or not any(key):
                raise ValueError(f"a key is {KEY_BYTES} bytes, not all zero")
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise SigningKeyError(f"{self.key_file}: not a signing key file ({err}); remove it to start with "
                                  "signing off") from err
        self.signer.key = key
        self.signer.timestamp = max(timestamp + SAVE_EVERY, signing_time(self.signer.clock()))
        self.streams = streams
        self._saved_timestamp = timestamp

    def save(self) -> None:
        """Write the key file (mode 0600, atomically); with signing off, remove it."""
        if self.key_file is None:
            return
        if not self.on:
            self.key_file.unlink(missing_ok=True)
            return
        record = {"secret_key": self.signer.key.hex(), "timestamp": self.signer.timestamp,
                  "streams": [[*stream, stamp] for stream, stamp in sorted(self.streams.items())]}
        self.key_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.key_file.with_suffix(".key-tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(record) + "\n")
        tmp.replace(self.key_file)
        self._saved_timestamp = self.signer.timestamp
