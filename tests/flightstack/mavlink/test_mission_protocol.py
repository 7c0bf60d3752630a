"""The vehicle side of the MAVLink mission protocol, against a ground station written here, over packed bytes."""

from collections import deque
from dataclasses import asdict, replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.mavlink.mission_protocol import ITEM_TIMEOUT_NS, MAX_RETRIES, MissionProtocol, StoredItem

VEHICLE = (1, 1)
GCS = (255, 190)
OTHER_GCS = (254, 190)
TICK_NS = 10_000_000
GCS_TIMEOUT_NS = 1_500_000_000  # the spec's default timeout
GCS_ITEM_TIMEOUT_NS = 250_000_000  # the spec's timeout while items flow
GCS_RETRIES = 5
MISSION, FENCE, RALLY = mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
ENCODER = mavlink.MAVLink(None)  # builds messages; Rig.deliver packs them with the sender's ids


def mission(n: int, altitude: float = 3.0) -> list[StoredItem]:
    """Take-off, n - 2 waypoints, landing; local NED, x and y in 1e-4 m, floats exact in float32."""
    commands = [mavlink.MAV_CMD_NAV_TAKEOFF] + [mavlink.MAV_CMD_NAV_WAYPOINT] * (n - 2) + [mavlink.MAV_CMD_NAV_LAND]
    return [
        StoredItem(seq=k, frame=mavlink.MAV_FRAME_LOCAL_NED, command=command, current=int(k == 0), autocontinue=1,
                   param1=0.5 * k, param2=0.25, param3=0.0, param4=1.5 * k, x=20_000 * k, y=-10_000 * k, z=-altitude)
        for k, command in enumerate(commands)
    ]


def item_msg(item: StoredItem, mission_type: int = MISSION):
    return ENCODER.mission_item_int_encode(*VEHICLE, **asdict(item), mission_type=mission_type)


def describe(msg) -> tuple:
    """A message as (type, key field): the ACK's result, the count, or the seq."""
    key = {"MISSION_ACK": "type", "MISSION_COUNT": "count"}.get(msg.get_type(), "seq")
    return msg.get_type(), getattr(msg, key)


class Link:
    """One direction of an in-memory datagram channel of packed MAVLink; drops each packet with probability loss."""

    def __init__(self, rng: np.random.Generator, loss: float):
        self.rng, self.loss, self.packets = rng, loss, deque()

    def put(self, packet: bytes) -> None:
        if self.loss == 0.0 or self.rng.random() >= self.loss:
            self.packets.append(packet)

    def take(self, parser: mavlink.MAVLink) -> list:
        messages = []
        while self.packets:
            messages += parser.parse_buffer(self.packets.popleft()) or []
        return messages


class Gcs:
    """A ground station's side: starts transfers, answers or requests items, re-sends after its own timeout
    (1.5 s, 250 ms while items flow) and gives up after 5 retries. result: the ACK's type, "timeout", or for a
    download the items received."""

    def __init__(self, link: Link):
        self.link, self.mav = link, mavlink.MAVLink(None, *GCS)
        self.mode = self.result = None
        self.heard: list[str] = []

    def upload(self, items, now_ns):
        self.items, self.mode, self.result = items, "upload", None
        self._send(self.mav.mission_count_encode(*VEHICLE, len(items), MISSION), now_ns, GCS_TIMEOUT_NS)

    def download(self, now_ns):
        self.received, self.count, self.mode, self.result = [], None, "download", None
        self._send(self.mav.mission_request_list_encode(*VEHICLE, MISSION), now_ns, GCS_TIMEOUT_NS)

    def handle(self, msg, now_ns):
        kind = msg.get_type()
        self.heard.append(kind)
        if self.mode == "upload" and kind == "MISSION_REQUEST_INT" and msg.seq < len(self.items):
            self._send(item_msg(self.items[msg.seq]), now_ns, GCS_ITEM_TIMEOUT_NS)
        elif self.mode == "download" and kind == "MISSION_COUNT" and self.count is None:
            self.count = msg.count
            self._request_next(now_ns)
        elif self.mode == "download" and kind == "MISSION_ITEM_INT" and msg.seq == len(self.received):
            self.received.append(StoredItem.from_message(msg))
            self._request_next(now_ns)
        elif self.mode is not None and kind == "MISSION_ACK":
            self._finish(msg.type)

    def tick(self, now_ns):
        if self.mode is None or now_ns < self.deadline_ns:
            return
        if self.retries == GCS_RETRIES:
            self._finish("timeout")
        else:
            self.retries += 1
            self._transmit(now_ns)

    def _request_next(self, now_ns):
        if len(self.received) < self.count:
            self._send(self.mav.mission_request_int_encode(*VEHICLE, len(self.received), MISSION), now_ns,
                       GCS_ITEM_TIMEOUT_NS)
        else:
            self.link.put(self.mav.mission_ack_encode(*VEHICLE, ACCEPTED, MISSION).pack(self.mav))
            self._finish(self.received)

    def _send(self, msg, now_ns, timeout_ns):
        self.last, self.timeout_ns, self.retries = msg, timeout_ns, 0
        self._transmit(now_ns)

    def _transmit(self, now_ns):
        self.deadline_ns = now_ns + self.timeout_ns
        self.link.put(self.last.pack(self.mav))

    def _finish(self, result):
        self.mode, self.result = None, result


class Rig:
    """A vehicle's MissionProtocol and a ground station joined by two lossy links, in 10 ms ticks of sim time."""

    def __init__(self, loss: float = 0.0, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.now_ns = 0
        self.to_vehicle, self.to_gcs = Link(rng, loss), Link(rng, loss)
        self.vehicle_mav = mavlink.MAVLink(None, *VEHICLE)
        self.senders = {}
        self.sent: list[tuple[int, str, int, int]] = []  # (time, type, target system, target component)
        self.changes, self.set_currents = [], []
        self.protocol = MissionProtocol(self.vehicle_mav, self._vehicle_sends, self.changes.append,
                                        self.set_currents.append)
        self.gcs = Gcs(self.to_vehicle)
        self.listener = mavlink.MAVLink(None, *GCS)

    def _vehicle_sends(self, msg, target_system, target_component):
        self.sent.append((self.now_ns, msg.get_type(), target_system, target_component))
        self.to_gcs.put(msg.pack(self.vehicle_mav))

    def set_loss(self, loss: float):
        self.to_vehicle.loss = self.to_gcs.loss = loss

    def step(self):
        for msg in self.to_vehicle.take(self.vehicle_mav):
            self.protocol.handle(msg, self.now_ns)
        self.protocol.tick(self.now_ns)
        for msg in self.to_gcs.take(self.gcs.mav):
            self.gcs.handle(msg, self.now_ns)
        self.gcs.tick(self.now_ns)
        self.now_ns += TICK_NS

    def run(self, seconds: float, until=lambda: False):
        for _ in range(round(seconds * 1e9 / TICK_NS)):
            if until():
                return
            self.step()

    def upload(self, items):
        self.gcs.upload(items, self.now_ns)
        self.run(30.0, until=lambda: self.gcs.mode is None)
        assert self.gcs.mode is None
        return self.gcs.result

    def download(self):
        self.gcs.download(self.now_ns)
        self.run(30.0, until=lambda: self.gcs.mode is None)
        assert self.gcs.mode is None
        return self.gcs.result

    # by hand, without the Gcs client
    def deliver(self, msg, sender=GCS) -> bool:
        """One message from sender to the vehicle as bytes; True if the vehicle consumed it."""
        mav = self.senders.setdefault(sender, mavlink.MAVLink(None, *sender))
        self.to_vehicle.put(msg.pack(mav))
        (received,) = self.to_vehicle.take(self.vehicle_mav)
        return self.protocol.handle(received, self.now_ns)

    def replies(self) -> list:
        return self.to_gcs.take(self.listener)

    def wait(self, seconds: float):
        for _ in range(round(seconds * 1e9 / TICK_NS)):
            self.now_ns += TICK_NS
            self.protocol.tick(self.now_ns)


def test_a_five_item_mission_round_trips_through_real_mavlink_bytes():
    """Upload: five REQUEST_INT / ITEM_INT rounds, then ACK ACCEPTED and one on_mission_changed; download:
    COUNT, five items identical to those sent; after the GCS's final ACK the vehicle sends nothing more."""
    rig, items = Rig(), mission(5)
    assert rig.upload(items) == ACCEPTED
    assert rig.gcs.heard == ["MISSION_REQUEST_INT"] * 5 + ["MISSION_ACK"]
    assert rig.protocol.items == items and rig.changes == [items]
    rig.gcs.heard.clear()
    assert rig.download() == items
    assert rig.gcs.heard == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * 5
    rig.run(5.0)
    assert rig.gcs.heard == ["MISSION_COUNT"] + ["MISSION_ITEM_INT"] * 5


def test_under_20_percent_loss_uploads_are_all_or_nothing_and_downloads_exact():
    """50 seeds, 20 % of packets lost each way: the vehicle ends with the old or the new mission, never a mix,
    and reports a change only for the new one; ACCEPTED means the new one is stored; at least 95 % of uploads
    and downloads complete; a completed download holds exactly the stored items."""
    old, new = mission(3, altitude=2.0), mission(5)
    accepted = downloaded = 0
    for seed in range(50):
        rig = Rig(loss=0.2, seed=seed)
        rig.set_loss(0.0)
        assert rig.upload(old) == ACCEPTED
        rig.set_loss(0.2)
        result = rig.upload(new)
        assert rig.protocol.items in (old, new)
        assert rig.changes == [old] + ([new] if rig.protocol.items == new else [])
        if result == ACCEPTED:
            assert rig.protocol.items == new
            accepted += 1
        got = rig.download()
        if isinstance(got, list):
            assert got == rig.protocol.items
            downloaded += 1
    assert accepted >= 48 and downloaded >= 48


def test_a_rejected_item_leaves_the_old_mission_and_the_ack_carries_the_first_error():
    """accepts() refusing items 1 and 3: ACK with item 1's error; the stored mission and callbacks stay as they were."""
    rig, old = Rig(), mission(3)
    rig.upload(old)
    refusals = {1: mavlink.MAV_MISSION_UNSUPPORTED, 3: mavlink.MAV_MISSION_INVALID_PARAM1}
    rig.protocol.accepts = lambda item: refusals.get(item.seq, ACCEPTED)
    assert rig.upload(mission(5)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert rig.protocol.items == old and rig.changes == [old]


def test_clear_all_and_an_empty_upload_both_clear_and_are_acknowledged():
    """MISSION_CLEAR_ALL and MISSION_COUNT(0): ACK ACCEPTED, no items, on_mission_changed([]); MISSION_CURRENT then
    says NO_MISSION with total UINT16_MAX."""
    for clearing in (ENCODER.mission_clear_all_encode(*VEHICLE, MISSION), ENCODER.mission_count_encode(*VEHICLE, 0)):
        rig = Rig()
        rig.upload(mission(4))
        assert rig.deliver(clearing)
        assert [describe(m) for m in rig.replies()] == [("MISSION_ACK", ACCEPTED)]
        assert rig.protocol.items == [] and rig.changes[-1] == []
        current = rig.protocol.mission_current_msg()
        assert (current.total, current.mission_state) == (65535, mavlink.MISSION_STATE_NO_MISSION)


def test_set_current_valid_and_invalid():
    """MISSION_SET_CURRENT(2) sets and reports item 2 with a broadcast MISSION_CURRENT; seq 7 of 5 changes nothing
    and MISSION_CURRENT still says 2; the command layer's entry point refuses it too."""
    rig = Rig()
    rig.upload(mission(5))
    rig.deliver(ENCODER.mission_set_current_encode(*VEHICLE, 2))
    assert [describe(m) for m in rig.replies()] == [("MISSION_CURRENT", 2)]
    assert rig.sent[-1][1:] == ("MISSION_CURRENT", 0, 0)
    assert rig.protocol.current == 2 and rig.set_currents == [2]
    rig.deliver(ENCODER.mission_set_current_encode(*VEHICLE, 7))
    assert [describe(m) for m in rig.replies()] == [("MISSION_CURRENT", 2)]
    assert rig.protocol.current == 2 and rig.set_currents == [2]
    assert not rig.protocol.command_set_current(5) and rig.protocol.command_set_current(4)
    assert rig.protocol.current == 4 and rig.set_currents == [2, 4]


def test_vehicle_side_progress_is_broadcast_and_not_echoed_to_the_owner():
    """set_current broadcasts MISSION_CURRENT once per change, never calls on_set_current, refuses a seq outside
    the mission; item_reached broadcasts MISSION_ITEM_REACHED."""
    rig = Rig()
    rig.upload(mission(5))
    rig.protocol.set_current(3)
    rig.protocol.set_current(3)
    rig.protocol.item_reached(3)
    assert [describe(m) for m in rig.replies()] == [("MISSION_CURRENT", 3), ("MISSION_ITEM_REACHED", 3)]
    assert rig.set_currents == []
    with pytest.raises(ValueError):
        rig.protocol.set_current(5)


@pytest.mark.parametrize("mission_type", [FENCE, RALLY])
def test_fence_and_rally_are_refused_with_their_type_and_the_mission_is_untouched(mission_type):
    """COUNT, REQUEST_LIST, CLEAR_ALL and an item of a fence or rally: MISSION_ACK UNSUPPORTED carrying that
    mission_type; the mission upload under way goes on to ACCEPTED."""
    rig = Rig()
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 2, MISSION))
    for msg in (ENCODER.mission_count_encode(*VEHICLE, 4, mission_type),
                ENCODER.mission_request_list_encode(*VEHICLE, mission_type),
                ENCODER.mission_clear_all_encode(*VEHICLE, mission_type),
                item_msg(mission(2)[0], mission_type)):
        assert rig.deliver(msg)
    acks = [m for m in rig.replies() if m.get_type() == "MISSION_ACK"]
    assert [(a.type, a.mission_type) for a in acks] == [(mavlink.MAV_MISSION_UNSUPPORTED, mission_type)] * 4
    for item in mission(2):
        rig.deliver(item_msg(item))
    assert [describe(m) for m in rig.replies()] == [("MISSION_REQUEST_INT", 1), ("MISSION_ACK", ACCEPTED)]
    assert rig.changes == [mission(2)]


def test_a_retransmitted_last_item_gets_the_final_ack_again():
    """The GCS missed our ACK and re-sends the last item: the same ACK again, the mission reported changed once."""
    rig, items = Rig(), mission(2)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 2))
    for item in items:
        rig.deliver(item_msg(item))
    rig.deliver(item_msg(items[-1]))
    assert [describe(m) for m in rig.replies()] == [
        ("MISSION_REQUEST_INT", 0), ("MISSION_REQUEST_INT", 1), ("MISSION_ACK", ACCEPTED), ("MISSION_ACK", ACCEPTED)]
    assert rig.changes == [items]


def test_a_new_count_mid_upload_restarts_it_cleanly():
    """COUNT(5), items 0 and 1, then COUNT(3) of another mission: requests restart at 0 and the 3 items are stored."""
    rig, first, second = Rig(), mission(5), mission(3, altitude=1.0)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 5))
    rig.deliver(item_msg(first[0]))
    rig.deliver(item_msg(first[1]))
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 3))
    for item in second:
        rig.deliver(item_msg(item))
    seqs = [describe(m) for m in rig.replies()]
    assert seqs == [("MISSION_REQUEST_INT", s) for s in (0, 1, 2, 0, 1, 2)] + [("MISSION_ACK", ACCEPTED)]
    assert rig.protocol.items == second and rig.changes == [second]


def test_items_out_of_sequence_are_dropped_duplicates_silently_later_ones_with_a_re_request():
    """After item 0: item 0 again draws nothing, item 2 draws the request for 1 again."""
    rig, items = Rig(), mission(3)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 3))
    rig.deliver(item_msg(items[0]))
    rig.replies()
    rig.deliver(item_msg(items[0]))
    assert rig.replies() == []
    rig.deliver(item_msg(items[2]))
    assert [describe(m) for m in rig.replies()] == [("MISSION_REQUEST_INT", 1)]


def test_a_second_gcs_is_denied_during_an_upload_which_then_completes():
    """Another GCS's COUNT during an upload: MISSION_ACK DENIED addressed to it; the first GCS's upload completes."""
    rig, items = Rig(), mission(3)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 3))
    rig.deliver(item_msg(items[0]))
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 2), sender=OTHER_GCS)
    replies = rig.replies()
    assert (describe(replies[-1]), replies[-1].target_system) == (("MISSION_ACK", mavlink.MAV_MISSION_DENIED), 254)
    for item in items[1:]:
        rig.deliver(item_msg(item))
    assert describe(rig.replies()[-1]) == ("MISSION_ACK", ACCEPTED) and rig.protocol.items == items


def test_an_unanswered_upload_retries_on_sim_time_then_cancels_and_keeps_the_old_mission():
    """No item ever comes: REQUEST_INT(0) every 250 ms of sim time, 5 retries, then ACK OPERATION_CANCELLED at
    1.5 s; ticks at one instant re-send nothing, however many."""
    rig, old = Rig(), mission(3)
    rig.upload(old)
    start = len(rig.sent)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 5))
    for _ in range(1000):
        rig.protocol.tick(rig.now_ns)
    t0 = rig.now_ns
    rig.wait(3.0)
    assert [(t - t0, kind) for t, kind, _, _ in rig.sent[start:]] == [
        (k * ITEM_TIMEOUT_NS, "MISSION_REQUEST_INT") for k in range(MAX_RETRIES + 1)
    ] + [((MAX_RETRIES + 1) * ITEM_TIMEOUT_NS, "MISSION_ACK")]
    assert describe(rig.replies()[-1]) == ("MISSION_ACK", mavlink.MAV_MISSION_OPERATION_CANCELLED)
    assert rig.protocol.items == old and rig.changes == [old]


def test_download_resends_count_answers_legacy_requests_and_refuses_seq_beyond_count():
    """REQUEST_LIST: COUNT, again after 250 ms without a request; MISSION_REQUEST(1) gets MISSION_ITEM_INT(1);
    a request for seq 3 of 3 gets ACK INVALID_SEQUENCE."""
    rig, items = Rig(), mission(3)
    rig.upload(items)
    rig.deliver(ENCODER.mission_request_list_encode(*VEHICLE, MISSION))
    rig.wait(0.3)
    rig.deliver(ENCODER.mission_request_encode(*VEHICLE, 1, MISSION))
    rig.deliver(ENCODER.mission_request_int_encode(*VEHICLE, 3, MISSION))
    replies = rig.replies()
    assert [describe(m) for m in replies] == [
        ("MISSION_COUNT", 3), ("MISSION_COUNT", 3), ("MISSION_ITEM_INT", 1),
        ("MISSION_ACK", mavlink.MAV_MISSION_INVALID_SEQUENCE)]
    assert StoredItem.from_message(replies[2]) == items[1] and replies[2].mission_type == MISSION


def test_a_legacy_float_item_is_refused_and_ends_the_upload():
    """MISSION_ITEM (float x, y) during an upload: ACK UNSUPPORTED; a following ITEM_INT finds no upload (ERROR)."""
    rig, item = Rig(), mission(2)[0]
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 2))
    rig.deliver(ENCODER.mission_item_encode(*VEHICLE, **asdict(item), mission_type=MISSION))
    rig.deliver(item_msg(item))
    assert [describe(m) for m in rig.replies()] == [
        ("MISSION_REQUEST_INT", 0), ("MISSION_ACK", mavlink.MAV_MISSION_UNSUPPORTED),
        ("MISSION_ACK", mavlink.MAV_MISSION_ERROR)]
    assert rig.changes == []


def test_only_mission_messages_addressed_to_us_or_broadcast_are_consumed():
    """Another system's COUNT and a HEARTBEAT are not consumed and draw nothing; a broadcast REQUEST_LIST is."""
    rig = Rig()
    assert not rig.deliver(ENCODER.mission_count_encode(2, 1, 3))
    assert not rig.deliver(ENCODER.mission_count_encode(1, 2, 3))
    assert not rig.deliver(ENCODER.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    assert rig.replies() == []
    assert rig.deliver(ENCODER.mission_request_list_encode(0, 0, MISSION))
    assert [describe(m) for m in rig.replies()] == [("MISSION_COUNT", 0)]


def test_now_ns_fn_supplies_sim_time_to_calls_without_now_ns():
    """With now_ns_fn, handle(msg) and tick() read it: the request is re-sent once the sim clock passes 250 ms."""
    clock = [0]
    sent = []
    mav = mavlink.MAVLink(None, *VEHICLE)
    protocol = MissionProtocol(mav, lambda msg, *target: sent.append(describe(msg)), [].append, [].append,
                               now_ns_fn=lambda: clock[0])
    protocol.handle(ENCODER.mission_count_encode(*VEHICLE, 1))
    clock[0] = ITEM_TIMEOUT_NS - 1
    protocol.tick()
    clock[0] = ITEM_TIMEOUT_NS
    protocol.tick()
    assert sent == [("MISSION_REQUEST_INT", 0)] * 2


def test_retries_count_per_item_so_a_slow_gcs_still_completes():
    """A GCS answering each request only after its fourth re-send (1 s late) still gets ACK ACCEPTED."""
    rig, items = Rig(), mission(5)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 5))
    for item in items:
        rig.wait(4 * ITEM_TIMEOUT_NS / 1e9)
        rig.deliver(item_msg(item))
    assert describe(rig.replies()[-1]) == ("MISSION_ACK", ACCEPTED) and rig.protocol.items == items


def test_a_gcs_cancelling_its_upload_stops_it_and_keeps_the_old_mission():
    """MISSION_ACK OPERATION_CANCELLED from the uploading GCS: no request is re-sent, the old mission stays."""
    rig, old = Rig(), mission(3)
    rig.upload(old)
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 5))
    rig.deliver(item_msg(mission(5)[0]))
    rig.deliver(ENCODER.mission_ack_encode(*VEHICLE, mavlink.MAV_MISSION_OPERATION_CANCELLED, MISSION))
    rig.replies()
    rig.wait(3.0)
    assert rig.replies() == [] and rig.protocol.items == old and rig.changes == [old]


def test_a_download_blocks_others_until_its_last_item_went_out_and_ends_on_silence():
    """Mid-download another GCS is DENIED and a silent GCS gets OPERATION_CANCELLED after 3 s; once the last item
    went out (the final ACK lost) another GCS's upload is admitted at once, and silence ends the download quietly."""
    rig, items = Rig(), mission(2)
    rig.upload(items)
    rig.deliver(ENCODER.mission_request_list_encode(*VEHICLE, MISSION))
    rig.deliver(ENCODER.mission_request_int_encode(*VEHICLE, 0, MISSION))
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 1), sender=OTHER_GCS)
    rig.wait(3.0)
    assert [describe(m) for m in rig.replies()] == [
        ("MISSION_COUNT", 2), ("MISSION_ITEM_INT", 0), ("MISSION_ACK", mavlink.MAV_MISSION_DENIED),
        ("MISSION_ACK", mavlink.MAV_MISSION_OPERATION_CANCELLED)]
    whole_download = [("MISSION_COUNT", 2), ("MISSION_ITEM_INT", 0), ("MISSION_ITEM_INT", 1)]
    for seconds_of_silence in (4.0, 0.0):
        rig.deliver(ENCODER.mission_request_list_encode(*VEHICLE, MISSION))
        for seq in (0, 1):
            rig.deliver(ENCODER.mission_request_int_encode(*VEHICLE, seq, MISSION))
        rig.wait(seconds_of_silence)
        assert [describe(m) for m in rig.replies()] == whole_download
    rig.deliver(ENCODER.mission_count_encode(*VEHICLE, 1), sender=OTHER_GCS)
    assert [describe(m) for m in rig.replies()] == [("MISSION_REQUEST_INT", 0)]


def test_the_item_flagged_current_becomes_current_and_downloads_carry_the_live_flag():
    """An upload flagging item 2 current: current is 2, MISSION_CURRENT says (2, 4, NOT_STARTED); after set_current(3)
    a download flags only item 3."""
    rig = Rig()
    items = [replace(item, current=int(item.seq == 2)) for item in mission(4)]
    rig.upload(items)
    msg = rig.protocol.mission_current_msg()
    assert (rig.protocol.current, msg.seq, msg.total, msg.mission_state) == (2, 2, 4, mavlink.MISSION_STATE_NOT_STARTED)
    rig.protocol.set_current(3)
    assert [item.current for item in rig.download()] == [0, 0, 0, 1]
