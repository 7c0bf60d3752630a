"""The ground side of the log download: against the real vehicle side (flightstack/mavlink/log_protocol.py)
joined in memory, losing 10 % of the packets each way, then over the ground link's UDP socket to a SITL vehicle."""

import io
import math
import time
from collections import deque

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.links import Link as VehicleLink
from flightstack.mavlink.log_protocol import DATA_LEN, LogProtocol
from groundstation.link import GroundLink
from groundstation.log_client import DATA_TIMEOUT_S, LIST_TIMEOUT_S, MAX_RETRIES, LogClient, LogEntry
from quadstack.bench.harness import free_base_port
from quadstack.sitl import Sitl

STEP_S = 0.01  # one control period of the vehicle; the ground's clock follows it



class Link:
    """One direction of an in-memory datagram channel that drops each packet with probability loss."""

    def __init__(self, rng: np.random.Generator, loss: float):
        self.rng, self.loss, self.packets = rng, loss, deque()

    def put(self, packet: bytes) -> None:
        if self.rng.random() >= self.loss:
            self.packets.append(packet)

    def take(self, parser: M.MAVLink) -> list:
        messages = []
        while self.packets:
            messages += parser.parse_buffer(self.packets.popleft()) or []
        return messages


class Bench:
    """The client (system 255) and the vehicle's protocol (system 1) on its own link (the budget and pacing of
    flightstack/mavlink/links.py) in memory. A step is one control period: the vehicle handles what reached it
    and its link sends what is due, then the client handles what reached it and ticks. A lost packet is one
    datagram, several messages."""

    def __init__(self, log_dir, loss: float = 0.0, seed: int = 1):
        rng = np.random.default_rng(seed)
        self.up, self.down = Link(rng, loss), Link(rng, loss)
        self.vehicle_mav, self.gcs_mav = M.MAVLink(None, 1, 1), M.MAVLink(None, 255, 190)
        self._at_vehicle, self._at_gcs = M.MAVLink(None), M.MAVLink(None)
        self.vehicle_link = VehicleLink(("127.0.0.1", 1), 1, 1, {})
        self.vehicle = LogProtocol(self.vehicle_mav, lambda msg, *_: self.vehicle_link.queue(msg), lambda: log_dir,
                                   bulk=self.vehicle_link.add_bulk)
        self.client = LogClient(self.gcs_mav, lambda msg: self.up.put(msg.pack(self.gcs_mav)), 1)
        self.t = 0.0
        self.results: list = []
        self.progress: list[float] = []

    def done(self, *result) -> None:
        self.results.append(result)

    def step(self) -> None:
        for msg in self.up.take(self._at_vehicle):
            self.vehicle.handle(msg)
        self.t += STEP_S
        for datagram in self.vehicle_link.tick(round(self.t / STEP_S) * 10_000_000, lambda mid: None):
            self.down.put(datagram)
        for msg in self.down.take(self._at_gcs):
            self.client.handle(msg, self.t)
        self.client.tick(self.t)
        self.progress.append(self.client.progress)

    def run_until_done(self, max_s: float = 120.0) -> float:
        """Step until the operation ends; the simulated seconds it took."""
        start = self.t
        while self.client.busy and self.t - start < max_s:
            self.step()
        assert not self.client.busy
        return self.t - start

    def list(self) -> list[LogEntry]:
        self.client.list(self.t, self.done)
        self.run_until_done()
        ok, _, entries = self.results[-1]
        assert ok
        return entries


def write_logs(log_dir, sizes: list[int], seed: int = 2) -> list[bytes]:
    """Logs 000.mcap, 001.mcap, ... of random bytes, of the sizes given."""
    rng = np.random.default_rng(seed)
    log_dir.mkdir(exist_ok=True)
    contents = [rng.integers(0, 256, n, dtype=np.uint8).tobytes() for n in sizes]
    for k, content in enumerate(contents):
        (log_dir / f"{k:03d}.mcap").write_bytes(content)
    return contents


def assert_monotone_to_one(progress: list[float]) -> None:
    assert all(b >= a for a, b in zip(progress, progress[1:])) and progress[-1] == 1.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_list_through_loss(tmp_path, seed):
    """30 logs listed through 10 % loss each way: every entry, with its size, re-requesting what was lost."""
    sizes = [17 * k + 1 for k in range(30)]
    write_logs(tmp_path / "logs", sizes)
    bench = Bench(tmp_path / "logs", loss=0.1, seed=seed)
    entries = bench.list()
    assert [(e.id, e.size) for e in entries] == [(k + 1, n) for k, n in enumerate(sizes)]
    assert bench.client.entries == entries and bench.results[-1][1] == "30 logs"
    assert_monotone_to_one(bench.progress)


def test_list_without_logs(tmp_path):
    bench = Bench(None)
    assert bench.list() == [] and bench.results == [(True, "no logs", [])]


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_download_through_loss_is_the_file(tmp_path, seed):
    """Odd sizes through 10 % loss each way: the bytes equal the file's, progress rises to 1.0, never falls."""
    sizes = [1, 90, 181, 100_003, 300_007]
    contents = write_logs(tmp_path / "logs", sizes)
    bench = Bench(tmp_path / "logs", loss=0.1, seed=seed)
    entries = bench.list()
    for entry, content in zip(entries, contents):
        bench.progress.clear()
        data = bytearray(b"stale")
        bench.client.download(entry.id, entry.size, bench.t, bench.done, data)
        bench.run_until_done()
        assert bench.results[-1] == (True, f"log {entry.id}: {entry.size} bytes")
        assert bytes(data) == content
        assert_monotone_to_one(bench.progress)


def test_download_into_a_file(tmp_path):
    """A binary file as the destination, written at each offset, through loss."""
    (content,) = write_logs(tmp_path / "logs", [54_321])
    bench = Bench(tmp_path / "logs", loss=0.1)
    out = io.BytesIO()
    bench.client.download(1, len(content), bench.t, bench.done, out)
    bench.run_until_done()
    assert bench.results == [(True, "log 1: 54321 bytes")] and out.getvalue() == content


def test_one_mebibyte_speed(tmp_path, capsys):
    """1 MiB at the link's budget: about 3.2 s of vehicle time without loss (the budget alone, 400 kB/s of which
    LOG_DATA's 90 of 109 bytes are log, is 3.2 s), under 7 s with 10 % of the datagrams lost each way
    (measured 4.4 s)."""
    (content,) = write_logs(tmp_path / "logs", [1 << 20])
    times = {}
    for loss in (0.0, 0.1):
        bench = Bench(tmp_path / "logs", loss=loss)
        data = bytearray()
        wall = time.perf_counter()
        bench.client.download(1, len(content), bench.t, bench.done, data)
        times[loss] = bench.run_until_done()
        wall = time.perf_counter() - wall
        assert bytes(data) == content
        with capsys.disabled():
            print(f"\n1 MiB, {loss:.0%} loss: {times[loss]:.2f} s vehicle time, {len(content) / times[loss]:,.0f} B/s"
                  f" ({wall:.2f} s wall in memory)")
    assert times[0.0] < 3.3 and times[0.1] < 7.0


def test_a_log_shorter_than_listed(tmp_path):
    """The listed size may be approximate: a log that ends sooner is downloaded to its end, the bytearray cut."""
    (content,) = write_logs(tmp_path / "logs", [1000])
    bench = Bench(tmp_path / "logs")
    data = bytearray()
    bench.client.download(1, 5000, bench.t, bench.done, data)
    bench.run_until_done()
    assert bench.results == [(True, "log 1: 1000 bytes")] and bytes(data) == content


def test_cancel_ends_the_transfer(tmp_path):
    """cancel() sends LOG_REQUEST_END: the vehicle stops; done says cancelled; late data is ignored."""
    write_logs(tmp_path / "logs", [200_000])
    bench = Bench(tmp_path / "logs")
    data = bytearray()
    bench.client.download(1, 200_000, bench.t, bench.done, data)
    for _ in range(5):
        bench.step()
    progress = bench.client.progress
    bench.client.cancel()
    bench.step()
    assert not bench.vehicle.busy and bench.results == [(False, "cancelled")]
    assert bench.client.status == "cancelled" and bench.client.progress == progress


def test_silent_vehicle_times_out(tmp_path):
    """No vehicle: the list is re-sent every LIST_TIMEOUT_S, the data request every DATA_TIMEOUT_S, MAX_RETRIES
    times, then the operation fails (a download with LOG_REQUEST_END)."""
    sent = []
    client = LogClient(M.MAVLink(None, 255, 190), sent.append, 1)
    results = []
    client.list(0.0, lambda *r: results.append(r))
    t = 0.0
    while client.busy:
        t += STEP_S
        client.tick(t)
    assert [m.get_type() for m in sent] == ["LOG_REQUEST_LIST"] * (MAX_RETRIES + 1)
    assert t == pytest.approx((MAX_RETRIES + 1) * LIST_TIMEOUT_S, abs=(MAX_RETRIES + 1) * STEP_S)
    assert results[0][0] is False and "timed out" in results[0][1]
    sent.clear()
    client.download(3, 10_000, t, lambda *r: results.append(r), bytearray())
    start = t
    while client.busy:
        t += STEP_S
        client.tick(t)
    assert [m.get_type() for m in sent] == ["LOG_REQUEST_DATA"] * (MAX_RETRIES + 1) + ["LOG_REQUEST_END"]
    assert t - start == pytest.approx((MAX_RETRIES + 1) * DATA_TIMEOUT_S, abs=(MAX_RETRIES + 1) * STEP_S)
    assert results[1][0] is False
    # the sweep asks for the window, then (nothing arrived) for the missing run from the first bin again
    assert [(m.id, m.ofs, m.count) for m in sent[:2]] == [(3, 0, 10_000), (3, 0, 10_000)]


def test_one_operation_at_a_time_and_erase(tmp_path):
    """A second operation is refused as busy; erase() deletes every log and the next list is empty."""
    write_logs(tmp_path / "logs", [5000, 6000])
    bench = Bench(tmp_path / "logs")
    bench.client.download(1, 5000, bench.t, bench.done, bytearray())
    bench.client.list(bench.t, bench.done)
    assert bench.results == [(False, "busy", [])]
    bench.run_until_done()
    bench.client.erase()
    bench.step()
    assert list((tmp_path / "logs").iterdir()) == [] and bench.list() == []


def test_empty_log(tmp_path):
    write_logs(tmp_path / "logs", [0])
    bench = Bench(tmp_path / "logs")
    (entry,) = bench.list()
    data = bytearray(b"x")
    bench.client.download(entry.id, entry.size, bench.t, bench.done, data)
    assert not bench.client.busy and bench.results[-1] == (True, "log 1 is empty") and data == b""


def test_over_udp_from_a_sitl_vehicle(tmp_path):
    """The ground link's log client and a SITL vehicle's endpoint with a log directory, over loopback UDP:
    the list and a 200 kB download, with telemetry flowing alongside."""
    contents = write_logs(tmp_path / "logs", [200_001, 777])
    link = GroundLink(("127.0.0.1", 0))
    sitl = Sitl(1, speed=0.0, gcs=[f"udp:127.0.0.1:{link.address[1]}"], base_port=free_base_port(1), data_dir=tmp_path)
    sitl.vehicles[0].endpoint.log_dir = tmp_path / "logs"
    t = 0.0
    try:
        def run_until(condition, max_s: float = 30.0):
            nonlocal t
            start = t
            while not condition() and t - start < max_s:
                sitl.step()
                t += STEP_S
                link.poll(t)
            return t - start

        run_until(lambda: 1 in link.vehicles)
        logs, results = link.vehicles[1].logs, []
        logs.list(t, lambda *r: results.append(r))
        run_until(lambda: not logs.busy)
        assert results[0][0] and [e.size for e in logs.entries] == [200_001, 777]
        received_before = link.vehicles[1].state.received
        data = bytearray()
        logs.download(1, 200_001, t, lambda *r: results.append(r), data)
        took = run_until(lambda: not logs.busy)
        assert results[1][0] and bytes(data) == contents[0]
        assert took < math.ceil(200_001 / DATA_LEN) / 40 * STEP_S * 1.5
        telemetry = link.vehicles[1].state.received - received_before - math.ceil(200_001 / DATA_LEN)
        assert telemetry > 100 * took  # more than 100 other messages a second kept coming during the download
    finally:
        sitl.close()
        link.close()
