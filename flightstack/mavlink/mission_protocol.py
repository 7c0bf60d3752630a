"""The vehicle side of the MAVLink mission microservice, integer variant, as an I/O-free state machine.

Spec: https://mavlink.io/en/services/mission.html. Time comes in as integer nanoseconds of simulation time,
never from a clock, so a sped-up simulation keeps the protocol's timing. Where the spec leaves room:

- A request left unanswered for ITEM_TIMEOUT_NS (250 ms, the spec's item timeout) is re-sent, at most
  MAX_RETRIES (5) times; then the transfer is cancelled with MISSION_ACK MAV_MISSION_OPERATION_CANCELLED, the
  spec's cancellation (PX4 instead goes quiet after 5 s). Progress (an expected item) resets the retries.
- Upload: items are checked with `accepts` after the last one arrives (PX4 checks each on arrival); the ACK
  carries the first error in seq order. Only an accepted upload replaces the mission, so a failed, cancelled
  or superseded upload leaves the old one intact. The new current item is the first one flagged `current`,
  else 0. An item already received is a retransmission and ignored; one ahead of the expected seq makes us
  re-request the expected one; the last item of a finished upload, from its partner, gets the final ACK again.
  Any other item outside an upload gets MAV_MISSION_ERROR (PX4).
- Legacy MISSION_ITEM (float x, y) is answered with MAV_MISSION_UNSUPPORTED and ends its sender's upload:
  its x, y would need frame-dependent scaling that MISSION_ITEM_INT makes explicit (PX4 accepts it).
  MISSION_REQUEST is answered with MISSION_ITEM_INT, as the spec asks and PX4 does.
- Download: MISSION_COUNT is re-sent like a request until the first item request arrives; from then on the
  GCS drives, and a download it leaves silent for DOWNLOAD_SILENCE_NS ends (with OPERATION_CANCELLED,
  unless every item was sent and only its final ACK went missing). A request for seq >= count ends the
  download with MAV_MISSION_INVALID_SEQUENCE; requests outside a download are ignored (PX4). A downloaded
  item's `current` flag tells whether it is the current item now (spec).
- One transfer at a time. Another GCS's COUNT, REQUEST_LIST, CLEAR_ALL, item or request meanwhile gets
  MAV_MISSION_DENIED (PX4 sends MAV_MISSION_ERROR); a download whose last item went out no longer blocks.
  The transfer's own partner may always start over: its new COUNT (e.g. it missed our first request),
  REQUEST_LIST or CLEAR_ALL replaces its transfer. A non-ACCEPTED MISSION_ACK from the partner cancels an
  upload; any MISSION_ACK from it ends a download.
- Fence and rally types are not kept: their messages get MAV_MISSION_UNSUPPORTED with their mission_type and
  touch nothing. CLEAR_ALL with MAV_MISSION_TYPE_ALL clears the mission, the only type stored.
- MISSION_SET_CURRENT is taken at any time, also during a transfer (PX4 refuses then). It is answered with a
  broadcast MISSION_CURRENT, unchanged when seq is invalid (PX4; the STATUSTEXT is the owner's business).
  MISSION_CURRENT and MISSION_ITEM_REACHED are broadcast (target 0, 0), as the spec asks.
"""

from dataclasses import asdict, dataclass, field, fields
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

ITEM_TIMEOUT_NS = 250_000_000
MAX_RETRIES = 5
DOWNLOAD_SILENCE_NS = 2 * (MAX_RETRIES + 1) * ITEM_TIMEOUT_NS  # twice a GCS's patience: we never give up first
NO_MISSION_TOTAL = 65535  # MISSION_CURRENT.total when no mission is stored

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


@dataclass(frozen=True)
class StoredItem:
    """One MISSION_ITEM_INT as stored on the vehicle: all its fields but the target ids and mission_type."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg) -> "StoredItem":
        return cls(**{f.name: getattr(msg, f.name) for f in fields(cls)})


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    deadline_ns: int = 0
    retries: int = 0
    received: list[StoredItem] = field(default_factory=list)


@dataclass
class _Download:
    partner: tuple[int, int]
    deadline_ns: int
    retries: int = 0
    count_arrived: bool = False  # an item request came, so the GCS has our MISSION_COUNT
    all_sent: bool = False  # the last item went out: only the GCS's final ACK is missing


@dataclass(frozen=True)
class _FinishedUpload:
    partner: tuple[int, int]
    last_seq: int
    result: int


class MissionProtocol:
    """The mission microservice of one vehicle: stores the mission and serves one transfer at a time.

    send(msg, target_system, target_component) emits a message; on_mission_changed(items) follows an accepted
    upload or a clear; on_set_current(seq) follows a GCS's change of the current item. now_ns_fn, if given,
    supplies simulation time to calls that pass no now_ns.
    """

    def __init__(self, mav, send, on_mission_changed, on_set_current, now_ns_fn=None):
        self.mav = mav
        self._send = send
        self._on_mission_changed = on_mission_changed
        self._on_set_current = on_set_current
        self._now_ns_fn = now_ns_fn
        self.items: list[StoredItem] = []
        self.current = 0
        self.execution_state = mavlink.MISSION_STATE_NOT_STARTED  # MISSION_STATE_* while a mission is stored
        self.mission_mode = 0  # MISSION_CURRENT.mission_mode: 0 unknown, 1 in mission mode, 2 suspended
        self.accepts: Callable[[StoredItem], int] = lambda item: ACCEPTED
        self._transfer: _Upload | _Download | None = None
        self._finished_upload: _FinishedUpload | None = None
        self._handlers = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item_int,
            "MISSION_ITEM": self._on_legacy_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current_msg,
        }

    # --- the owner's interface ---

    def handle(self, msg, now_ns: int | None = None) -> bool:
        """Consume a mission message addressed to us; False for anything else."""
        handler = self._handlers.get(msg.get_type())
        if handler is None or not self._addressed_to_us(msg):
            return False
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        clears_all = msg.get_type() == "MISSION_CLEAR_ALL" and mission_type == mavlink.MAV_MISSION_TYPE_ALL
        if mission_type != MISSION and not clears_all:
            if msg.get_type() != "MISSION_ACK":
                self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return True
        handler(msg, sender, self._now(now_ns))
        return True

    def tick(self, now_ns: int | None = None) -> None:
        """Re-send what went unanswered; cancel a transfer that ran out of retries or went silent."""
        now = self._now(now_ns)
        transfer = self._transfer
        if transfer is None or now < transfer.deadline_ns:
            return
        if isinstance(transfer, _Download) and transfer.count_arrived:
            self._transfer = None
            if not transfer.all_sent:
                self._ack(transfer.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED)
        elif transfer.retries == MAX_RETRIES:
            self._transfer = None
            self._ack(transfer.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED)
        else:
            transfer.retries += 1
            if isinstance(transfer, _Upload):
                self._request_expected(transfer, now)
            else:
                transfer.deadline_ns = now + ITEM_TIMEOUT_NS
                self._send_count(transfer.partner)

    def set_current(self, seq: int) -> None:
        """The vehicle moved on to item seq (e.g. a waypoint was reached); broadcast if it changed."""
        if not 0 <= seq < len(self.items):
            raise ValueError(f"no mission item {seq} (mission of {len(self.items)})")
        if seq != self.current:
            self.current = seq
            self._broadcast(self.mission_current_msg())

    def command_set_current(self, seq: int) -> bool:
        """A GCS asks for item seq (MAV_CMD_DO_SET_MISSION_CURRENT or MISSION_SET_CURRENT): False if invalid."""
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self._on_set_current(seq)
        self._broadcast(self.mission_current_msg())
        return True

    def item_reached(self, seq: int) -> None:
        self._broadcast(self.mav.mission_item_reached_encode(seq))

    def mission_current_msg(self):
        """MISSION_CURRENT for the telemetry stream."""
        if not self.items:
            state = mavlink.MISSION_STATE_NO_MISSION
            return self.mav.mission_current_encode(0, NO_MISSION_TOTAL, state, self.mission_mode)
        return self.mav.mission_current_encode(self.current, len(self.items), self.execution_state, self.mission_mode)

    # --- message handlers ---

    def _on_count(self, msg, sender, now):
        if not self._admit(sender):
            return self._ack(sender, mavlink.MAV_MISSION_DENIED)
        self._finished_upload = None
        if msg.count == 0:
            self._replace_mission([])
            return self._ack(sender, ACCEPTED)
        self._transfer = _Upload(sender, msg.count)
        self._request_expected(self._transfer, now)

    def _on_item_int(self, msg, sender, now):
        upload = self._transfer
        finished = self._finished_upload
        if isinstance(upload, _Upload) and upload.partner == sender:
            expected = len(upload.received)
            if msg.seq == expected:
                upload.received.append(StoredItem.from_message(msg))
                upload.retries = 0
                if len(upload.received) == upload.count:
                    self._complete(upload)
                else:
                    self._request_expected(upload, now)
            elif msg.seq > expected:
                self._request_expected(upload, now)
        elif finished is not None and (sender, msg.seq) == (finished.partner, finished.last_seq):
            self._ack(sender, finished.result)
        else:
            self._ack(sender, mavlink.MAV_MISSION_DENIED if self._other_is_busy(sender) else mavlink.MAV_MISSION_ERROR)

    def _on_legacy_item(self, msg, sender, now):
        if isinstance(self._transfer, _Upload) and self._transfer.partner == sender:
            self._transfer = None
        self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED)

    def _on_request_list(self, msg, sender, now):
        if not self._admit(sender):
            return self._ack(sender, mavlink.MAV_MISSION_DENIED)
        if self.items:
            self._transfer = _Download(sender, deadline_ns=now + ITEM_TIMEOUT_NS)
        self._send_count(sender)

    def _on_request(self, msg, sender, now):
        download = self._transfer
        if not (isinstance(download, _Download) and download.partner == sender):
            if self._other_is_busy(sender):
                self._ack(sender, mavlink.MAV_MISSION_DENIED)
            return
        download.count_arrived = True
        download.deadline_ns = now + DOWNLOAD_SILENCE_NS
        if msg.seq >= len(self.items):
            self._transfer = None
            return self._ack(sender, mavlink.MAV_MISSION_INVALID_SEQUENCE)
        download.all_sent |= msg.seq == len(self.items) - 1
        item = {**asdict(self.items[msg.seq]), "current": int(msg.seq == self.current)}
        self._send(self.mav.mission_item_int_encode(*sender, **item, mission_type=MISSION), *sender)

    def _on_ack(self, msg, sender, now):
        transfer = self._transfer
        if transfer is not None and transfer.partner == sender:
            if isinstance(transfer, _Download) or msg.type != ACCEPTED:
                self._transfer = None

    def _on_clear_all(self, msg, sender, now):
        if not self._admit(sender):
            return self._ack(sender, mavlink.MAV_MISSION_DENIED, msg.mission_type)
        self._finished_upload = None
        self._replace_mission([])
        self._ack(sender, ACCEPTED, msg.mission_type)

    def _on_set_current_msg(self, msg, sender, now):
        if not self.command_set_current(msg.seq):
            self._broadcast(self.mission_current_msg())

    # --- helpers ---

    def _now(self, now_ns):
        if now_ns is not None:
            return now_ns
        if self._now_ns_fn is None:
            raise TypeError("now_ns is required when no now_ns_fn was given")
        return self._now_ns_fn()

    def _addressed_to_us(self, msg) -> bool:
        return msg.target_system in (0, self.mav.srcSystem) and msg.target_component in (0, self.mav.srcComponent)

    def _other_is_busy(self, sender) -> bool:
        """Another partner's transfer is under way (a download whose last item went out is as good as over)."""
        transfer = self._transfer
        return (
            transfer is not None
            and transfer.partner != sender
            and not (isinstance(transfer, _Download) and transfer.all_sent)
        )

    def _admit(self, sender) -> bool:
        """Make way for a new transfer from sender, ending its own; False while another partner's goes on."""
        if self._other_is_busy(sender):
            return False
        self._transfer = None
        return True

    def _request_expected(self, upload: _Upload, now):
        upload.deadline_ns = now + ITEM_TIMEOUT_NS
        seq = len(upload.received)
        self._send(self.mav.mission_request_int_encode(*upload.partner, seq, MISSION), *upload.partner)

    def _send_count(self, partner):
        self._send(self.mav.mission_count_encode(*partner, len(self.items), MISSION), *partner)

    def _complete(self, upload: _Upload):
        self._transfer = None
        result = next((r for r in map(self.accepts, upload.received) if r != ACCEPTED), ACCEPTED)
        self._finished_upload = _FinishedUpload(upload.partner, upload.count - 1, result)
        if result == ACCEPTED:
            self._replace_mission(upload.received)
        self._ack(upload.partner, result)

    def _replace_mission(self, items: list[StoredItem]):
        self.items = list(items)
        self.current = next((item.seq for item in items if item.current), 0)
        self.execution_state = mavlink.MISSION_STATE_NOT_STARTED
        self._on_mission_changed(list(self.items))

    def _ack(self, partner, result: int, mission_type: int = MISSION):
        self._send(self.mav.mission_ack_encode(*partner, result, mission_type), *partner)

    def _broadcast(self, msg):
        self._send(msg, 0, 0)
