"""Ground side of the MISSION microservice (MISSION_INT, https://mavlink.io/en/services/mission.html) for one
vehicle: upload, download and clear of the mission (mission_type 0), one transfer at a time. Time is passed in
(wall-clock seconds of the ground station); no sockets here.

Timeouts as the spec recommends: 1.5 s for MISSION_COUNT, MISSION_REQUEST_LIST and MISSION_CLEAR_ALL, 0.25 s
while items flow (as the vehicle side); the last message is re-sent at most 5 times, then the transfer fails and
an upload or download is cancelled with MISSION_ACK MAV_MISSION_OPERATION_CANCELLED. Only mission messages
addressed to us (or broadcast) are taken: the vehicle's answers to another ground station are not ours. An
ACCEPTED MISSION_ACK counts only where it can be the answer (after an upload's last item, or to a clear): one
during a download, or before the last item went out, is a stale repeat and ignored.
"""

from dataclasses import dataclass, field, fields, replace
from typing import Callable

from pymavlink.dialects.v20 import common as M

TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
MISSION = M.MAV_MISSION_TYPE_MISSION
ACCEPTED = M.MAV_MISSION_ACCEPTED


def _items(n: int) -> str:
    return f"{n} item" if n == 1 else f"{n} items"


def result_name(result: int) -> str:
    """MAV_MISSION_RESULT's name of a MISSION_ACK type, e.g. MAV_MISSION_DENIED."""
    entry = M.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


@dataclass
class MissionItemInt:
    """One MISSION_ITEM_INT without its target ids. Local frames: x, y in 1e-4 m; global frames: lat, lon in
    1e-7 deg; z in m (float)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION

    def to_message(self, mav: M.MAVLink, target_system: int, target_component: int):
        return mav.mission_item_int_encode(target_system, target_component,
                                           **{f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def from_message(cls, msg) -> "MissionItemInt":
        return cls(**{f.name: getattr(msg, f.name) for f in fields(cls)})


@dataclass
class _Transfer:
    kind: str  # "upload", "download" or "clear"
    done: Callable | None
    last: object  # the message re-sent on a time-out
    timeout_s: float
    deadline_s: float
    retries: int = 0
    items: list[MissionItemInt] = field(default_factory=list)  # upload: to send; download: received so far
    count: int | None = None  # download: from MISSION_COUNT
    confirmed: int = 0  # upload: items the vehicle has (the seq it asks for next)
    all_sent: bool = False  # upload: the last item went out, so an ACCEPTED can be its answer


class MissionClient:
    def __init__(self, mav: M.MAVLink, send: Callable, system_id: int, component_id: int = 1):
        self.mav, self.send, self.system_id, self.component_id = mav, send, system_id, component_id
        self.progress = 0.0  # 0..1 of the current (or last) transfer
        self._transfer: _Transfer | None = None
        self._last_status = "idle"

    @property
    def busy(self) -> bool:
        return self._transfer is not None

    @property
    def status(self) -> str:
        """A short line for the page: the transfer under way, else how the last one ended."""
        t = self._transfer
        if t is None:
            return self._last_status
        if t.kind == "upload":
            return f"uploading {t.confirmed}/{len(t.items)}"
        if t.kind == "download":
            return "downloading" if t.count is None else f"downloading {len(t.items)}/{t.count}"
        return "clearing"

    def upload(self, items: list[MissionItemInt], now_s: float, done: Callable[[bool, str], None] | None = None):
        """Replace the vehicle's mission (renumbered 0..n-1; an empty list clears it); done(ok, text)."""
        if self._refuse_if_busy(done, ()):
            return
        items = [replace(item, seq=k, mission_type=MISSION) for k, item in enumerate(items)]
        count = self.mav.mission_count_encode(self.system_id, self.component_id, len(items), MISSION)
        self._start(_Transfer("upload", done, count, TIMEOUT_S, now_s, items=items), now_s)

    def download(self, now_s: float, done: Callable[[bool, str, list[MissionItemInt]], None] | None = None):
        """Read the vehicle's mission; done(ok, text, items)."""
        if self._refuse_if_busy(done, ([],)):
            return
        request = self.mav.mission_request_list_encode(self.system_id, self.component_id, MISSION)
        self._start(_Transfer("download", done, request, TIMEOUT_S, now_s), now_s)

    def clear(self, now_s: float, done: Callable[[bool, str], None] | None = None):
        """MISSION_CLEAR_ALL; done(ok, text)."""
        if self._refuse_if_busy(done, ()):
            return
        clear = self.mav.mission_clear_all_encode(self.system_id, self.component_id, MISSION)
        self._start(_Transfer("clear", done, clear, TIMEOUT_S, now_s), now_s)

    def handle(self, msg, now_s: float) -> bool:
        """Take a mission message of this vehicle addressed to us; False for anything else."""
        kind = msg.get_type()
        if kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"):
            return False
        if (msg.target_system not in (0, self.mav.srcSystem) or msg.target_component not in (0, self.mav.srcComponent)
                or msg.mission_type != MISSION):
            return False
        t = self._transfer
        if t is None:
            return True
        if kind == "MISSION_ACK":
            self._on_ack(t, msg.type)
        elif t.kind == "upload" and kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.seq < len(t.items):
            t.confirmed = max(t.confirmed, msg.seq)
            t.all_sent |= msg.seq == len(t.items) - 1
            self.progress = t.confirmed / len(t.items)
            self._send(t, t.items[msg.seq].to_message(self.mav, self.system_id, self.component_id), ITEM_TIMEOUT_S,
                       now_s)
        elif t.kind == "download" and kind == "MISSION_COUNT" and t.count is None:
            t.count = msg.count
            self._request_next(t, now_s)
        elif t.kind == "download" and kind == "MISSION_ITEM_INT" and t.count is not None and msg.seq == len(t.items):
            t.items.append(MissionItemInt.from_message(msg))
            self.progress = len(t.items) / t.count
            self._request_next(t, now_s)
        return True

    def tick(self, now_s: float) -> None:
        """Re-send what went unanswered; fail the transfer when its retries are spent."""
        t = self._transfer
        if t is None or now_s < t.deadline_s:
            return
        if t.retries >= MAX_RETRIES:
            if t.kind != "clear":
                self.send(self.mav.mission_ack_encode(self.system_id, self.component_id,
                                                      M.MAV_MISSION_OPERATION_CANCELLED, MISSION))
            self._finish(False, f"timed out: {t.last.get_type()} sent {MAX_RETRIES + 1} times, no answer")
        else:
            t.retries += 1
            t.deadline_s = now_s + t.timeout_s
            self.send(t.last)

    # --- helpers ---

    def _refuse_if_busy(self, done, extra: tuple) -> bool:
        if self._transfer is None:
            return False
        if done:
            done(False, "busy", *extra)
        return True

    def _start(self, t: _Transfer, now_s: float) -> None:
        self._transfer, self.progress = t, 0.0
        self._send(t, t.last, t.timeout_s, now_s)

    def _send(self, t: _Transfer, msg, timeout_s: float, now_s: float) -> None:
        t.last, t.timeout_s, t.deadline_s, t.retries = msg, timeout_s, now_s + timeout_s, 0
        self.send(msg)

    def _request_next(self, t: _Transfer, now_s: float) -> None:
        if len(t.items) < t.count:
            seq = len(t.items)
            self._send(t, self.mav.mission_request_int_encode(self.system_id, self.component_id, seq, MISSION),
                       ITEM_TIMEOUT_S, now_s)
            return
        self.send(self.mav.mission_ack_encode(self.system_id, self.component_id, ACCEPTED, MISSION))
        self.progress = 1.0
        self._finish(True, f"downloaded {_items(t.count)}")

    def _on_ack(self, t: _Transfer, result: int) -> None:
        if result != ACCEPTED:
            self._finish(False, f"{t.kind} failed: {result_name(result)}")
        elif t.kind == "clear" or (t.kind == "upload" and (t.all_sent or not t.items)):
            self.progress = 1.0
            cleared = t.kind == "clear" or not t.items
            self._finish(True, "mission cleared" if cleared else f"uploaded {_items(len(t.items))}")

    def _finish(self, ok: bool, text: str) -> None:
        t, self._transfer = self._transfer, None
        self._last_status = text
        if t.done is None:
            return
        if t.kind == "download":
            t.done(ok, text, t.items if ok else [])
        else:
            t.done(ok, text)
