"""Ground side of MAVLink's log download for one vehicle (LOG_REQUEST_LIST / LOG_ENTRY, LOG_REQUEST_DATA /
LOG_DATA, LOG_ERASE, LOG_REQUEST_END; flightstack/mavlink/log_protocol.py is the vehicle side). Time is passed
in (wall-clock seconds of the ground station); no sockets here. One operation at a time.

A download treats the log as 90-byte bins (LOG_DATA's payload) and goes in rounds. A round asks for the runs of
bins still missing in the part already swept (at most MAX_GAPS of them), then for the next window of WINDOW_BINS.
It ends when the last message of its last request arrives, or after DATA_TIMEOUT_S of silence (that request or
its tail was lost), and the next round starts. Our vehicle queues the requests; one that keeps only the latest
(PX4) still gets there, a run per round once swept. MAX_RETRIES silent rounds in a row fail the download.
"""

import math
from dataclasses import dataclass
from typing import BinaryIO, Callable

from pymavlink.dialects.v20 import common as M

DATA_LEN = 90  # bytes in one LOG_DATA
WINDOW_BINS = 512  # 46 080 bytes per request (QGroundControl's chunk)
MAX_GAPS = 32  # requests for missing runs per round (MAVProxy sends 20); below the vehicle's queue of 64
LIST_TIMEOUT_S = 0.5  # without a LOG_ENTRY the list request (or its missing part) is re-sent
DATA_TIMEOUT_S = 0.15  # silence that ends a round: 15 control periods without a LOG_DATA
MAX_RETRIES = 5
ALL_LOGS = 0xFFFF  # LOG_REQUEST_LIST.end for "the last one"


@dataclass(frozen=True)
class LogEntry:
    id: int
    time_utc: int  # s since 1970 (0: unknown)
    size: int  # bytes


@dataclass
class _Listing:
    done: Callable | None
    deadline_s: float
    retries: int = 0
    num_logs: int | None = None
    last_log_num: int = 0


@dataclass
class _Download:
    log_id: int
    size: int  # bytes
    dest: object  # bytearray or a binary file
    done: Callable | None
    deadline_s: float
    have: bytearray  # one flag per bin
    received: int = 0  # bins in `have`
    frontier: int = 0  # first bin the window sweep has not asked for
    last_request: tuple[int, int] = (0, 0)  # bytes [start, end) of the round's last request
    retries: int = 0


class LogClient:
    def __init__(self, mav: M.MAVLink, send: Callable, system_id: int, component_id: int = 1):
        self.mav, self.send, self.system_id, self.component_id = mav, send, system_id, component_id
        self.entries: list[LogEntry] = []  # from the last complete listing, by id
        self.progress = 0.0  # 0..1 of the current (or last) operation
        self._op: _Listing | _Download | None = None
        self._entries: dict[int, LogEntry] = {}
        self._last_status = "idle"

    @property
    def busy(self) -> bool:
        return self._op is not None

    @property
    def status(self) -> str:
        """A short line for the page: the operation under way, else how the last one ended."""
        op = self._op
        if op is None:
            return self._last_status
        if isinstance(op, _Listing):
            return "listing" if op.num_logs is None else f"listing {len(self._entries)}/{op.num_logs}"
        return f"downloading log {op.log_id}: {op.received * DATA_LEN // 1024}/{op.size // 1024} KiB"

    def list(self, now_s: float, done: Callable[[bool, str, list[LogEntry]], None] | None = None) -> None:
        """Ask for every log; done(ok, text, entries)."""
        if self._refuse_if_busy(done, ([],)):
            return
        self._op, self._entries, self.progress = _Listing(done, now_s + LIST_TIMEOUT_S), {}, 0.0
        self._request_list(0, ALL_LOGS)

    def download(self, log_id: int, size: int, now_s: float, done: Callable[[bool, str], None] | None,
                 dest: BinaryIO | bytearray) -> None:
        """Fetch the first `size` bytes (LOG_ENTRY.size) of log `log_id` into dest: a binary file, written at
        each offset, or a bytearray, resized to size (shorter if the log ends sooner); done(ok, text)."""
        if self._refuse_if_busy(done, ()):
            return
        if isinstance(dest, bytearray):
            dest[:] = bytes(size)
        bins = math.ceil(size / DATA_LEN)
        d = _Download(log_id, size, dest, done, now_s, bytearray(bins))
        self._op, self.progress = d, 0.0
        if bins == 0:
            self._finish(True, f"log {log_id} is empty")
        else:
            self._round(d, now_s)

    def erase(self) -> None:
        """LOG_ERASE, ending the operation under way: the vehicle deletes every log (no answer comes; list again
        to see)."""
        self.cancel()
        self.send(self.mav.log_erase_encode(self.system_id, self.component_id))
        self.entries = []

    def cancel(self) -> None:
        """End the operation under way (a download with LOG_REQUEST_END); its done is told so."""
        if self._op is None:
            return
        if isinstance(self._op, _Download):
            self.send(self.mav.log_request_end_encode(self.system_id, self.component_id))
        self._finish(False, "cancelled")

    def handle(self, msg, now_s: float) -> bool:
        """Take LOG_ENTRY and LOG_DATA of this vehicle; False for anything else."""
        kind = msg.get_type()
        if kind == "LOG_ENTRY":
            if isinstance(self._op, _Listing):
                self._on_entry(self._op, msg, now_s)
            return True
        if kind == "LOG_DATA":
            if isinstance(self._op, _Download) and msg.id == self._op.log_id:
                self._on_data(self._op, msg.ofs, bytes(msg.data[:msg.count]), now_s)
            return True
        return False

    def tick(self, now_s: float) -> None:
        """Re-request what went unanswered; fail the operation when its retries are spent."""
        op = self._op
        if op is None or now_s < op.deadline_s:
            return
        if op.retries >= MAX_RETRIES:
            if isinstance(op, _Download):
                self.send(self.mav.log_request_end_encode(self.system_id, self.component_id))
            self._finish(False, f"timed out: no answer to {MAX_RETRIES + 1} requests")
            return
        op.retries += 1
        if isinstance(op, _Download):
            self._round(op, now_s)
            return
        op.deadline_s = now_s + LIST_TIMEOUT_S
        if op.num_logs is None:
            self._request_list(0, ALL_LOGS)
        else:
            missing = [i for i in self._expected_ids(op) if i not in self._entries]
            self._request_list(missing[0], missing[-1])

    # --- listing ---

    def _request_list(self, start: int, end: int) -> None:
        self.send(self.mav.log_request_list_encode(self.system_id, self.component_id, start, end))

    @staticmethod
    def _expected_ids(op: _Listing) -> range:
        """The vehicle's ids: the num_logs up to last_log_num (1..N for ArduPilot and us, 0..N-1 for PX4)."""
        return range(op.last_log_num - op.num_logs + 1, op.last_log_num + 1)

    def _on_entry(self, op: _Listing, msg, now_s: float) -> None:
        if msg.num_logs == 0:
            self.entries = []
            self._finish(True, "no logs")
            return
        op.num_logs, op.last_log_num = msg.num_logs, msg.last_log_num
        op.retries, op.deadline_s = 0, now_s + LIST_TIMEOUT_S
        self._entries[msg.id] = LogEntry(msg.id, msg.time_utc, msg.size)
        expected = self._expected_ids(op)
        self.progress = sum(i in self._entries for i in expected) / op.num_logs
        if self.progress == 1.0:
            self.entries = [self._entries[i] for i in expected]
            self._finish(True, f"{op.num_logs} log{'s' if op.num_logs != 1 else ''}")

    # --- download ---

    def _on_data(self, d: _Download, ofs: int, data: bytes, now_s: float) -> None:
        if ofs % DATA_LEN or ofs > d.size:
            return  # not one of our bins (another ground station's request)
        if len(data) < DATA_LEN and ofs + len(data) < d.size:  # the log ends before its listed size
            self._truncate(d, ofs + len(data))
        data = data[:d.size - ofs]
        k = ofs // DATA_LEN
        if data and not d.have[k]:
            d.have[k] = 1
            d.received += 1
            d.retries = 0
            self._write(d, ofs, data)
            self.progress = d.received / len(d.have)
        if d.received == len(d.have):
            self.send(self.mav.log_request_end_encode(self.system_id, self.component_id))
            self._finish(True, f"log {d.log_id}: {d.size} bytes")
        elif d.last_request[0] <= ofs < d.last_request[1] <= ofs + DATA_LEN:  # the round's last message
            self._round(d, now_s)
        else:
            d.deadline_s = now_s + DATA_TIMEOUT_S

    def _truncate(self, d: _Download, size: int) -> None:
        d.size = size
        del d.have[math.ceil(size / DATA_LEN):]
        d.received = sum(d.have)
        d.frontier = min(d.frontier, len(d.have))
        if isinstance(d.dest, bytearray):
            del d.dest[size:]

    def _write(self, d: _Download, ofs: int, data: bytes) -> None:
        if isinstance(d.dest, bytearray):
            d.dest[ofs:ofs + len(data)] = data
        else:
            d.dest.seek(ofs)
            d.dest.write(data)

    def _round(self, d: _Download, now_s: float) -> None:
        """Ask for the missing runs of the swept part, then for the next window."""
        runs: list[tuple[int, int]] = []
        start = d.have.find(0, 0, d.frontier)
        while start >= 0 and len(runs) < MAX_GAPS:
            end = d.have.find(1, start, d.frontier)
            end = d.frontier if end < 0 else end
            runs.append((start, end))
            start = d.have.find(0, end, d.frontier)
        if d.frontier < len(d.have):
            runs.append((d.frontier, min(d.frontier + WINDOW_BINS, len(d.have))))
            d.frontier = runs[-1][1]
        for first, end in runs:
            ofs = first * DATA_LEN
            d.last_request = (ofs, min(end * DATA_LEN, d.size))
            self.send(self.mav.log_request_data_encode(self.system_id, self.component_id, d.log_id, ofs,
                                                       d.last_request[1] - ofs))
        d.deadline_s = now_s + DATA_TIMEOUT_S

    # --- helpers ---

    def _refuse_if_busy(self, done, extra: tuple) -> bool:
        if self._op is None:
            return False
        if done:
            done(False, "busy", *extra)
        return True

    def _finish(self, ok: bool, text: str) -> None:
        op, self._op = self._op, None
        self._last_status = text
        if ok:
            self.progress = 1.0
        if op.done is None:
            return
        if isinstance(op, _Listing):
            op.done(ok, text, self.entries if ok else [])
        else:
            op.done(ok, text)
