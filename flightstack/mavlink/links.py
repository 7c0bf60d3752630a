"""The vehicle's MAVLink links: one per ground address (host, port), as PX4 runs one MAVLink instance per link.

Sans-IO like the endpoint: time is simulation time passed in, and each link hands back datagrams. A link has

- its own telemetry rates (message id -> interval, from DEFAULT rates; SET_MESSAGE_INTERVAL and
  REQUEST_DATA_STREAM of a client change its link only) and its own MAVLink sequence numbers (PX4's channel);
- its own data-rate budget, `budget_bps` bytes on the wire per simulated second, a token bucket refilled every
  `tick` and holding at most BURST_S of it, so what a link sends is spread evenly over the control periods;
- four kinds of outgoing traffic, in this order of precedence in every tick:
  1. priority messages (HEARTBEAT, COMMAND_ACK): sent whatever the budget (counted against it);
  2. telemetry due now: sent while the budget lasts, else skipped (the stream goes on at its next slot);
  3. replies (everything else addressed to the link), FIFO, while the budget lasts;
  4. bulk sources (a parameter list, a log download): callables pulled for one message at a time while the
     budget lasts, round robin, so a long transfer never crowds out a short one and nothing waits in memory.
     A source may answer WAIT (nothing now, more later): it paces itself below the link's rate (the log
     protocol does past a ground station's first window) and is asked again after the others, and next tick.
  Priority messages and replies queued while a datagram is handled go out right after it (`flush`), the
  rest in `tick`. Queues are bounded: PRIORITY_MAX and REPLY_MAX messages, BULK_MAX sources; what does not
  fit is dropped and counted in `dropped` (a MAVLink client re-asks, as over a lossy radio).
- datagrams of at most DATAGRAM_BYTES, each carrying as many whole messages as fit (MAVLink over UDP allows
  several per datagram; pymavlink, MAVProxy and MAVSDK parse them all): a period's 36 LOG_DATA are 3
  datagrams instead of 36, so a client's socket buffer, which the kernel counts per datagram, holds ten times
  more of them.
"""

from collections import OrderedDict, deque
from typing import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from frames.constants import NS

#: Bytes on the wire per simulated second per link: 3.2 Mbit/s, room for a log download at about 330 kB/s of
#: log next to the default telemetry (about 12 kB/s).
BUDGET_BPS = 400_000
BURST_S = 0.02  # s of budget the bucket holds: two control periods
DATAGRAM_BYTES = 1400  # below Ethernet's 1472-byte UDP payload
PRIORITY_MAX = 64
REPLY_MAX = 256
BULK_MAX = 8
MAX_LINKS = 16  # heard links beyond it replace the longest silent one (configured links stay)
MAX_ROUTES = 256  # (system, component) pairs remembered for routing

PRIORITY_IDS = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_COMMAND_ACK})

#: A bulk source's answer when it has nothing to send now but is not over.
WAIT = object()
#: Called with the tick's simulation time (ns): the next message of a bulk transfer, WAIT, or None when it is over.
BulkSource = Callable[[int], object | None]
#: Packs a message with a link's MAVLink object (its sequence numbers): bytes on the wire, signed or not.
Packer = Callable[[object, mavlink.MAVLink], bytes]


def plain_pack(msg, mav: mavlink.MAVLink) -> bytes:
    return msg.pack(mav)


class Link:
    """One ground address: its rates, budget, queues and sequence numbers."""

    def __init__(self, address, system_id: int, component_id: int, default_intervals_ns: dict[int, int],
                 budget_bps: int = BUDGET_BPS, configured: bool = False, pack: Packer = plain_pack):
        self.address = address
        self.pack = pack
        self.configured = configured  # a --gcs target: kept, whoever else is heard
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.default_intervals_ns = default_intervals_ns
        self.intervals_ns = dict(default_intervals_ns)  # message id -> ns; 0: off
        self.next_ns = {mid: -1 for mid in self.intervals_ns}  # -1: (re)started, sends at the next tick
        self._next_due_ns = -1  # no stream is due before this (ns); -1: look at the next tick
        self.budget_bps = budget_bps
        self._tokens = budget_bps * BURST_S  # bytes it may send now
        self._last_tick_ns: int | None = None
        self._priority: deque = deque()
        self._replies: deque = deque()
        self._bulk: OrderedDict[Hashable, BulkSource] = OrderedDict()
        self._out: list[bytes] = []  # packed messages of this tick
        self.sent_bytes = 0
        self.dropped = 0  # messages refused by a full queue or skipped for want of budget
        self.last_heard_ns = 0

    # ----- rates -----
    def set_interval(self, message_id: int, interval_ns: int | None) -> None:
        """interval_ns: ns between messages, 0 off, None the default. A changed stream (re)starts at the next
        tick; the same interval again (MAVProxy repeats REQUEST_DATA_STREAM every 15 s) keeps its phase."""
        interval = self.default_intervals_ns.get(message_id, 0) if interval_ns is None else interval_ns
        if interval != self.intervals_ns.get(message_id):
            self.intervals_ns[message_id] = interval
            self.next_ns[message_id] = -1
            self._next_due_ns = -1

    def due(self, now_ns: int) -> list[int]:
        """Message ids whose slot has come, their next slot advanced (a restarted stream counts from now)."""
        if now_ns < self._next_due_ns:
            return []
        out = []
        next_due = None
        for mid, interval in self.intervals_ns.items():
            if interval <= 0:
                continue
            if now_ns >= self.next_ns[mid]:
                if self.next_ns[mid] < 0:
                    self.next_ns[mid] = now_ns
                self.next_ns[mid] = max(self.next_ns[mid] + interval, now_ns)
                out.append(mid)
            if next_due is None or self.next_ns[mid] < next_due:
                next_due = self.next_ns[mid]
        self._next_due_ns = next_due if next_due is not None else 2 ** 63 - 1  # every stream off: until a change
        return out

    def idle(self, now_ns: int) -> bool:
        """Whether a tick at now_ns would send nothing: no stream due, nothing queued. The endpoint skips idle
        links; the budget refills at the next tick for the whole time since the last (the same tokens)."""
        return now_ns < self._next_due_ns and not (self._priority or self._replies or self._bulk)

    # ----- queueing -----
    def queue(self, msg) -> None:
        """A message for this link: priority or reply by its id; dropped when its queue is full."""
        kind, bound = (self._priority, PRIORITY_MAX) if msg.get_msgId() in PRIORITY_IDS else (self._replies, REPLY_MAX)
        if len(kind) >= bound:
            self.dropped += 1
        else:
            kind.append(msg)

    def add_bulk(self, key: Hashable, source: BulkSource) -> None:
        """Start (or restart, same key) a bulk transfer; with BULK_MAX under way the oldest is dropped."""
        self._bulk.pop(key, None)
        if len(self._bulk) >= BULK_MAX:
            self._bulk.popitem(last=False)
            self.dropped += 1
        self._bulk[key] = source

    @property
    def pending(self) -> int:
        """Messages and bulk transfers waiting."""
        return len(self._priority) + len(self._replies) + len(self._bulk)

    # ----- sending -----
    def flush(self) -> list[bytes]:
        """Priority messages, then replies while the budget lasts, as datagrams: what answers a request at once."""
        while self._priority:
            self._pack(self._priority.popleft())
        while self._replies and self._tokens > 0:
            self._pack(self._replies.popleft())
        return self._datagrams()

    def tick(self, now_ns: int, telemetry: Callable[[int], object | None]) -> list[bytes]:
        """One control period: refill the budget, send what is due in order of precedence; the datagrams.
        telemetry(message_id) builds a stream's message (None: nothing to send now)."""
        if self._last_tick_ns is not None:
            elapsed = max(now_ns - self._last_tick_ns, 0)
            self._tokens = min(self._tokens + self.budget_bps * elapsed / NS, self.budget_bps * BURST_S)
        self._last_tick_ns = now_ns
        while self._priority:
            self._pack(self._priority.popleft())
        for mid in self.due(now_ns):
            msg = telemetry(mid)
            if msg is None:
                continue
            if self._tokens > 0 or mid in PRIORITY_IDS:
                self._pack(msg)
            else:
                self.dropped += 1
        while self._replies and self._tokens > 0:
            self._pack(self._replies.popleft())
        waiting = 0  # sources in a row that answered WAIT: all of them ends the tick's bulk
        while self._bulk and self._tokens > 0 and waiting < len(self._bulk):
            key, source = next(iter(self._bulk.items()))
            msg = source(now_ns)
            if msg is None:
                del self._bulk[key]
                continue
            self._bulk.move_to_end(key)
            if msg is WAIT:
                waiting += 1
                continue
            waiting = 0
            self._pack(msg)
        return self._datagrams()

    def _pack(self, msg) -> None:
        data = self.pack(msg, self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it (MAVLink.send would)
        self._tokens -= len(data)
        self.sent_bytes += len(data)
        self._out.append(data)

    def _datagrams(self) -> list[bytes]:
        datagrams, current = [], b""
        for data in self._out:
            if current and len(current) + len(data) > DATAGRAM_BYTES:
                datagrams.append(current)
                current = b""
            current += data
        if current:
            datagrams.append(current)
        self._out.clear()
        return datagrams


class Links:
    """Every link of one vehicle, by address, and where each client (system, component) was last heard."""

    def __init__(self, system_id: int, component_id: int, default_intervals_ns: dict[int, int],
                 budget_bps: int = BUDGET_BPS, pack: Packer = plain_pack):
        self.system_id, self.component_id = system_id, component_id
        self.pack = pack
        self.default_intervals_ns = default_intervals_ns
        self.budget_bps = budget_bps
        self.by_address: dict = {}
        self._routes: OrderedDict[tuple[int, int], Link] = OrderedDict()

    def __iter__(self):
        return iter(list(self.by_address.values()))

    def __len__(self) -> int:
        return len(self.by_address)

    def get(self, address, now_ns: int = 0, configured: bool = False) -> Link:
        """The link of `address`, created with the default rates if new."""
        link = self.by_address.get(address)
        if link is None:
            heard = [k for k in self.by_address.values() if not k.configured]
            if len(heard) >= MAX_LINKS:
                self.remove(min(heard, key=lambda k: k.last_heard_ns).address)
            link = Link(address, self.system_id, self.component_id, self.default_intervals_ns, self.budget_bps,
                        configured, self.pack)
            self.by_address[address] = link
        link.configured |= configured
        link.last_heard_ns = max(link.last_heard_ns, now_ns)
        return link

    def remove(self, address) -> None:
        link = self.by_address.pop(address, None)
        for client in [c for c, k in self._routes.items() if k is link]:
            del self._routes[client]

    def heard(self, link: Link, system: int, component: int, now_ns: int) -> None:
        """A message from (system, component) came over `link`: answers to it go there."""
        link.last_heard_ns = now_ns
        self._routes[(system, component)] = link
        self._routes.move_to_end((system, component))
        while len(self._routes) > MAX_ROUTES:
            self._routes.popitem(last=False)

    def route(self, system: int, component: int) -> Link | None:
        """The link (system, component) was last heard on; component 0: any of that system's."""
        link = self._routes.get((system, component))
        if link is None and component == 0:
            link = next((k for (s, _), k in reversed(self._routes.items()) if s == system), None)
        return link
