"""MAVLink 2 signing on the vehicle (flightstack/mavlink/signing.py) inside a whole `SitlVehicle`, in process:
SETUP_SIGNING, the accept rule for commands, parameters and missions, replays, wrong keys, the allow-list,
the vehicle's own signed frames checked by pymavlink's verifier, the key file across a restart, and turning
signing off. The signing clock is a fake one that the tests move; the flight stack runs on simulated time."""

import json
import math
import stat
import time

import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import GCS_ADDRESS, Rig, upload_mission

from flightstack.mavlink.signing import (
    NEW_STREAM_WINDOW,
    TICKS_PER_S,
    Signer,
    SigningKeyError,
    frame_signature,
    key_from_passphrase,
    signature_valid,
    signing_time,
)
from quadstack.lockstep import CONTROL_PERIOD_NS

KEY = key_from_passphrase("correct horse battery staple")
OTHER_KEY = key_from_passphrase("wrong passphrase")
LOCAL = GCS_ADDRESS  # loopback: where SETUP_SIGNING may come from
NAN = math.nan
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
MISSION = [(M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, -1.0),
           (M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 10000, 0, -1.0)]


class Clock:
    """Unix seconds that only move when a test moves them."""

    def __init__(self):
        self.t = float(round(time.time()))  # whole seconds: steps of 1/128 s add exactly

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def rig(tmp_path, clock):
    r = make_rig(tmp_path, clock)
    yield r
    r.close()


def make_rig(data_dir, clock) -> Rig:
    r = Rig(data_dir)
    r.vehicle.endpoint.signing.signer.clock = clock
    r.run(3.0)  # estimator settled: arming is possible
    return r


def send(rig: Rig, msg, signer: Signer | None = None, address=LOCAL) -> list:
    """`msg` from the rig's ground station, signed by `signer` (None: unsigned); the vehicle's replies."""
    data = msg.pack(rig.gcs) if signer is None else signer.pack(msg, rig.gcs)
    rig.vehicle.endpoint.receive(data, address)
    return rig.drain()


def setup_signing(rig: Rig, key: bytes, signer: Signer | None = None, address=LOCAL) -> list:
    msg = rig.gcs.setup_signing_encode(1, 1, list(key), signing_time(time.time()))
    return send(rig, msg, signer, address)


def arm(rig: Rig, signer: Signer | None = None) -> list:
    return send(rig, rig.gcs.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0), signer)


def param_set(rig: Rig, name: str, value: float, signer: Signer | None = None) -> list:
    return send(rig, rig.gcs.param_set_encode(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32), signer)


def raw_frames(rig: Rig, steps: int, clock: Clock | None = None) -> list[bytes]:
    """The vehicle's datagrams over `steps` control periods (the signing clock moving with them)."""
    frames = []
    for _ in range(steps):
        rig.vehicle.step()
        frames += [datagram for address, datagram in rig.vehicle.endpoint.outbox if address == GCS_ADDRESS]
        rig.vehicle.endpoint.outbox.clear()
        if clock is not None:
            clock.t += 0.01
    return frames


def kinds(messages) -> set[str]:
    return {m.get_type() for m in messages}


def texts(messages) -> list[str]:
    return [m.text for m in messages if m.get_type() == "STATUSTEXT"]


def signed_on(rig: Rig, clock) -> Signer:
    """Signing set up with KEY by an unsigned SETUP_SIGNING (signing was off); a signer of the ground station."""
    replies = setup_signing(rig, KEY)
    assert any(t.startswith("signing on") for t in texts(replies)), texts(replies)
    assert rig.vehicle.endpoint.signing.on
    return Signer(KEY, link_id=0, clock=clock)


def test_signing_is_off_by_default_and_everything_is_accepted(rig):
    """No key file: signing off; an unsigned ARM is ACCEPTED and arms, an unsigned PARAM_SET is echoed, the
    vehicle's frames carry no signature, and no key file is written at close."""
    signing = rig.vehicle.endpoint.signing
    assert not signing.on
    assert [m.result for m in arm(rig) if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    assert rig.commander.armed
    assert "PARAM_VALUE" in kinds(param_set(rig, "WPT_RADIUS", 0.3))
    frames = raw_frames(rig, 10)
    assert frames and all(frame_signature(f) is None for f in frames)
    rig.vehicle.close()
    assert signing.refused == 0 and not signing.key_file.exists()


def test_unsigned_arm_param_set_and_mission_count_are_refused_with_no_side_effect(rig, clock):
    """After SETUP_SIGNING: an unsigned ARM gets no COMMAND_ACK and does not arm; an unsigned PARAM_SET gets
    no PARAM_VALUE and leaves the value; an unsigned MISSION_COUNT gets no MISSION_REQUEST_INT. One
    STATUSTEXT says why (the three fall in one second of the signing clock); three are counted."""
    signed_on(rig, clock)
    radius = rig.stack.params["WPT_RADIUS"]
    replies = arm(rig)
    replies += param_set(rig, "WPT_RADIUS", radius + 0.1)
    replies += send(rig, rig.gcs.mission_count_encode(1, 1, 2, M.MAV_MISSION_TYPE_MISSION))
    assert not kinds(replies) & {"COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST_INT", "MISSION_ACK"}
    assert texts(replies) == ["unsigned COMMAND_LONG from 255/190 refused (1)"]
    rig.run(2.0)
    assert not rig.commander.armed
    assert rig.stack.params["WPT_RADIUS"] == radius
    assert rig.vehicle.endpoint.missions.items == []
    signing = rig.vehicle.endpoint.signing
    assert signing.refused == 3 and signing.refused_by_reason == {"unsigned": 3}


def test_signed_arm_param_set_and_mission_upload_are_accepted(rig, clock):
    """The same three, signed with the key: ARM ACCEPTED and armed, PARAM_SET echoed and stored, a two-item
    mission ACCEPTED; nothing refused."""
    signer = signed_on(rig, clock)
    assert [m.result for m in arm(rig, signer) if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    assert rig.commander.armed
    echo = [m for m in param_set(rig, "WPT_RADIUS", 0.35, signer) if m.get_type() == "PARAM_VALUE"]
    assert echo and echo[0].param_value == pytest.approx(0.35)
    assert rig.stack.params["WPT_RADIUS"] == pytest.approx(0.35)
    original = rig.send
    rig.send = lambda msg: send(rig, msg, signer)  # upload_mission's every message, signed
    try:
        assert upload_mission(rig, MISSION) == M.MAV_MISSION_ACCEPTED
    finally:
        rig.send = original
    assert len(rig.vehicle.endpoint.missions.items) == 2
    assert rig.vehicle.endpoint.signing.refused == 0


def test_replayed_stale_and_wrongly_keyed_messages_are_refused(rig, clock):
    """A signed ARM's frame sent again is refused as replayed; a frame with an older timestamp on the same
    stream too; a new stream more than a minute behind is stale; a frame signed with another key has the
    wrong signature. None of them arms the vehicle."""
    signer = signed_on(rig, clock)
    disarm = rig.gcs.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0)
    frame = signer.pack(disarm, rig.gcs)
    rig.vehicle.endpoint.receive(frame, LOCAL)
    assert "COMMAND_ACK" in kinds(rig.drain())
    old = Signer(KEY, link_id=0, clock=clock)  # same stream (link 0, 255/190), an earlier timestamp
    old.timestamp = frame_signature(frame)[1] - 10
    old.clock = lambda: 0.0
    stale = Signer(KEY, link_id=7, clock=lambda: clock.t - 2 * NEW_STREAM_WINDOW / TICKS_PER_S)
    wrong = Signer(OTHER_KEY, link_id=0, clock=clock)
    clock.t += 5.0
    rig.vehicle.endpoint.receive(frame, LOCAL)
    for s in (old, stale, wrong):
        assert not kinds(arm(rig, s)) & {"COMMAND_ACK"}
    assert not rig.commander.armed
    signing = rig.vehicle.endpoint.signing
    assert signing.refused_by_reason == {"replayed": 2, "stale": 1, "wrong signature": 1}


def test_heartbeat_is_accepted_unsigned_but_only_a_signed_one_holds_off_the_failsafe(rig, clock):
    """In the air with signing on: 15 s of signed GCS HEARTBEATs (one a second) keep the link-loss failsafe
    quiet; then the rig's unsigned ones pass the gate (nothing refused) but are not the ground station's
    word: FS_GCS_TIMEOUT (10 s) after the last signed one the vehicle says the ground station is lost."""
    signer = signed_on(rig, clock)
    takeoff = rig.gcs.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, NAN, NAN, NAN, NAN)
    assert [m.result for m in send(rig, takeoff, signer) if m.get_type() == "COMMAND_ACK"] == [
        M.MAV_RESULT_ACCEPTED]
    heartbeat = rig.gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    rig.heartbeats = False

    def signed_heartbeat(r: Rig) -> list:
        return send(r, heartbeat, signer) if r.vehicle.vehicle.time_ns % 1_000_000_000 < CONTROL_PERIOD_NS else []
    rig.hooks.append(signed_heartbeat)
    rig.run(15.0)
    assert not [t for _, _, t in rig.texts() if "ground station lost" in t], rig.texts()
    rig.hooks.clear()
    rig.heartbeats = True
    last_signed = rig.t
    lost_at = rig.run_until(lambda: any("ground station lost" in t for _, _, t in rig.texts()), 15, "failsafe")
    assert 9.9 < lost_at - last_signed < 11.5  # the last signed one went out in the last second of the 15
    assert rig.vehicle.endpoint.signing.refused == 0


def test_the_vehicles_own_frames_are_signed_and_pymavlinks_verifier_accepts_them(rig, clock):
    """With signing on, every frame of 2 s of telemetry parses through a pymavlink MAVLink object holding
    the key (its own check_signature, no unsigned message allowed) as signed, with increasing timestamps."""
    signed_on(rig, clock)
    verifier = M.MAVLink(None)
    verifier.robust_parsing = True
    verifier.signing.secret_key = KEY
    stamps, parsed = [], []
    for datagram in raw_frames(rig, 200, clock):  # a link packs a period's frames into one datagram
        for m in verifier.parse_buffer(datagram) or []:
            parsed.append(m)
            stamps.append(frame_signature(bytes(m.get_msgbuf()))[1])
    assert len(parsed) > 150
    assert all(m.get_type() != "BAD_DATA" and m.get_signed() for m in parsed)
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert verifier.signing.goodsig_count == len(parsed)


def test_the_key_is_persisted_and_reloaded_with_its_streams(tmp_path, clock):
    """SETUP_SIGNING writes DATA_DIR/params/vehicle-1.key (mode 0600). A vehicle restarted on the same data
    directory starts with signing on: an unsigned ARM is refused, a frame accepted before the restart is
    refused as replayed (the stream's timestamp survived), a fresh signed ARM is accepted."""
    rig = make_rig(tmp_path, clock)
    signer = signed_on(rig, clock)
    frame = signer.pack(rig.gcs.command_long_encode(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0), rig.gcs)
    rig.vehicle.endpoint.receive(frame, LOCAL)
    rig.drain()
    path = tmp_path / "params" / "vehicle-1.key"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    rig.vehicle.close()
    record = json.loads(path.read_text())
    assert record["secret_key"] == KEY.hex() and [0, 255, 190, frame_signature(frame)[1]] in record["streams"]

    restarted = make_rig(tmp_path, clock)
    try:
        signing = restarted.vehicle.endpoint.signing
        assert signing.on and signing.signer.timestamp >= record["timestamp"]
        assert not kinds(arm(restarted)) & {"COMMAND_ACK"}
        restarted.vehicle.endpoint.receive(frame, LOCAL)
        assert "COMMAND_ACK" not in kinds(restarted.drain())
        clock.t += 1.0
        assert [m.result for m in arm(restarted, signer) if m.get_type() == "COMMAND_ACK"] == [
            M.MAV_RESULT_ACCEPTED]
        assert signing.refused_by_reason == {"unsigned": 1, "replayed": 1}
    finally:
        restarted.close()


def test_a_bad_key_file_stops_the_vehicle_from_starting(tmp_path):
    (tmp_path / "params").mkdir()
    (tmp_path / "params" / "vehicle-1.key").write_text('{"secret_key": "00"}')
    with pytest.raises(SigningKeyError, match="remove it to start with signing off"):
        Rig(tmp_path)


def test_an_all_zero_key_turns_signing_off_only_when_signed(rig, clock):
    """With signing on an unsigned all-zero SETUP_SIGNING is refused like any unsigned message; a signed one
    turns signing off, removes the key file, and unsigned commands are accepted again."""
    signer = signed_on(rig, clock)
    setup_signing(rig, bytes(32))
    assert rig.vehicle.endpoint.signing.on
    assert texts(setup_signing(rig, bytes(32), signer)) == ["signing off"]
    signing = rig.vehicle.endpoint.signing
    assert not signing.on and not signing.key_file.exists()
    assert [m.result for m in arm(rig) if m.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]


def test_setup_signing_from_another_machine_or_for_another_vehicle_is_ignored(rig):
    """The key travels in clear: a SETUP_SIGNING from a non-loopback address is refused with a STATUSTEXT;
    one addressed to system 2 changes nothing. Signing stays off."""
    assert texts(setup_signing(rig, KEY, address=("192.0.2.7", 14550))) == [
        "SETUP_SIGNING refused: not from this machine"]
    send(rig, rig.gcs.setup_signing_encode(2, 1, list(KEY), signing_time(time.time())))
    assert not rig.vehicle.endpoint.signing.on


def test_a_flood_of_unsigned_commands_gives_one_notice_per_second(rig, clock):
    """200 unsigned ARMs over 1.56 s of the signing clock (one per 1/128 s): all refused and counted, two
    STATUSTEXTs, at the first and at the 129th (1 s later)."""
    signed_on(rig, clock)
    notices = []
    for _ in range(200):
        notices += texts(arm(rig))
        clock.t += 1 / 128
    assert rig.vehicle.endpoint.signing.refused == 200
    assert notices == ["unsigned COMMAND_LONG from 255/190 refused (1)",
                       "unsigned COMMAND_LONG from 255/190 refused (129)"]


def test_a_signed_setup_signing_changes_the_key(rig, clock):
    """With signing on, a SETUP_SIGNING signed with the current key installs a new one: the confirmation is
    signed with the new key, the old key's commands are refused, the new key's accepted."""
    signer = signed_on(rig, clock)
    replies = setup_signing(rig, OTHER_KEY, signer)
    assert [t for t in texts(replies) if t.startswith("signing on")]
    confirmation = [m for m in replies if m.get_type() == "STATUSTEXT"][-1].get_msgbuf()
    assert signature_valid(confirmation, OTHER_KEY) and not signature_valid(confirmation, KEY)
    clock.t += 1.0
    assert not kinds(arm(rig, signer)) & {"COMMAND_ACK"}
    assert [m.result for m in arm(rig, Signer(OTHER_KEY, clock=clock)) if m.get_type() == "COMMAND_ACK"] == [
        M.MAV_RESULT_ACCEPTED]
    assert rig.vehicle.endpoint.signing.refused_by_reason == {"wrong signature": 1}
