"""MAVLink frames of many messages packed at once (positioning/mavlink_batch.py): the bytes pymavlink packs one
at a time (VISION_POSITION_ESTIMATE from the same pose in NED, NAMED_VALUE_INT and _FLOAT), signed and
unsigned, and seq carried on."""

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import enu_to_ned, euler_enu_to_ned, pose_covariance_enu_to_ned
from positioning.mavlink_batch import named_values, vision_position_estimates

KEY = bytes(range(32))


def _poses(n: int, rng) -> tuple:
    """n random poses in K_E with covariances of every sign and size, one of them exactly zero."""
    time_ns = rng.integers(0, 2**62, n)
    position = rng.uniform(-5, 5, (n, 3))
    attitude = rng.uniform(-np.pi, np.pi, (n, 3)) * [0.5, 0.5, 1.0]
    a = rng.standard_normal((n, 6, 6)) * 10.0 ** rng.uniform(-8, 0, (n, 1, 1))
    covariance = a @ a.transpose(0, 2, 1)
    covariance[0] = 0.0  # the payload's tail all zeros: pymavlink cuts it
    return time_ns, position, attitude, covariance


def _one_by_one(mav: M.MAVLink, time_ns, position, attitude, covariance) -> list[bytes]:
    """pymavlink's frames of the same poses, one encode and pack each (seq advanced as the service does)."""
    out = []
    for t, p, a, c in zip(time_ns, position, attitude, covariance):
        north, east, down = enu_to_ned(p)
        roll, pitch, yaw = euler_enu_to_ned(*a)
        upper = pose_covariance_enu_to_ned(c)[np.triu_indices(6)]
        out.append(mav.vision_position_estimate_encode(int(t) // 1000, north, east, down, roll, pitch, yaw,
                                                       upper.tolist()).pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_the_frames_are_pymavlinks():
    """300 poses (seq wrapping past 255): the same bytes as pymavlink's, and they parse back."""
    poses = _poses(300, np.random.default_rng(1))
    ours, theirs = (M.MAVLink(None, srcSystem=200, srcComponent=197) for _ in range(2))
    ours.seq = theirs.seq = 250
    got = vision_position_estimates(ours, *poses)
    assert got == _one_by_one(theirs, *poses) and ours.seq == theirs.seq == (250 + 300) % 256
    assert len(got[0]) < len(got[1])  # the zero covariance's tail cut
    parser = M.MAVLink(None)
    assert [m.usec for m in parser.parse_buffer(b"".join(got))] == (poses[0] // 1000).tolist()


def test_signed_frames_are_pymavlinks():
    """With signing on, timestamps consecutive from the MAVLink object's: pymavlink's signed bytes, and a
    receiver holding the key accepts every frame."""
    poses = _poses(20, np.random.default_rng(2))
    ours, theirs = (M.MAVLink(None, srcSystem=200, srcComponent=197) for _ in range(2))
    for mav in (ours, theirs):
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = KEY, True, 123_456_789
    assert vision_position_estimates(ours, *poses) == _one_by_one(theirs, *poses)
    assert ours.signing.timestamp == theirs.signing.timestamp == 123_456_789 + 20
    receiver = M.MAVLink(None)
    receiver.signing.secret_key = KEY
    frames = vision_position_estimates(ours, *poses)
    parsed = receiver.parse_buffer(b"".join(frames))
    assert len(parsed) == 20 and all(m.get_type() == "VISION_POSITION_ESTIMATE" for m in parsed)
    assert receiver.signing.goodsig_count == 20


def test_named_values_are_pymavlinks():
    """NAMED_VALUE_INT of int32 extremes and NAMED_VALUE_FLOAT with NaN and names of 1 to 10 bytes, signed
    too: pymavlink's bytes."""
    names = [b"S", b"SEEN_1", b"LAT_MS_100", b"HZ_7"]
    ints, floats = [-2**31, 2**31 - 1, 0, 65535], [50.0, float("nan"), 1e-7, 3.25]
    for sign in (False, True):
        ours, theirs = (M.MAVLink(None, srcSystem=200, srcComponent=197) for _ in range(2))
        for mav in (ours, theirs):
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = KEY, sign, 99
        got = named_values(ours, 123_456, names, ints, integer=True)
        got += named_values(ours, 2**32 - 1, names, floats, integer=False)
        want = []
        for encode, values, boot_ms in ((theirs.named_value_int_encode, ints, 123_456),
                                        (theirs.named_value_float_encode, floats, 2**32 - 1)):
            for name, value in zip(names, values):
                want.append(encode(boot_ms, name, value).pack(theirs))
                theirs.seq = (theirs.seq + 1) % 256
        assert got == want and ours.seq == theirs.seq == 8
