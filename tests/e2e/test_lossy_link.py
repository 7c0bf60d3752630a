"""The parameter and mission microservices through a link that loses 20 % of the datagrams each way.

A relay in this file sits between a pymavlink client and `quadstack sitl` (whose --gcs points at the relay):
every datagram either way is dropped with probability LOSS, drawn from a seeded numpy Generator. The client
retransmits as a real GCS does (a request unanswered for RESEND_S is sent again, a bounded number of times);
the vehicle does its own part on simulation time (mission requests re-sent after 250 ms). The sitl runs at
speed 1 so that both sides' timeouts are on comparable clocks."""

import select
import socket
import struct
import threading
import time
from collections import Counter

import numpy as np
from pymavlink.dialects.v20 import common as M
from sitl_helpers import MavSocket

from frames.ned import GeoOrigin

LOSS = 0.2
RESEND_S = 0.5  # the client's patience before it sends a request again
UPLOAD_SILENCE_S = 2.0  # mid-upload the vehicle drives (5 re-requests, 250 ms apart): restart after this
MISSION_TYPE = M.MAV_MISSION_TYPE_MISSION
ITEM_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
               "x", "y", "z", "mission_type")


class LossyRelay(threading.Thread):
    """Two loopback sockets: `client_port` faces the client, `vehicle_port` the vehicle (the sitl's --gcs).
    Forwards both ways, dropping each datagram with probability `loss`, until stop()."""

    def __init__(self, loss: float, seed: int):
        super().__init__(daemon=True)
        self.loss = loss
        self.rng = np.random.default_rng(seed)
        self.client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for s in (self.client_sock, self.vehicle_sock):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.bind(("127.0.0.1", 0))
        self.client_port = self.client_sock.getsockname()[1]
        self.vehicle_port = self.vehicle_sock.getsockname()[1]
        self.vehicle_addr: tuple[str, int] | None = None  # set before start()
        self.client_addr: tuple[str, int] | None = None  # learnt from the client's first datagram
        self.forwarded = Counter()  # "up" (client -> vehicle), "down"
        self.dropped = Counter()
        self.dropped_ids = Counter()  # MAVLink message name -> datagrams dropped
        self._lock = threading.Lock()
        self._halt = threading.Event()

    def reseed(self, seed: int) -> None:
        with self._lock:
            self.rng = np.random.default_rng(seed)

    def _drop(self, data: bytes, direction: str) -> bool:
        with self._lock:
            drop = self.rng.random() < self.loss
        if drop:
            self.dropped[direction] += 1
            if len(data) >= 10 and data[0] == 0xFD:  # MAVLink 2: the 24-bit message id at bytes 7-9
                msgid = data[7] | data[8] << 8 | data[9] << 16
                self.dropped_ids[M.mavlink_map[msgid].msgname if msgid in M.mavlink_map else msgid] += 1
        else:
            self.forwarded[direction] += 1
        return drop

    def run(self) -> None:
        try:
            while not self._halt.is_set():
                ready, _, _ = select.select([self.client_sock, self.vehicle_sock], [], [], 0.05)
                for sock in ready:
                    try:
                        data, addr = sock.recvfrom(65535)
                    except OSError:
                        continue
                    if sock is self.client_sock:
                        self.client_addr = addr
                        if not self._drop(data, "up"):
                            self.vehicle_sock.sendto(data, self.vehicle_addr)
                    elif addr == self.vehicle_addr and self.client_addr is not None:
                        if not self._drop(data, "down"):
                            self.client_sock.sendto(data, self.client_addr)
        finally:
            self.client_sock.close()
            self.vehicle_sock.close()

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)

    def summary(self) -> str:
        rates = {d: self.dropped[d] / max(1, self.dropped[d] + self.forwarded[d]) for d in ("up", "down")}
        protocol = {k: v for k, v in self.dropped_ids.items() if str(k).startswith(("PARAM", "MISSION"))}
        return (f"up: {self.dropped['up']} of {self.dropped['up'] + self.forwarded['up']} dropped ({rates['up']:.1%}), "
                f"down: {self.dropped['down']} of {self.dropped['down'] + self.forwarded['down']} dropped "
                f"({rates['down']:.1%}); protocol messages dropped: {dict(sorted(protocol.items()))}")


def _lossy_setup(start_sitl, seed: int):
    relay = LossyRelay(LOSS, seed)
    sitl = start_sitl(speed=1.0, gcs_ports=[relay.vehicle_port])
    relay.vehicle_addr = ("127.0.0.1", sitl.vehicle_port(1))
    relay.start()
    client = MavSocket(("127.0.0.1", relay.client_port), heartbeat_period=1.0)
    return relay, sitl, client


def _for_client(msg) -> bool:
    return (getattr(msg, "target_system", None), getattr(msg, "target_component", None)) == (255, 190)


# ----- parameters -----

def _fingerprint(msg):
    name = msg.param_id.decode() if isinstance(msg.param_id, bytes) else msg.param_id
    return name, struct.pack("<f", msg.param_value), msg.param_type, msg.param_count


def _download_params(client: MavSocket, deadline_s: float) -> tuple[dict[int, object], dict]:
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for whatever is missing, in rounds."""
    end = time.monotonic() + deadline_s
    got: dict[int, object] = {}
    count = None
    stats = {"list_requests": 0, "index_requests": 0, "rounds": 0}

    def collect(quiet_s: float) -> None:
        """Take PARAM_VALUEs until none came for quiet_s, or all are in."""
        nonlocal count
        last = time.monotonic()
        while time.monotonic() - last < quiet_s and time.monotonic() < end:
            for _addr, msg in client.poll(0.05):
                if msg.get_type() == "PARAM_VALUE" and msg.get_srcSystem() == 1:
                    assert count in (None, msg.param_count), (count, msg)
                    count = msg.param_count
                    got[msg.param_index] = msg
                    last = time.monotonic()
            if count is not None and len(got) == count:
                return

    while count is None and stats["list_requests"] < 5 and time.monotonic() < end:
        client.send(client.mav.param_request_list_encode(1, 1))
        stats["list_requests"] += 1
        collect(RESEND_S)
    while count is not None and len(got) < count and stats["rounds"] < 20 and time.monotonic() < end:
        stats["rounds"] += 1
        for index in sorted(set(range(count)) - set(got)):
            client.send(client.mav.param_request_read_encode(1, 1, b"", index))
            stats["index_requests"] += 1
        collect(RESEND_S)
    return got, stats


def test_parameter_download_through_lossy_link(start_sitl):
    """A full parameter download completes through 20 % loss each way: missing indices re-requested by index,
    in rounds of RESEND_S, at most 20 rounds (a request-answer pair survives with 0.64, so a parameter still
    missing after 20 rounds has probability 0.36^20 ~ 1e-9). Every value, bit for bit, with its name, type and
    count, equals what a loss-free download from the vehicle's own port returns afterwards."""
    relay, sitl, client = _lossy_setup(start_sitl, seed=11)
    try:
        assert client.wait_type("HEARTBEAT", 60) is not None
        t0 = time.monotonic()
        got, stats = _download_params(client, 60.0)
        took = time.monotonic() - t0
        count = next(iter(got.values())).param_count if got else None
        assert count and sorted(got) == list(range(count)), (count, sorted(got), stats)

        direct = MavSocket(("127.0.0.1", sitl.vehicle_port(1)), source_component=191)
        direct.send(direct.mav.param_request_list_encode(1, 1))
        clean: dict[int, object] = {}
        end = time.monotonic() + 60
        while len(clean) < count and time.monotonic() < end:
            for _addr, msg in direct.poll(0.1):
                if msg.get_type() == "PARAM_VALUE":
                    clean[msg.param_index] = msg
        direct.close()
        assert sorted(clean) == list(range(count))
        assert {i: _fingerprint(m) for i, m in got.items()} == {i: _fingerprint(m) for i, m in clean.items()}
        print(f"\nlossy parameter download: {count} parameters in {took:.2f} s, {stats}; relay {relay.summary()}")
        assert relay.dropped["down"] > 0  # the loss was real
    finally:
        client.close()
        relay.stop()


# ----- missions -----

def _f32(v: float) -> float:
    return float(np.float32(v))


def _mission(seed: int) -> list[dict]:
    """Ten waypoints inside the room (+-2.5 m, 0.5-2.5 m up), every float exact in float32."""
    rng = np.random.default_rng(seed)
    origin = GeoOrigin()
    items = []
    for seq in range(10):
        east, north = rng.uniform(-2.5, 2.5, 2)
        lat, lon, _ = origin.to_global((east, north, 0.0))
        items.append(dict(seq=seq, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT,
                          current=int(seq == 0), autocontinue=1, param1=_f32(rng.uniform(0, 2)),
                          param2=_f32(rng.uniform(0.05, 0.3)), param3=0.0, param4=_f32(rng.uniform(-180, 180)),
                          x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=_f32(rng.uniform(0.5, 2.5)),
                          mission_type=MISSION_TYPE))
    return items


def _upload(client: MavSocket, items: list[dict], deadline_s: float) -> tuple[int | str | None, dict]:
    """MISSION_COUNT, then answer whatever MISSION_REQUEST_INT arrives. Silence: before the first request,
    re-send the COUNT after RESEND_S; after the last item, re-send it after RESEND_S (its ACK was lost);
    in between the vehicle re-requests by itself, so only after UPLOAD_SILENCE_S (it gave up and its
    cancellation was lost) start over. Returns the final MISSION_ACK's type (None on timeout) and counters."""
    end = time.monotonic() + deadline_s
    n = len(items)
    stats = {"counts_sent": 1, "items_sent": 0, "repeated_requests": 0, "last_item_resent": 0, "restarts": 0}
    requested: set[int] = set()
    client.send(client.mav.mission_count_encode(1, 1, n, MISSION_TYPE))
    last_heard = time.monotonic()
    last_item_sent = False
    while time.monotonic() < end:
        for _addr, msg in client.poll(0.05):
            kind = msg.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and _for_client(msg):
                assert 0 <= msg.seq < n, msg
                stats["repeated_requests"] += msg.seq in requested
                requested.add(msg.seq)
                client.send(client.mav.mission_item_int_encode(1, 1, **items[msg.seq]))
                stats["items_sent"] += 1
                last_item_sent = msg.seq == n - 1
                last_heard = time.monotonic()
            elif kind == "MISSION_ACK" and _for_client(msg):
                if msg.type == M.MAV_MISSION_ACCEPTED:
                    return (msg.type if last_item_sent else "ACCEPTED before the last item was sent"), stats
                if msg.type != M.MAV_MISSION_OPERATION_CANCELLED:
                    return msg.type, stats  # a real refusal: report it
                stats["restarts"] += 1  # the vehicle ran out of retries: start over
                requested.clear()
                client.send(client.mav.mission_count_encode(1, 1, n, MISSION_TYPE))
                stats["counts_sent"] += 1
                last_item_sent = False
                last_heard = time.monotonic()
        silent = time.monotonic() - last_heard
        if last_item_sent and silent > RESEND_S:
            client.send(client.mav.mission_item_int_encode(1, 1, **items[n - 1]))
            stats["last_item_resent"] += 1
            last_heard = time.monotonic()
        elif silent > (RESEND_S if not requested else UPLOAD_SILENCE_S):
            stats["restarts"] += bool(requested)
            requested.clear()
            client.send(client.mav.mission_count_encode(1, 1, n, MISSION_TYPE))
            stats["counts_sent"] += 1
            last_heard = time.monotonic()
    return None, stats


def _download(client: MavSocket, deadline_s: float) -> tuple[list | None, dict]:
    """MISSION_REQUEST_LIST until a COUNT comes, then each item by MISSION_REQUEST_INT, re-sent after
    RESEND_S; a cancellation from the vehicle starts over. None if the deadline passes."""
    end = time.monotonic() + deadline_s
    stats = {"list_requests": 0, "item_requests": 0, "restarts": 0}
    while time.monotonic() < end:
        count = None
        while count is None and time.monotonic() < end:
            client.send(client.mav.mission_request_list_encode(1, 1, MISSION_TYPE))
            stats["list_requests"] += 1
            msg = client.wait(lambda m: m.get_type() == "MISSION_COUNT" and _for_client(m), RESEND_S)
            count = None if msg is None else msg.count
        items: list = []
        cancelled = False
        while count is not None and len(items) < count and not cancelled and time.monotonic() < end:
            seq = len(items)
            client.send(client.mav.mission_request_int_encode(1, 1, seq, MISSION_TYPE))
            stats["item_requests"] += 1
            msg = client.wait(lambda m: _for_client(m) and (
                (m.get_type() == "MISSION_ITEM_INT" and m.seq == seq) or m.get_type() == "MISSION_ACK"), RESEND_S)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                cancelled = True
                stats["restarts"] += 1
            else:
                items.append(msg)
        if count is not None and len(items) == count:
            client.send(client.mav.mission_ack_encode(1, 1, M.MAV_MISSION_ACCEPTED, MISSION_TYPE))
            return items, stats
    return None, stats


def test_mission_round_trips_through_lossy_link(start_sitl):
    """Five times, with a fresh drop seed and a fresh 10-waypoint mission each: the upload ends with MISSION_ACK
    ACCEPTED, and a download through the same lossy relay returns exactly the uploaded items, every field
    (the client addressed as the target). Nothing is corrupted or reordered by the retransmissions on either
    side; a transfer that cannot complete would show as None (deadline 60 s of wall time each: about 2 s on a
    quiet machine, where an item needs a request-answer pair to survive, probability 0.64, retried every 250 ms
    by the vehicle; a loaded machine runs the speed-1 sitl late, then in bursts)."""
    relay, sitl, client = _lossy_setup(start_sitl, seed=100)
    up_log = []
    try:
        assert client.wait_type("HEARTBEAT", 60) is not None
        for rep in range(5):
            relay.reseed(100 + rep)
            items = _mission(rep)
            t0 = time.monotonic()
            ack, up_stats = _upload(client, items, 60.0)
            up_log.append(up_stats)
            t1 = time.monotonic()
            down, down_stats = _download(client, 60.0) if ack == M.MAV_MISSION_ACCEPTED else (None, {})
            t2 = time.monotonic()
            same = down is not None and [{f: getattr(m, f) for f in ITEM_FIELDS} for m in down] == items
            print(f"\nround {rep}: upload {t1 - t0:.2f} s {up_stats}, ack {ack}; download {t2 - t1:.2f} s "
                  f"{down_stats}, identical {same}")
            assert ack == M.MAV_MISSION_ACCEPTED, (rep, ack, up_stats)
            assert down is not None, (rep, down_stats)
            assert all(_for_client(m) for m in down)
            for m, sent in zip(down, items):
                assert {f: getattr(m, f) for f in ITEM_FIELDS} == sent, rep
            assert len(down) == len(items)
        print(f"relay {relay.summary()}")
        assert sum(s["repeated_requests"] for s in up_log) > 0  # the vehicle did re-request on its own
        assert relay.dropped_ids["MISSION_REQUEST_INT"] + relay.dropped_ids["MISSION_ITEM_INT"] > 0
    finally:
        client.close()
        relay.stop()
    code, _ = sitl.stop()
    assert code == 0
