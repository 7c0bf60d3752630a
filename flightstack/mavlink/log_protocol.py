"""The vehicle side of MAVLink's log download: LOG_REQUEST_LIST -> LOG_ENTRY, LOG_REQUEST_DATA -> LOG_DATA,
LOG_ERASE, LOG_REQUEST_END (https://mavlink.io/en/messages/common.html#LOG_REQUEST_LIST), serving the *.mcap
files of a directory. Free of sockets and clocks: `handle` takes requests, `send(msg, target_system,
target_component)` emits answers, and the data is a paced transfer: `bulk(key, source)` hands the asker's link
a source whose every call gives the next LOG_DATA (None when nothing is left), pulled as the link's data-rate
budget allows (flightstack/mavlink/links.py), as PX4's log handler fills what the link can take. Where the
spec leaves room (ArduPilot's AP_Logger_MAVLinkLogTransfer and PX4's mavlink_log_handler agree unless said):

- Ids are 1..N over the files sorted by name (ArduPilot; PX4 counts from 0); each LOG_REQUEST_LIST takes a new
  snapshot of the directory, so the ids a ground station listed stay valid while it downloads. LOG_ENTRY: id,
  num_logs = last_log_num = N, time_utc the file's mtime (s), size its size (bytes) at listing time. No logs: one
  LOG_ENTRY with id 0 and num_logs 0 (the spec). Entries go out at once, like the parameter list.
- LOG_REQUEST_DATA (count 0xFFFFFFFF: to the end) joins a queue served in order, so a ground station may ask for
  several gaps at once (MAVProxy sends up to 20; ArduPilot answers each at once if it can, PX4 keeps only the
  latest). The queue holds MAX_QUEUED requests; one already queued, or one more, is dropped (the ground station
  asks again for what it misses). A request for another log clears the queue, as do LIST, ERASE and END. Each
  ground station's requests are served by its own source, in order, 90 bytes per LOG_DATA; a request's last
  LOG_DATA may be shorter. A request at or past the end gets one LOG_DATA with count 0 (end of log) at once.
  A file is served as it is now: a log still being written serves what it holds. A request for an id not listed clears the queue, unanswered.
- Pacing (the spec leaves it open): from the moment a ground station has requests queued until they are all
  served, its first WINDOW_BYTES go as fast as the link takes them (its budget: about 330 kB/s of log) and
  the rest at PACED_BPS of log, evenly over the control periods (the source answers WAIT when it is ahead).
  A client that asks for a window at a time is its own flow control: MAVSDK and QGroundControl ask for
  46 080 bytes and for the next when those are in, so the pace never touches them. One that asks for the
  whole log, or for more than a window at once, has none: MAVProxy's `log download` asks for the log to the
  end once and for up to 20 gaps at a time after 0.7 s of silence, and spends about 150 us of CPU on each
  LOG_DATA, so at the link's rate its socket buffer (Linux's default, 208 KiB, holds 92 datagrams: about
  1100 LOG_DATA) overflowed and it asked for a fifth of the log again. The window, 1093 LOG_DATA, is about
  what that buffer holds, so a client that reads nothing meanwhile still gets it; it also holds a round of
  the ground station's own client (groundstation/log_client.py: its gaps and a 46 080-byte window at once),
  which at 10 % loss would otherwise be paced too. The pace is one a client like MAVProxy keeps up with on
  a core of its own
  (`quadstack bench mavlink-log`: MAVProxy asked for none of the log again at 220 and 250 kB/s, for 1-9 %
  at 300 and 2-21 % at the link's rate; 220 leaves it room and still beats the 200 kB/s target).
  Loss does not change the pace: lowering it on re-requests took a lossy radio's loss for congestion (a
  download through 10 % loss went from 4.4 s to 27 s). ArduPilot sends a fixed number of LOG_DATA per loop
  whatever the request (40 in its SITL, 1 on a radio without flow control); PX4 what the link takes.
- LOG_ERASE deletes every *.mcap of the directory (both erase all), unless `erase_refusal()` gives a reason (the
  vehicle's: it is armed, so a flight log is being written; ArduPilot refuses too), which goes out as a warning
  STATUSTEXT instead. LOG_REQUEST_END empties the queue.
"""

import os
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from flightstack.mavlink.links import NS, WAIT

DATA_LEN = 90  # bytes in one LOG_DATA
TO_THE_END = 0xFFFFFFFF  # LOG_REQUEST_DATA.count for "the rest of the log"
MAX_QUEUED = 64
WINDOW_BYTES = 98_304  # bytes a ground station's requests get at the link's rate before the pace: 96 KiB
PACED_BPS = 220_000  # bytes of log per simulated second past a ground station's window
PACE_BURST_S = 0.02  # s of PACED_BPS a paced ground station may save up: two control periods


@dataclass
class _Request:
    partner: tuple[int, int]
    log_id: int
    ofs: int  # next byte to send
    end: int  # one past the last byte to send


@dataclass
class _Pace:
    """One ground station's flow while it has requests queued: its window, then its paced allowance."""

    window: int = WINDOW_BYTES  # bytes it may still be sent at the link's rate
    tokens: float = 0.0  # bytes of log it may be sent now, past its window
    counted_ns: int | None = None  # simulation time the tokens were last counted at


class LogProtocol:
    """Serves the logs of `log_dir()` (a callable, so the owner may set or change the directory; None: no logs)."""

    def __init__(self, mav: mavlink.MAVLink, send: Callable, log_dir: Callable[[], Path | None],
                 erase_refusal: Callable[[], str | None] = lambda: None,
                 statustext: Callable[[int, str], None] = lambda severity, text: None,
                 bulk: Callable[[Hashable, Callable[[int], object | None]], None] = lambda key, source: None):
        self.mav = mav
        self.send = send
        self.log_dir = log_dir
        self.erase_refusal = erase_refusal
        self.statustext = statustext
        self.bulk = bulk
        self._files: list[Path] | None = None  # the last listing's snapshot, ids 1..N
        self._queue: deque[_Request] = deque()  # the requests to serve, all of one log
        self._paces: dict[tuple[int, int], _Pace] = {}  # of each ground station with requests queued
        self._open: tuple[int, BinaryIO] | None = None  # (id, file) of the log being read

    @property
    def busy(self) -> bool:
        """Data is being sent."""
        return bool(self._queue)

    @property
    def queued(self) -> int:
        """Requests waiting to be served (at most MAX_QUEUED)."""
        return len(self._queue)

    def handle(self, msg) -> bool:
        """Consume a log request addressed to us; False for anything else."""
        kind = msg.get_type()
        if kind not in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_ERASE", "LOG_REQUEST_END"):
            return False
        if msg.target_system not in (0, self.mav.srcSystem) or msg.target_component not in (0, self.mav.srcComponent):
            return False
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "LOG_REQUEST_LIST":
            self._list(msg.start, msg.end, partner)
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(msg.id, msg.ofs, msg.count, partner)
        elif kind == "LOG_ERASE":
            self._erase()
        else:
            self._stop()
        return True

    def next_data(self, partner: tuple[int, int], now_ns: int) -> object | None:
        """The next LOG_DATA of partner's first queued request (the request ends with its last), WAIT while
        partner is past its window and ahead of PACED_BPS at simulation time now_ns, or None."""
        t = next((t for t in self._queue if t.partner == partner), None)
        if t is None:
            return None
        pace = self._paces[partner]
        if pace.window <= 0:
            if pace.counted_ns is not None:
                elapsed = max(now_ns - pace.counted_ns, 0)
                pace.tokens = min(pace.tokens + PACED_BPS * elapsed / NS, PACED_BPS * PACE_BURST_S)
            pace.counted_ns = now_ns
            if pace.tokens <= 0:
                return WAIT
            pace.tokens -= DATA_LEN
        f = self._file(t.log_id)
        f.seek(t.ofs)
        want = min(t.end - t.ofs, DATA_LEN)
        chunk = f.read(want)
        pace.window -= len(chunk)
        if len(chunk) < want or t.ofs + len(chunk) >= t.end:  # done, or the file shrank since the request
            self._queue.remove(t)
            if all(q.partner != partner for q in self._queue):  # all served: its next request opens a window
                del self._paces[partner]
        return self._data_msg(t, chunk) if chunk else self.next_data(partner, now_ns)

    # --- requests ---

    def _scan(self) -> list[Path]:
        directory = self.log_dir()
        if directory is None or not directory.is_dir():
            return []
        return sorted(p for p in directory.glob("*.mcap") if p.is_file())

    def _list(self, start: int, end: int, partner) -> None:
        self._stop()
        self._files = self._scan()
        n = len(self._files)
        if n == 0:
            self.send(self.mav.log_entry_encode(0, 0, 0, 0, 0), *partner)
            return
        for log_id in range(max(start, 1), min(end, n) + 1):
            try:
                st = self._files[log_id - 1].stat()
            except FileNotFoundError:  # deleted since the snapshot: listed as empty
                mtime = size = 0
            else:
                mtime, size = int(st.st_mtime), st.st_size
            self.send(self.mav.log_entry_encode(log_id, n, n, mtime & 0xFFFFFFFF, min(size, 0xFFFFFFFF)), *partner)

    def _request_data(self, log_id: int, ofs: int, count: int, partner) -> None:
        if self._files is None:
            self._files = self._scan()
        if not 1 <= log_id <= len(self._files):
            self._clear_queue()
            return
        try:
            f = self._file(log_id)
        except FileNotFoundError:
            return
        size = os.fstat(f.fileno()).st_size
        end = size if count == TO_THE_END else min(size, ofs + count)
        t = _Request(partner, log_id, ofs, end)
        if ofs >= size:
            self.send(self._data_msg(t, b""), *partner)  # end of log
        elif end > ofs and t not in self._queue and len(self._queue) < MAX_QUEUED:
            self._queue.append(t)
            self._paces.setdefault(partner, _Pace())
            self.bulk(("log", partner), lambda now_ns: self.next_data(partner, now_ns))

    def _erase(self) -> None:
        refusal = self.erase_refusal()
        if refusal is not None:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"Log erase refused: {refusal}")
            return
        self._stop()
        for path in self._scan():
            path.unlink(missing_ok=True)
        self._files = []

    def _clear_queue(self) -> None:
        self._queue.clear()
        self._paces.clear()

    def _stop(self) -> None:
        self._clear_queue()
        if self._open is not None:
            self._open[1].close()
            self._open = None

    # --- helpers ---

    def _file(self, log_id: int) -> BinaryIO:
        """The log's file, kept open between the requests of one download (another log's clears the queue)."""
        if self._open is None or self._open[0] != log_id:
            self._stop()
            self._open = (log_id, open(self._files[log_id - 1], "rb"))
        return self._open[1]

    def _data_msg(self, t: _Request, chunk: bytes):
        msg = self.mav.log_data_encode(t.log_id, t.ofs, len(chunk), chunk.ljust(DATA_LEN, b"\0"))
        t.ofs += len(chunk)
        return msg
