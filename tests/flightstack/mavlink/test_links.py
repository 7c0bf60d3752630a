"""Several MAVLink clients on one vehicle (flightstack/mavlink/links.py through the endpoint), sans-IO: each
link keeps its own rates, an answer reaches only the asker, what is meant for all reaches all, bulk replies
are spread over the control periods within the link's budget, HEARTBEAT and COMMAND_ACK survive a flood,
and every queue is bounded. Time is simulated: 100 steps are 1 s."""

import math
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import Rig

from flightstack.mavlink import links as links_module
from flightstack.mavlink.links import (
    BULK_MAX,
    BURST_S,
    DATAGRAM_BYTES,
    MAX_LINKS,
    PRIORITY_MAX,
    REPLY_MAX,
    WAIT,
    Link,
    Links,
)
from flightstack.mavlink.log_protocol import PACED_BPS, WINDOW_BYTES
from flightstack.mavlink.udp import RECEIVE_BYTES_PER_POLL, UdpLink
from flightstack.params import PARAMETERS
from frames.constants import NS

PERIOD_NS = 10_000_000


class Client:
    """Another ground station on its own address and system id, next to the rig's own (255/190 on GCS_ADDRESS)."""

    def __init__(self, rig: Rig, port: int, system: int, component: int = 190):
        self.rig, self.address = rig, ("127.0.0.1", port)
        self.mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = M.MAVLink(None)
        self.log: list = []  # (time s, message)

    def send(self, msg) -> None:
        self.rig.vehicle.endpoint.receive(msg.pack(self.mav), self.address)
        self.rig.drain()
        self.collect()

    def collect(self) -> None:
        for packet in self.rig.other_links.pop(self.address, []):
            self.log += [(self.rig.t, m) for m in self.parser.parse_buffer(packet) or []]

    def of(self, kind: str, since: float = 0.0) -> list:
        return [m for t, m in self.log if m.get_type() == kind and t >= since]


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def run(rig: Rig, clients, seconds: float) -> None:
    for _ in range(round(seconds * 100)):
        rig.step()
        for c in clients:
            c.collect()


def hello(client: Client) -> None:
    client.send(client.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))


def test_each_link_keeps_its_own_rates(rig):
    """MAVSDK's way (SET_MESSAGE_INTERVAL ATTITUDE 50 Hz) on one link, MAVProxy's (REQUEST_DATA_STREAM all at
    4 Hz, again and again) on the other: over 5 s the first gets 250 ATTITUDE, the second 20, and each keeps
    the defaults it did not change (ATTITUDE_QUATERNION 20 Hz on the first; GLOBAL_POSITION_INT 4 Hz on the
    second, 10 Hz on the first)."""
    sdk = Client(rig, 10, 245)
    hello(sdk)
    sdk.send(sdk.mav.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                         20_000, 0, 0, 0, 0, 0))
    assert [a.result for a in sdk.of("COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
    rig.send(rig.gcs.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
    run(rig, [sdk], 1.0)
    start = rig.t
    rig.hooks.append(lambda r: r.send(r.gcs.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1))
                     if round(r.t * 100) % 150 == 0 else None)
    run(rig, [sdk], 5.0)
    mine = [m for t, m in rig.log if t > start]
    count = lambda messages, kind: sum(1 for m in messages if m.get_type() == kind)  # noqa: E731
    assert abs(len(sdk.of("ATTITUDE", start)) - 250) <= 1
    assert abs(count(mine, "ATTITUDE") - 20) <= 1
    assert abs(len(sdk.of("ATTITUDE_QUATERNION", start)) - 100) <= 1
    assert abs(count(mine, "GLOBAL_POSITION_INT") - 20) <= 1
    assert abs(len(sdk.of("GLOBAL_POSITION_INT", start)) - 50) <= 1


def test_an_answer_reaches_only_the_asker(rig):
    """COMMAND_ACK, the parameter list, a PARAM_REQUEST_READ, MISSION_COUNT, MISSION_ACK, LOG_ENTRY, the FTP
    NAK and a PING reply go to the link that asked; the rig's link hears none of them."""
    sdk = Client(rig, 10, 245)
    hello(sdk)
    rig.step()
    since = rig.t
    sdk.send(sdk.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                         0, 0, 0, 0, 0, 0))
    sdk.send(sdk.mav.param_request_list_encode(1, 1))
    sdk.send(sdk.mav.param_request_read_encode(1, 1, b"BS_POS_A1", -1))
    sdk.send(sdk.mav.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_MISSION))
    sdk.send(sdk.mav.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_MISSION))
    sdk.send(sdk.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    sdk.send(sdk.mav.file_transfer_protocol_encode(0, 1, 1, bytes([1, 0, 0, 3]) + bytes(247)))
    sdk.send(sdk.mav.ping_encode(123, 7, 0, 0))
    run(rig, [sdk], 1.0)
    answers = ("COMMAND_ACK", "AUTOPILOT_VERSION", "MISSION_COUNT", "MISSION_ACK", "LOG_ENTRY",
               "FILE_TRANSFER_PROTOCOL", "PING")
    for kind in answers:
        assert len(sdk.of(kind, since)) == 1, kind
    assert len(sdk.of("PARAM_VALUE", since)) == len(PARAMETERS) + 1
    heard = {m.get_type() for t, m in rig.log if t >= since}
    assert heard.isdisjoint(answers + ("PARAM_VALUE",)), heard


def test_what_is_meant_for_all_reaches_both(rig):
    """An accepted PARAM_SET from one client is echoed to both (a change), as is the STATUSTEXT of a denied
    command; both get the HEARTBEAT every second."""
    sdk = Client(rig, 10, 245)
    hello(sdk)
    since = rig.t
    sdk.send(sdk.mav.param_set_encode(1, 1, b"BS_POS_A1", 0.8, M.MAV_PARAM_TYPE_REAL32))
    sdk.send(sdk.mav.command_long_encode(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))  # on the ground
    run(rig, [sdk], 3.0)
    for messages in (sdk.of("PARAM_VALUE", since), [m for _, m in rig.of("PARAM_VALUE", since)]):
        assert [(m.param_id, round(m.param_value, 6)) for m in messages] == [("BS_POS_A1", 0.8)]
    assert [t for _, _, t in rig.texts(since) if "landing denied" in t]
    assert any("landing denied" in m.text for m in sdk.of("STATUSTEXT", since))
    assert not [m for t, m in rig.log if t >= since and m.get_type() == "COMMAND_ACK"]
    assert len(sdk.of("HEARTBEAT", since)) == 3 and len(rig.of("HEARTBEAT", since)) == 3


def _log_download(tmp_path, size: int, window: int | None):
    """A `size`-byte log downloaded by a client on its own link of a rig, asking for the whole log (window None)
    or for `window` bytes at a time, the next when one is complete (as MAVSDK and QGroundControl do). Per
    control period: the LOG_DATA received; the periods a request went out at the start of; and the bytes the
    link sent a second."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    content = np.random.default_rng(2).integers(0, 256, size, dtype=np.uint8).tobytes()
    (log_dir / "a.mcap").write_bytes(content)
    rig = Rig(tmp_path)
    try:
        rig.vehicle.endpoint.log_dir = log_dir
        sdk = Client(rig, 10, 245)
        hello(sdk)
        sdk.send(sdk.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
        link = rig.vehicle.endpoint.links.by_address[sdk.address]
        sent_before = link.sent_bytes
        per_period, starts, received, asked = [], [], b"", 0  # asked: bytes requested so far
        while len(received) < len(content) and len(per_period) < 3000:
            if len(received) == asked:
                count = 0xFFFFFFFF if window is None else window
                heard = len(sdk.of("LOG_DATA"))
                sdk.send(sdk.mav.log_request_data_encode(1, 1, 1, asked, count))
                assert len(sdk.of("LOG_DATA")) == heard  # nothing in a burst: the data goes out period by period
                asked = min(asked + count, len(content))
                starts.append(len(per_period))
            n = len(sdk.log)
            run(rig, [sdk], 0.01)
            batch = [m for _, m in sdk.log[n:] if m.get_type() == "LOG_DATA"]
            per_period.append(len(batch))
            received += b"".join(bytes(m.data[:m.count]) for m in batch)
        assert received == content
        return per_period, starts, (link.sent_bytes - sent_before) / (len(per_period) * 0.01)
    finally:
        rig.close()


def test_a_log_asked_window_by_window_goes_evenly_at_the_budget(tmp_path):
    """A 300 kB log asked for WINDOW_BYTES at a time on one link: about the same number of LOG_DATA every
    control period (within 10 % of their mean: the telemetry due takes its share first), a window's first period
    at most the bucket's BURST_S of budget (what the period that finished the last window left), never more
    bytes a second than the budget, and the whole file at 80 % or more of the budget's rate of log bytes."""
    per_period, starts, sent_bps = _log_download(tmp_path, 300_000, WINDOW_BYTES)
    assert len(starts) == math.ceil(300_000 / WINDOW_BYTES) and sent_bps <= links_module.BUDGET_BPS * 1.02
    firsts = [per_period[k] for k in starts]
    middle = [n for k, n in enumerate(per_period[:-1]) if k not in starts and k + 1 not in starts]  # whole periods
    mean = np.mean(middle)
    assert max(middle) <= 1.1 * mean and min(middle) >= 0.9 * mean, per_period
    assert max(firsts) <= BURST_S / 0.01 * 1.1 * mean, firsts
    log_rate = 300_000 / (len(per_period) * 0.01)
    print(f"log asked window by window: {mean:.1f} LOG_DATA per period ({min(middle)}-{max(middle)}; a window's "
          f"first {min(firsts)}-{max(firsts)}), {log_rate / 1000:.0f} kB/s of log")
    assert log_rate > 0.8 * links_module.BUDGET_BPS * 90 / 109, log_rate  # LOG_DATA: 90 of its 109 bytes


def test_a_log_asked_to_the_end_goes_at_the_paced_rate_past_its_window(tmp_path):
    """A 600 kB log asked for to the end on one link: its first WINDOW_BYTES at the link's budget, the rest
    evenly at PACED_BPS of log (each period within one LOG_DATA of its share), the link within its budget."""
    per_period, _, sent_bps = _log_download(tmp_path, 600_000, None)
    assert sent_bps <= links_module.BUDGET_BPS * 1.02
    at_budget = math.ceil(WINDOW_BYTES / 90)
    cumulative = np.cumsum(per_period)
    burst = int(np.searchsorted(cumulative, at_budget))  # the period the window ends in
    assert burst <= at_budget * 109 / (links_module.BUDGET_BPS * 0.01) + 2, per_period[:burst + 1]
    share = PACED_BPS * 0.01 / 90
    paced = per_period[burst + 2:-1]
    assert all(abs(n - share) <= 1 for n in paced), per_period
    print(f"log asked to the end: window in {burst + 1} periods, then {np.mean(paced):.1f} LOG_DATA per period "
          f"({min(paced)}-{max(paced)}), {np.mean(paced) * 90 / 10:.0f} kB/s of log")


def test_a_source_that_waits_is_asked_again_and_the_others_go_on():
    """A bulk source answering WAIT keeps its place and is asked again at the next tick; another source gets
    the budget meanwhile; WAIT from every source ends the tick's bulk with budget left."""
    mav = M.MAVLink(None, 1, 1)
    link = Link(("127.0.0.1", 1), 1, 1, {})
    asked = []

    def sometimes(now_ns):
        asked.append(now_ns)
        return WAIT if now_ns < 2 * PERIOD_NS else None

    others = iter(range(5))
    link.add_bulk("waits", sometimes)
    link.add_bulk("flows", lambda now_ns: next((mav.statustext_encode(6, b"m%d" % k, 0, 0) for k in others), None))
    parser = M.MAVLink(None)
    heard = [m.text for d in link.tick(PERIOD_NS, lambda mid: None) for m in parser.parse_buffer(d)]
    assert heard == [f"m{k}" for k in range(5)] and set(asked) == {PERIOD_NS} and link.pending == 1
    assert link.tick(2 * PERIOD_NS, lambda mid: None) == [] and link.pending == 0 and asked[-1] == 2 * PERIOD_NS
    assert link.dropped == 0


def test_a_parameter_download_is_paced_by_a_small_budget():
    """On a 10 kB/s link the list of PARAM_VALUE (37 bytes each) goes out at most one period's budget plus one
    message at a time, over len * 37 / 10000 s, in index order and every one of them."""
    budget = 10_000
    link = Link(("127.0.0.1", 1), 1, 1, {}, budget_bps=budget)
    mav = M.MAVLink(None, 1, 1)
    remaining = iter(range(200))
    link.add_bulk("params", lambda now_ns: next((mav.param_value_encode(b"P%d" % k, k, M.MAV_PARAM_TYPE_REAL32, 200, k)
                                                 for k in remaining), None))
    parser = M.MAVLink(None)
    per_period, indices = [], []
    for step in range(1, 2000):
        datagrams = link.tick(step * PERIOD_NS, lambda mid: None)
        size = sum(len(d) for d in datagrams)
        indices += [m.param_index for d in datagrams for m in parser.parse_buffer(d)]
        per_period.append(size)
        if not link.pending:
            break
    assert indices == list(range(200))
    assert max(per_period[1:]) <= budget * PERIOD_NS / NS + 40
    assert per_period[0] <= budget * BURST_S + 40
    seconds = len(per_period) * PERIOD_NS / NS
    assert seconds == pytest.approx(sum(per_period) / budget, rel=0.1)


def test_heartbeat_and_acks_survive_a_flood(tmp_path):
    """Three clients downloading the parameters in a loop (a new PARAM_REQUEST_LIST every period) and a fourth
    sending 600 COMMAND_LONG a second, on links with a tenth of the budget: every command gets its
    COMMAND_ACK, every link its HEARTBEAT each second, and nothing piles up between periods (measured: 3000
    acks of 3000, at most one transfer waiting on a link)."""
    rig = Rig(tmp_path)
    try:
        loaders = [Client(rig, 20 + k, 230 + k) for k in range(3)]
        commander = Client(rig, 30, 240)
        for c in loaders + [commander]:
            hello(c)
            rig.vehicle.endpoint.links.by_address[c.address].budget_bps = links_module.BUDGET_BPS // 10
        sent = 0

        def flood(r: Rig) -> None:
            nonlocal sent
            for c in loaders:
                c.send(c.mav.param_request_list_encode(1, 1))
            for _ in range(6):
                commander.send(commander.mav.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 9999, sent,
                                                                 0, 0, 0, 0, 0))
                sent += 1

        rig.hooks.append(flood)
        start = rig.t
        peak = 0
        for _ in range(500):
            rig.step()
            for c in loaders + [commander]:
                c.collect()
            peak = max(peak, max(k.pending for k in rig.vehicle.endpoint.links))
        acks = commander.of("COMMAND_ACK")
        assert sent == 3000 and len(acks) == sent
        for c in loaders + [commander]:
            beats = [t for t, m in c.log if m.get_type() == "HEARTBEAT" and t >= start]
            assert len(beats) >= 5 and max(np.diff(beats)) <= 1.0 + 1e-9, beats
            assert c.of("PARAM_VALUE") or c is commander
        print(f"flood: {sent} commands, {len(acks)} acks, peak {peak} waiting on a link")
        assert peak <= 1  # the parameter list under way: nothing piles up
    finally:
        rig.close()


def test_queues_and_links_are_bounded():
    """A full reply or priority queue drops (and counts) what does not fit; a ninth bulk transfer drops the
    oldest; a seventeenth heard address replaces the longest silent heard one, never a configured one; the
    routes remember the last link each client was heard on."""
    mav = M.MAVLink(None, 1, 1)
    link = Link(("127.0.0.1", 1), 1, 1, {})
    for _ in range(REPLY_MAX + 5):
        link.queue(mav.statustext_encode(6, b"x", 0, 0))
    for _ in range(PRIORITY_MAX + 3):
        link.queue(mav.command_ack_encode(1, 0, 0, 0, 255, 190))
    for k in range(BULK_MAX + 1):
        link.add_bulk(k, lambda now_ns: None)
    assert link.pending == REPLY_MAX + PRIORITY_MAX + BULK_MAX and link.dropped == 5 + 3 + 1

    links = Links(1, 1, {})
    links.get(("127.0.0.1", 5000), configured=True)
    for k in range(MAX_LINKS + 1):
        links.heard(links.get(("127.0.0.1", 6000 + k), now_ns=k), 200 + k, 190, now_ns=k)
    addresses = set(links.by_address)
    assert len(links) == MAX_LINKS + 1 and ("127.0.0.1", 5000) in addresses and ("127.0.0.1", 6000) not in addresses
    assert links.route(200, 190) is None and links.route(216, 0) is links.by_address[("127.0.0.1", 6016)]


def test_a_period_goes_out_in_few_datagrams_of_whole_messages():
    """Everything a link sends in one period is packed into datagrams of at most DATAGRAM_BYTES, each holding
    whole messages: 100 PARAM_VALUE (3.7 kB) are 3 datagrams, parsed back in order."""
    link = Link(("127.0.0.1", 1), 1, 1, {})
    mav = M.MAVLink(None, 1, 1)
    for k in range(100):
        link.queue(mav.param_value_encode(b"P%d" % k, k, M.MAV_PARAM_TYPE_REAL32, 100, k))
    datagrams = link.flush()
    parser = M.MAVLink(None)
    assert all(len(d) <= DATAGRAM_BYTES for d in datagrams) and len(datagrams) == math.ceil(100 * 37 / DATAGRAM_BYTES)
    assert [m.param_index for d in datagrams for m in parser.parse_buffer(d)] == list(range(100))
    seqs = [m.get_seq() for d in datagrams for m in M.MAVLink(None).parse_buffer(d)]
    assert seqs == list(range(100))


def test_poll_reads_a_bounded_amount_per_step(tmp_path):
    """A client that has sent 400 kB at once: one poll reads at most RECEIVE_BYTES_PER_POLL (plus the datagram
    that crossed it); the rest waits in the socket for the next steps, and all of it arrives."""
    rig = Rig(tmp_path)
    udp = UdpLink(rig.vehicle.endpoint, ("127.0.0.1", 0), [])
    try:
        client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = M.MAVLink(None, 245, 190)
        ping = mav.ping_encode(1, 1, 1, 1).pack(mav)
        datagram = ping * (4000 // len(ping))
        for _ in range(100):
            client.sendto(datagram, udp.address)
        counts = [udp.poll()]
        assert counts[0] * len(datagram) <= RECEIVE_BYTES_PER_POLL + len(datagram)
        while sum(counts) < 100 and len(counts) < 50:
            counts.append(udp.poll())
        assert sum(counts) == 100 and len(counts) >= 400_000 // RECEIVE_BYTES_PER_POLL
        client.close()
    finally:
        udp.close()
        rig.close()



def test_a_link_skipped_while_idle_sends_what_it_would_have_sent():
    """A link ticked every period and its twin ticked only when not `idle` send the same bytes in the same
    periods, through a rate change and a queued reply; idle says False as soon as a stream is due or a
    message waits."""
    intervals = {M.MAVLINK_MSG_ID_HEARTBEAT: NS, M.MAVLINK_MSG_ID_ATTITUDE: 50_000_000,
                 M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 100_000_000}
    every, skipped = (Link(("127.0.0.1", 1), 1, 1, intervals) for _ in range(2))
    mav = M.MAVLink(None, 1, 1)

    def telemetry(now_ns):
        def build(mid):
            ms = now_ns // 1_000_000
            if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
            if mid == M.MAVLINK_MSG_ID_ATTITUDE:
                return mav.attitude_encode(ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
            return mav.local_position_ned_encode(ms, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
        return build

    sent_every, sent_skipped, idle_periods = [], [], 0
    for step in range(1, 301):
        now = step * PERIOD_NS
        if step == 120:
            for link in (every, skipped):
                link.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 30_000_000)
                assert not link.idle(now)
        if step == 200:
            for link in (every, skipped):
                link.queue(mav.statustext_encode(6, b"reply", 0, 0))
                assert not link.idle(now)
        sent_every.append(every.tick(now, telemetry(now)))
        if skipped.idle(now):
            idle_periods += 1
            sent_skipped.append([])
        else:
            sent_skipped.append(skipped.tick(now, telemetry(now)))
    assert sent_skipped == sent_every
    assert sum(1 for d in sent_every if d) + idle_periods == 300 and idle_periods > 150


def test_a_link_with_every_stream_off_is_idle_until_one_is_on():
    link = Link(("127.0.0.1", 1), 1, 1, {M.MAVLINK_MSG_ID_ATTITUDE: 0})
    assert link.tick(PERIOD_NS, lambda mid: None) == [] and link.idle(10 ** 15)
    link.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, PERIOD_NS)
    assert not link.idle(2 * PERIOD_NS)
