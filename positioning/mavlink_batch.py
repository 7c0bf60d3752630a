"""MAVLink 2 frames of many messages of one type packed at once (common dialect), byte for byte what
pymavlink's <message>_encode(...).pack(mav) gives one at a time: the payloads in one numpy array, their
trailing zeros cut and their X.25 CRCs (with the message's CRC_EXTRA) in one compiled loop; signed as pymavlink
signs (link id, 48-bit timestamp, SHA-256 of key and frame) when the MAVLink object signs, with consecutive
timestamps from its own. The positioning service's poses (VISION_POSITION_ESTIMATE) and its per-vehicle
health (NAMED_VALUE_INT, NAMED_VALUE_FLOAT) leave this way.

A pose in K_E (ENU position m, roll, pitch, yaw of (2.1) rad, their 6 x 6 covariance) leaves in NED: north,
east, down; the FRD body's roll, pitch, yaw (frames.ned.euler_enu_to_ned); the covariance mapped as
frames.ned.pose_covariance_enu_to_ned (a signed permutation), its upper triangle row-major.
"""

import hashlib
import math
import struct

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as M

#: The payloads' wire fields (the messages' native_format)
VISION_PAYLOAD = np.dtype([("usec", "<u8"), ("position", "<f4", 3), ("angles", "<f4", 3), ("covariance", "<f4", 21),
                           ("reset_counter", "u1")])
NAMED_INT_PAYLOAD = np.dtype([("time_boot_ms", "<u4"), ("value", "<i4"), ("name", "S10")])
NAMED_FLOAT_PAYLOAD = np.dtype([("time_boot_ms", "<u4"), ("value", "<f4"), ("name", "S10")])
HEADER_SIZE, CRC_SIZE, SIGNATURE_SIZE = 10, 2, 13
_ORDER, _SIGN = np.array([1, 0, 2, 3, 4, 5]), np.array([1.0, 1.0, -1.0, 1.0, -1.0, -1.0])  # ENU -> NED, FLU -> FRD
_UPPER = np.triu_indices(6)


@njit(cache=True)
def _frames(buf, crc_extra):
    """In place, per row of buf (n, HEADER_SIZE + payload + CRC_SIZE) whose header lacks its length: the
    payload's trailing zeros cut (one byte at least stays), its length and the CRC written; the frames'
    lengths (n,)."""
    n, width = buf.shape
    lengths = np.empty(n, np.int64)
    for i in range(n):
        end = width - CRC_SIZE
        while end > HEADER_SIZE + 1 and buf[i, end - 1] == 0:
            end -= 1
        buf[i, 1] = end - HEADER_SIZE
        crc = 0xFFFF
        for j in range(1, end + 1):
            b = crc_extra if j == end else buf[i, j]
            tmp = (b ^ (crc & 0xFF)) & 0xFF
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
        buf[i, end], buf[i, end + 1] = crc & 0xFF, crc >> 8
        lengths[i] = end + CRC_SIZE
    return lengths


def pack(mav: M.MAVLink, message, payload: np.ndarray) -> list[bytes]:
    """The frames of a message class's payloads (n,) (a structured array laid out as its wire fields) from mav's
    identity, seq advancing by one per frame (and the signing timestamp when it signs)."""
    n, size = len(payload), payload.dtype.itemsize
    signing = mav.signing.sign_outgoing
    buf = np.zeros((n, HEADER_SIZE + size + CRC_SIZE), np.uint8)
    buf[:, 0] = 253  # MAVLink 2's start marker
    buf[:, 2] = M.MAVLINK_IFLAG_SIGNED if signing else 0
    buf[:, 4] = (mav.seq + np.arange(n)) % 256
    buf[:, 5], buf[:, 6] = mav.srcSystem, mav.srcComponent
    buf[:, 7:10] = np.frombuffer(message.id.to_bytes(3, "little"), np.uint8)
    buf[:, HEADER_SIZE:HEADER_SIZE + size] = payload.view(np.uint8).reshape(n, size)
    lengths = _frames(buf, message.crc_extra)
    mav.seq = (mav.seq + n) % 256
    frames = [buf[i, :length].tobytes() for i, length in enumerate(lengths.tolist())]
    if signing:
        frames = [_signed(mav, frame) for frame in frames]
    return frames


def vision_position_estimates(mav: M.MAVLink, time_ns: np.ndarray, position: np.ndarray, attitude: np.ndarray,
                              covariance: np.ndarray) -> list[bytes]:
    """The VISION_POSITION_ESTIMATE frames of n poses: time_ns (n,) the readings' instants (usec = time_ns //
    1000), position (n, 3) m and attitude (n, 3) rad in K_E, covariance (n, 6, 6)."""
    payload = np.zeros(len(time_ns), VISION_PAYLOAD)
    payload["usec"] = np.asarray(time_ns, np.int64) // 1000
    payload["position"] = position[:, _ORDER[:3]] * _SIGN[:3]
    yaw_ned = math.pi / 2.0 - attitude[:, 2]
    payload["angles"] = np.column_stack([attitude[:, 0], -attitude[:, 1], (yaw_ned + math.pi) % (2.0 * math.pi)
                                         - math.pi])
    ned = covariance[:, _ORDER][:, :, _ORDER] * np.outer(_SIGN, _SIGN) + 0.0  # a zero is +0, as C cov C^T sums
    payload["covariance"] = ned[:, _UPPER[0], _UPPER[1]]
    return pack(mav, M.MAVLink_vision_position_estimate_message, payload)


def named_values(mav: M.MAVLink, time_boot_ms: int, names: list[bytes], values, integer: bool) -> list[bytes]:
    """NAMED_VALUE_INT (integer: values int32) or NAMED_VALUE_FLOAT frames of names (at most 10 bytes each)."""
    payload = np.zeros(len(names), NAMED_INT_PAYLOAD if integer else NAMED_FLOAT_PAYLOAD)
    payload["time_boot_ms"], payload["value"], payload["name"] = time_boot_ms, values, names
    message = M.MAVLink_named_value_int_message if integer else M.MAVLink_named_value_float_message
    return pack(mav, message, payload)


def _signed(mav: M.MAVLink, frame: bytes) -> bytes:
    """A frame with its signature (pymavlink's MAVLink_message.sign_packet); the signing timestamp advances."""
    s = mav.signing
    frame += struct.pack("<BQ", s.link_id, s.timestamp)[:7]
    s.timestamp += 1
    return frame + hashlib.sha256(s.secret_key + frame).digest()[:6]
