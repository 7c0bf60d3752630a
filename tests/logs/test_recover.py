"""logs/recover.py: a flight log cut short anywhere (every 97 bytes through a file of many chunks) recovers
to a complete file that mcap's seeking reader opens, with exactly the messages of the chunks that were
complete before the cut; a chunk failing its CRC is dropped without losing the chunks after it; and a log
whose writer was really killed (SIGKILL) keeps every message older than its last flush interval, intact."""

import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from logs.mcap_writer import MAGIC, McapWriter
from logs.recover import NothingToSalvage, recover

ROOT = Path(__file__).resolve().parents[2]


def write_log(path: Path, compression: str = "zstd") -> None:
    """Three channels for 3 s of log time (100, 100, 10 Hz) in ~2 KiB chunks, random payloads, metadata at
    the start and half way."""
    rng = np.random.default_rng(7)
    writer = McapWriter(path, chunk_size=2048, compression=compression)
    writer.start(profile="x-quadstack")
    schema = writer.register_schema("quadstack.Imu", "jsonschema", b'{"type": "object"}')
    imu = writer.register_channel("/sensors/imu", "json", schema, {"frame": "K_s"})
    truth = writer.register_channel("/truth/state", "json", schema)
    power = writer.register_channel("/power", "json", 0)
    writer.register_channel("/unused", "json", schema)
    writer.add_metadata("run", {"seed": "7"})
    for step in range(300):
        t = step * 10_000_000
        for channel in (imu, truth) + (power,) * (step % 10 == 0):
            writer.add_message(channel, t, rng.bytes(int(rng.integers(10, 60))), t, step)
        if step == 150:
            writer.add_metadata("params", {"BS_POS_A1": "1.0"})
    writer.finish()


def messages(path: Path) -> list[tuple[str, int, bytes, int, int]]:
    """(topic, log_time, data, publish_time, sequence) in file order, through the summary's index."""
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data, m.publish_time, m.sequence)
                for _, c, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)]


def chunk_messages(path: Path) -> list[tuple[int, int, list[tuple[str, int, bytes, int, int]]]]:
    """(start offset, end offset, messages) of each chunk of a complete file."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {cid: c.topic for cid, c in summary.channels.items()}
    out = []
    with open(path, "rb") as f:
        for index in summary.chunk_indexes:
            f.seek(index.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            assert isinstance(chunk, Chunk)
            out.append((index.chunk_start_offset, index.chunk_start_offset + index.chunk_length,
                        [(topics[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                         for m in breakup_chunk(chunk) if isinstance(m, Message)]))
    return out


def record_ends(data: bytes) -> list[int]:
    """File offsets where the magic and each record of a complete file end (the trailing magic last)."""
    ends, p = [len(MAGIC)], len(MAGIC)
    while p < len(data) - len(MAGIC):
        p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
        ends.append(p)
    return ends + [len(data)]


def test_every_cut_recovers_the_complete_chunks_before_it(tmp_path):
    full = tmp_path / "full.mcap"
    write_log(full)
    data = full.read_bytes()
    chunks = chunk_messages(full)
    ends = record_ends(data)
    with open(full, "rb") as f:
        metadata = [(m.offset + m.length, m.name) for m in make_reader(f).get_summary().metadata_indexes]
    assert len(chunks) > 15 and len(data) > 97 * 100
    cut_file, out = tmp_path / "cut.mcap", tmp_path / "recovered.mcap"
    for cut in [*range(0, len(data), 97), len(data) - 1, len(data)]:
        cut_file.write_bytes(data[:cut])
        kept = [m for _, end, ms in chunks if end <= cut for m in ms]
        if not kept:  # cut inside the first chunk (cuts grow: no file has been written yet)
            with pytest.raises(NothingToSalvage, match="nothing to salvage"):
                recover(cut_file, out)
            assert not out.exists() and not list(tmp_path.glob("*.partial")), cut
            continue
        report = recover(cut_file, out)
        assert messages(out) == kept, cut
        assert report.messages == len(kept)
        assert report.chunks_kept == sum(end <= cut for _, end, _ in chunks)
        assert report.chunks_dropped == report.messages_orphaned == 0
        assert report.bytes_total == cut
        assert report.bytes_read == max((e for e in ends if e <= cut), default=0), cut
        assert report.last_log_time_ns == max(m[1] for m in kept)
        with open(out, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            assert summary.statistics.message_count == len(kept)
            assert [m.name for m in reader.iter_metadata()] == [name for end, name in metadata if end <= cut]
            if cut >= ends[1]:  # the Header survived
                assert reader.get_header().profile == "x-quadstack"


def test_a_complete_file_comes_through_unchanged(tmp_path):
    full, out = tmp_path / "full.mcap", tmp_path / "again.mcap"
    write_log(full)
    report = recover(full, out)
    assert report.bytes_read == report.bytes_total == full.stat().st_size
    assert messages(out) == messages(full) and report.messages == len(messages(full))
    with open(full, "rb") as a, open(out, "rb") as b:
        ra, rb = make_reader(a), make_reader(b)
        sa, sb = ra.get_summary(), rb.get_summary()
        assert sorted((c.topic, c.metadata) for c in sa.channels.values()) == sorted(
            (c.topic, c.metadata) for c in sb.channels.values())
        assert list(ra.iter_metadata()) == list(rb.iter_metadata())
        assert ra.get_header() == rb.get_header()
    with pytest.raises(ValueError):
        recover(full, full)


def test_a_chunk_failing_its_crc_is_dropped_and_the_rest_kept(tmp_path):
    """Uncompressed, so the flipped byte reaches the CRC check: the first chunk (which also first defined
    the channels) is dropped, every later chunk still recovers since each carries its own channels."""
    full, bad, out = tmp_path / "full.mcap", tmp_path / "bad.mcap", tmp_path / "recovered.mcap"
    write_log(full, compression="none")
    chunks = chunk_messages(full)
    data = bytearray(full.read_bytes())
    start, end, first = chunks[0]
    data[end - 5] ^= 0x01  # in the last message of the first chunk
    bad.write_bytes(bytes(data[:-300]))  # and no footer
    report = recover(bad, out)
    kept = [m for s, e, ms in chunks[1:] if e <= len(data) - 300 for m in ms]
    assert report.chunks_dropped == 1 and report.chunks_kept == len(chunks) - 1
    assert messages(out) == kept and report.messages == len(kept) == sum(len(ms) for *_, ms in chunks) - len(first)


def test_not_an_mcap_file(tmp_path):
    src = tmp_path / "x.mcap"
    src.write_bytes(b"PK\x03\x04 not a log")
    with pytest.raises(ValueError):
        recover(src, tmp_path / "y.mcap")


CHILD = """
import sys, time
from logs.mcap_writer import McapWriter
writer = McapWriter(sys.argv[1], flush_interval_s=0.2)
writer.start()
channel = writer.register_channel("/seq", "json", 0)
seq = 0
while True:
    writer.add_message(channel, seq * 1000, b"%d " % seq + bytes(seq % 200), seq * 1000, seq)
    if seq % 100 == 0:
        print(seq, time.monotonic(), flush=True)
        time.sleep(0.01)
    seq += 1
"""


@pytest.mark.e2e
def test_a_log_killed_with_sigkill(tmp_path):
    """The writer logs ~10k messages/s (each payload starts with its own sequence number) and reports on a
    pipe which it has added when; killed 1.5 s in, its log recovers with every message it had added 0.5 s
    before the kill, no gap, every payload intact."""
    path, out = tmp_path / "killed.mcap", tmp_path / "recovered.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        child.stdout.readline()  # up and logging
        time.sleep(1.5)
        killed_at = time.monotonic()
        child.send_signal(signal.SIGKILL)
        assert child.wait(timeout=10) == -signal.SIGKILL
        reported = [(int(seq), float(t)) for seq, t in (line.split() for line in child.stdout.read().splitlines())]
    finally:
        child.kill()
        child.stdout.close()
    assert not path.read_bytes().endswith(MAGIC)  # really unfinished
    report = recover(path, out)
    settled = max(seq for seq, t in reported if t <= killed_at - 0.5)
    got = messages(out)
    assert report.messages == len(got) > settled > 1000 and report.chunks_dropped == 0
    assert [m[4] for m in got] == list(range(len(got)))
    assert all(m[2] == b"%d " % m[4] + bytes(m[4] % 200) and m[1] == m[4] * 1000 for m in got)
    assert report.last_log_time_ns == got[-1][1] and report.bytes_read <= report.bytes_total
