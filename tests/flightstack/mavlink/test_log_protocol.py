"""The vehicle side of the log download protocol, against a ground station scripted here over packed bytes: the
listing and its fields, exact bytes for odd sizes and offsets, the data pulled one LOG_DATA at a time (the link
paces it), erase and end."""

import math
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.links import NS, WAIT
from flightstack.mavlink.log_protocol import (
    DATA_LEN,
    MAX_QUEUED,
    PACE_BURST_S,
    PACED_BPS,
    TO_THE_END,
    WINDOW_BYTES,
    LogProtocol,
)

VEHICLE, GCS = (1, 1), (255, 190)
PULL = 40  # LOG_DATA a test takes from the transfer at once, as a link does within one period's budget
SIZES = {"a.mcap": 1, "b.mcap": 89, "c.mcap": 90, "d.mcap": 91, "e.mcap": 12_345, "f.mcap": 0}
MTIME = 1_700_000_000


class Ground:
    """A scripted ground station: `ask` packs a request as system 255 and hands it to the protocol; what the
    protocol sends is parsed from its bytes into `heard` as (message, target); `pull` takes the data from the
    transfers the protocol started, as the vehicle's link does."""

    def __init__(self, log_dir):
        self.vehicle_mav, self.gcs_mav = M.MAVLink(None, *VEHICLE), M.MAVLink(None, *GCS)
        self._at_vehicle, self._at_gcs = M.MAVLink(None), M.MAVLink(None)
        self.log_dir = log_dir
        self.protocol = LogProtocol(self.vehicle_mav, self._send, lambda: self.log_dir, bulk=self._bulk)
        self.heard: list = []
        self.transfers: dict = {}

    def _bulk(self, key, source) -> None:
        self.transfers[key] = source

    def pull(self, n: int, now_ns: int = 0) -> int:
        """Up to n LOG_DATA from the transfers at simulation time now_ns, in the order they started, until one
        answers WAIT; an ended transfer is forgotten. The LOG_DATA taken."""
        taken = 0
        while n and self.transfers:
            key, source = next(iter(self.transfers.items()))
            msg = source(now_ns)
            if msg is None:
                del self.transfers[key]
                continue
            if msg is WAIT:
                break
            taken += 1
            (parsed,) = self._at_gcs.parse_buffer(msg.pack(self.vehicle_mav))
            self.heard.append((parsed, GCS))
            n -= 1
        return taken

    def _send(self, msg, target_system: int, target_component: int) -> None:
        (parsed,) = self._at_gcs.parse_buffer(msg.pack(self.vehicle_mav))
        self.heard.append((parsed, (target_system, target_component)))

    def ask(self, msg) -> bool:
        (parsed,) = self._at_vehicle.parse_buffer(msg.pack(self.gcs_mav))
        return self.protocol.handle(parsed)

    def take(self) -> list:
        out, self.heard = [m for m, _ in self.heard], []
        return out

    def list(self, start: int = 0, end: int = 0xFFFF) -> list:
        assert self.ask(self.gcs_mav.log_request_list_encode(*VEHICLE, start, end))
        return self.take()

    def data(self, log_id: int, ofs: int, count: int, max_pulls: int = 10_000) -> list:
        """Request, then pull until the transfer is over; the LOG_DATA received."""
        assert self.ask(self.gcs_mav.log_request_data_encode(*VEHICLE, log_id, ofs, count))
        for _ in range(max_pulls):
            if not self.protocol.busy:
                break
            self.pull(PULL)
        return self.take()


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(3)
    contents = {}
    for k, (name, size) in enumerate(SIZES.items()):
        contents[name] = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        path = tmp_path / name
        path.write_bytes(contents[name])
        os.utime(path, (MTIME + k, MTIME + k))
    (tmp_path / "notes.txt").write_text("not a log")
    (tmp_path / "sub.mcap").mkdir()  # a directory, not a log
    return tmp_path, [contents[name] for name in sorted(SIZES)]


def joined(messages) -> bytes:
    """The payload of consecutive LOG_DATA, checked to follow each other."""
    out = b""
    for m in messages:
        assert m.get_type() == "LOG_DATA" and m.ofs == messages[0].ofs + len(out) and m.count <= DATA_LEN
        assert bytes(m.data[m.count:]) == bytes(DATA_LEN - m.count)  # zero padded
        out += bytes(m.data[:m.count])
    return out


def test_no_directory_or_no_logs_is_one_empty_entry(tmp_path):
    """The spec: with no log, LOG_REQUEST_LIST gets one LOG_ENTRY with id 0 and num_logs 0."""
    for log_dir in (None, tmp_path / "missing", tmp_path):
        ground = Ground(log_dir)
        (entry,) = ground.list()
        assert (entry.get_type(), entry.id, entry.num_logs, entry.last_log_num, entry.size) == ("LOG_ENTRY", 0, 0, 0, 0)


def test_list_entries_ids_sizes_times(files):
    """Ids 1..N over the *.mcap files sorted by name; num_logs = last_log_num = N; size and mtime; addressed back
    to the asking ground station. A sub-range gives just those."""
    log_dir, contents = files
    ground = Ground(log_dir)
    entries = ground.list()
    n = len(SIZES)
    assert [e.id for e in entries] == list(range(1, n + 1))
    assert all(e.num_logs == n and e.last_log_num == n for e in entries)
    assert [e.size for e in entries] == [len(c) for c in contents]
    assert [e.time_utc for e in entries] == [MTIME + k for k in range(n)]
    ground.ask(ground.gcs_mav.log_request_list_encode(*VEHICLE, 0, 0xFFFF))
    assert {target for _, target in ground.heard} == {GCS}
    ground.take()
    assert [e.id for e in ground.list(2, 4)] == [2, 3, 4]
    assert [e.id for e in ground.list(5, 100)] == [5, 6]


@pytest.mark.parametrize("ofs,count", [(0, TO_THE_END), (0, 1), (1, 89), (89, 2), (90, 90), (91, 5000), (7, 12_338),
                                       (12_300, TO_THE_END), (12_344, 1), (0, 12_345)])
def test_data_is_the_exact_bytes(files, ofs, count):
    """LOG_DATA from ofs: 90 bytes each, the last shorter, together the file's bytes [ofs, ofs + count)."""
    log_dir, contents = files
    ground = Ground(log_dir)
    ground.list()
    data = ground.data(5, ofs, count)
    expected = contents[4][ofs:] if count == TO_THE_END else contents[4][ofs:ofs + count]
    assert joined(data) == expected
    assert len(data) == math.ceil(len(expected) / DATA_LEN)
    assert all(m.id == 5 for m in data)


def test_every_file_to_the_end(files):
    """Each log, whatever its size (1, 89, 90, 91, 12345 bytes), downloads whole; without a LOG_REQUEST_LIST first
    the directory is read on the first request."""
    log_dir, contents = files
    ground = Ground(log_dir)
    for log_id, content in enumerate(contents, start=1):
        if content:
            assert joined(ground.data(log_id, 0, TO_THE_END)) == content


def test_past_the_end_and_unknown_ids(files):
    """A request at or past the end (or of an empty log) gets one LOG_DATA of count 0; an unknown id, nothing."""
    log_dir, _ = files
    ground = Ground(log_dir)
    ground.list()
    for log_id, ofs in ((5, 12_345), (5, 20_000), (6, 0)):
        (end,) = ground.data(log_id, ofs, TO_THE_END)
        assert (end.id, end.ofs, end.count) == (log_id, ofs, 0)
    for log_id in (0, 7, 999):
        assert ground.data(log_id, 0, TO_THE_END) == []


def test_data_is_a_transfer_pulled_one_log_data_at_a_time(tmp_path):
    """Nothing goes out while the request is handled: it starts one transfer for its ground station, each pull of
    which is one LOG_DATA (the link decides how many per period); a 1 MiB log asked in MAVSDK's chunks (512
    LOG_DATA, within WINDOW_BYTES) is ceil(size / 90) pulls at one instant, never WAIT, then the transfer says
    it is over (None) and the protocol is idle."""
    content = np.random.default_rng(1).integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
    (tmp_path / "big.mcap").write_bytes(content)
    ground = Ground(tmp_path)
    ground.list()
    received = []
    chunk = 512 * DATA_LEN
    assert chunk <= WINDOW_BYTES
    for ofs in range(0, len(content), chunk):
        assert ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 1, ofs, chunk))
        assert ground.take() == [] and list(ground.transfers) == [("log", GCS)]
        source = ground.transfers[("log", GCS)]
        while (msg := source(0)) is not None:
            assert msg is not WAIT
            received.append(ground._at_gcs.parse_buffer(msg.pack(ground.vehicle_mav))[0])
    assert len(received) == math.ceil(len(content) / DATA_LEN)
    assert joined(received) == content and not ground.protocol.busy


def test_past_its_window_a_request_is_paced(tmp_path):
    """A 1 MiB request to the end (MAVProxy's `log download`): its first WINDOW_BYTES at once, then WAIT until
    simulated time passes; from there, period by period, PACED_BPS of log (one period's share, within one
    LOG_DATA), never more than PACE_BURST_S of it after a pause; every byte, in order."""
    content = np.random.default_rng(1).integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
    (tmp_path / "big.mcap").write_bytes(content)
    ground = Ground(tmp_path)
    ground.list()
    assert ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 1, 0, TO_THE_END))
    assert ground.pull(10_000, now_ns=0) == math.ceil(WINDOW_BYTES / DATA_LEN)
    assert ground.pull(10_000, now_ns=0) == 0 and ground.protocol.busy
    period_ns, per_period, now_ns = 10_000_000, [], 0
    while ground.protocol.busy and now_ns < 20 * NS:
        now_ns += period_ns
        per_period.append(ground.pull(10_000, now_ns))
        if len(per_period) == 100:  # a pause of a second saves up PACE_BURST_S at most
            now_ns += NS
            burst = ground.pull(10_000, now_ns)
            assert burst <= PACED_BPS * PACE_BURST_S / DATA_LEN + 1
    share = PACED_BPS * period_ns / NS / DATA_LEN  # LOG_DATA per period
    steady = per_period[1:99] + per_period[101:-1]
    assert all(abs(n - share) <= 1 for n in steady), per_period
    seconds = (len(per_period) * period_ns + NS) / NS
    rest = len(content) - WINDOW_BYTES
    assert rest / PACED_BPS <= seconds <= rest / PACED_BPS + 1 + PACE_BURST_S + 0.02
    assert joined(ground.take()) == content


def test_a_window_opens_when_a_ground_station_has_nothing_queued(files):
    """The window is what a ground station may have queued at once: after a paced request to the end is
    served, a request for a gap goes at once; so does MAVSDK's next chunk; 20 gap requests queued together
    (MAVProxy's re-requests), more than a window between them, are paced past their first WINDOW_BYTES, and so
    is a single request longer than a window."""
    log_dir, _ = files
    content = np.random.default_rng(4).integers(0, 256, 300_000, dtype=np.uint8).tobytes()
    (log_dir / "z.mcap").write_bytes(content)
    ground = Ground(log_dir)
    ground.list()
    log_id, window = len(SIZES) + 1, math.ceil(WINDOW_BYTES / DATA_LEN)  # z.mcap sorts last; LOG_DATA
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, log_id, 1000 * DATA_LEN, TO_THE_END))
    now_ns = 0
    while ground.protocol.busy:
        ground.pull(10_000, now_ns)
        now_ns += 10_000_000
    assert joined(ground.take()) == content[1000 * DATA_LEN:]
    for ofs in (0, 100 * DATA_LEN):
        ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, log_id, ofs, 100 * DATA_LEN))
        assert ground.pull(10_000, now_ns) == 100 and not ground.protocol.busy
        assert joined(ground.take()) == content[ofs:ofs + 100 * DATA_LEN]
    gaps = [(k * 100 * DATA_LEN, 60 * DATA_LEN) for k in range(20)]  # 108 000 bytes
    for ofs, count in gaps:
        ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, log_id, ofs, count))
    assert ground.pull(10_000, now_ns) == window and ground.pull(10_000, now_ns) == 0 and ground.protocol.busy
    while ground.protocol.busy:
        now_ns += 10_000_000
        assert ground.pull(10_000, now_ns) <= PACED_BPS * 0.01 / DATA_LEN + 1
    assert [m.ofs for m in ground.take()] == [ofs + k * DATA_LEN for ofs, count in gaps for k in range(count // DATA_LEN)]
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, log_id, 0, 2000 * DATA_LEN))
    assert ground.pull(10_000, now_ns) == window and ground.protocol.busy
    assert joined(ground.take()) == content[:window * DATA_LEN]


def test_requests_queue_in_order_and_end_stops(files):
    """Requests are served in order by one transfer; one already queued is dropped, and so are those
    beyond MAX_QUEUED; a request for another log replaces the queue; LOG_REQUEST_END stops the burst."""
    log_dir, contents = files
    ground = Ground(log_dir)
    ground.list()
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, 0, TO_THE_END))
    ground.pull(PULL)
    assert joined(ground.take()) == contents[4][:PULL * DATA_LEN]
    for ofs, count in ((9000, 200), (100, 10), (100, 10)):
        ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, ofs, count))
    while ground.protocol.busy:
        ground.pull(PULL)
    heard = ground.take()
    rest = math.ceil((len(contents[4]) - PULL * DATA_LEN) / DATA_LEN)
    assert joined(heard[:rest]) == contents[4][PULL * DATA_LEN:]
    assert joined(heard[rest:rest + 3]) == contents[4][9000:9200] and joined(heard[rest + 3:]) == contents[4][100:110]
    for k in range(MAX_QUEUED + 10):
        ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, k * DATA_LEN, 1))
    ground.pull(PULL)
    assert [m.ofs for m in ground.take()] == [k * DATA_LEN for k in range(PULL)]
    ground.pull(PULL)
    assert [m.ofs for m in ground.take()] == [k * DATA_LEN for k in range(PULL, MAX_QUEUED)]
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, 0, TO_THE_END))
    assert joined(ground.data(4, 0, TO_THE_END)) == contents[3]  # log 5's request is gone
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, 0, TO_THE_END))
    ground.pull(PULL)
    ground.take()
    assert ground.ask(ground.gcs_mav.log_request_end_encode(*VEHICLE))
    assert not ground.protocol.busy
    ground.pull(5 * PULL)
    assert ground.take() == []


def test_erase_deletes_the_logs_only(files):
    """LOG_ERASE deletes every *.mcap (ending a transfer), nothing else; the next list is empty."""
    log_dir, _ = files
    ground = Ground(log_dir)
    ground.list()
    ground.ask(ground.gcs_mav.log_request_data_encode(*VEHICLE, 5, 0, TO_THE_END))
    assert ground.ask(ground.gcs_mav.log_erase_encode(*VEHICLE))
    ground.pull(PULL)
    assert ground.take() == [] and not ground.protocol.busy
    assert sorted(p.name for p in log_dir.iterdir()) == ["notes.txt", "sub.mcap"]
    (entry,) = ground.list()
    assert (entry.id, entry.num_logs) == (0, 0)


def test_erase_refused_with_a_reason_deletes_nothing(files):
    """While the owner refuses (the vehicle is armed: its flight log is being written), LOG_ERASE deletes
    nothing and says why in a warning."""
    log_dir, _ = files
    ground = Ground(log_dir)
    said = []
    ground.protocol.erase_refusal = lambda: "armed"
    ground.protocol.statustext = lambda severity, text: said.append((severity, text))
    before = sorted(p.name for p in log_dir.iterdir())
    assert ground.ask(ground.gcs_mav.log_erase_encode(*VEHICLE))
    assert sorted(p.name for p in log_dir.iterdir()) == before
    assert said == [(M.MAV_SEVERITY_WARNING, "Log erase refused: armed")]


def test_requests_for_others_are_not_ours(files):
    """Requests to another system or component are left alone; other messages are not log messages."""
    log_dir, _ = files
    ground = Ground(log_dir)
    assert not ground.ask(ground.gcs_mav.log_request_list_encode(2, 1, 0, 0xFFFF))
    assert not ground.ask(ground.gcs_mav.log_erase_encode(1, 50))
    assert not ground.ask(ground.gcs_mav.heartbeat_encode(6, 8, 0, 0, 4))
    assert ground.take() == [] and all((log_dir / name).exists() for name in SIZES)
    assert ground.ask(ground.gcs_mav.log_request_list_encode(0, 0, 0, 0xFFFF))  # broadcast
