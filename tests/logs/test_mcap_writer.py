"""logs/mcap_writer.py judged by the mcap library's readers: the seeking reader finds every message through
the summary's statistics and chunk indexes, the message indexes point at the right records, the streaming
reader checks every CRC, a time-based flush puts the messages on disk while the file is still open, and the
library's own Writer given the same input reads back the same."""

import io
import struct
import zlib

import numpy as np
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Schema, SummaryOffset
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import Writer

from logs.mcap_writer import MAGIC, McapWriter

TOPICS = ("/truth/state", "/sensors/imu", "/status")


def write_sample(writer, seed: int = 0) -> list[tuple[str, int, bytes, int, int]]:
    """Two schemas, three channels (and one never used), 2 s of log time at 100, 100 and ~3 Hz with random
    payloads of 0..400 bytes, one message logged late (out of log-time order), two metadata records.
    Returns (topic, log_time ns, data, publish_time ns, sequence) of every message in writing order."""
    rng = np.random.default_rng(seed)
    writer.start(profile="x-quadstack", library="quadstack-test")
    state = writer.register_schema("quadstack.TruthState", "jsonschema", b'{"type": "object"}')
    imu = writer.register_schema("quadstack.Imu", "jsonschema", b'{"type": "object", "title": "imu"}')
    channels = {TOPICS[0]: writer.register_channel(TOPICS[0], "json", state, {"frame": "K_E"}),
                TOPICS[1]: writer.register_channel(TOPICS[1], "json", imu),
                TOPICS[2]: writer.register_channel(TOPICS[2], "json", 0)}
    writer.register_channel("/never/used", "json", imu)
    writer.add_metadata("run", {"seed": str(seed), "vehicle": "1"})
    messages = []
    for step in range(200):
        t = 1_000_000_000 + step * 10_000_000
        batch = [(TOPICS[0], t), (TOPICS[1], t)] + [(TOPICS[2], t)] * (step % 30 == 0)
        if step == 150:
            batch.append((TOPICS[2], t - 900_000_000))
            writer.add_metadata("params", {"BS_POS_A1": "1.0"})
        for topic, log_time in batch:
            messages.append((topic, log_time, rng.bytes(int(rng.integers(0, 400))), log_time + 1, len(messages)))
            writer.add_message(channels[topic], *messages[-1][1:])
    writer.finish()
    return messages


def read_all(reader, **query) -> list[tuple[str, int, bytes, int, int]]:
    return [(c.topic, m.log_time, m.data, m.publish_time, m.sequence) for _, c, m in reader.iter_messages(**query)]


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "sample.mcap"
    messages = write_sample(McapWriter(path, chunk_size=8192))
    return path, messages


def test_seeking_reader_summary_and_messages(sample):
    path, messages = sample
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == "x-quadstack" and reader.get_header().library == "quadstack-test"
        summary = reader.get_summary()
        stats = summary.statistics
        assert stats.message_count == len(messages)
        assert {summary.channels[cid].topic: n for cid, n in stats.channel_message_counts.items()} == {
            topic: sum(m[0] == topic for m in messages) for topic in TOPICS}
        assert stats.message_start_time == min(m[1] for m in messages) == 1_000_000_000
        assert stats.message_end_time == max(m[1] for m in messages)
        assert (stats.schema_count, stats.channel_count, stats.metadata_count) == (2, 4, 2)
        assert stats.chunk_count == len(summary.chunk_indexes) > 10
        assert [c.topic for c in summary.channels.values()] == [*TOPICS, "/never/used"]
        assert summary.channels[1].metadata == {"frame": "K_E"} and summary.channels[3].schema_id == 0
        assert summary.schemas[2].data == b'{"type": "object", "title": "imu"}'
        in_order = sorted(messages, key=lambda m: m[1])  # stable: ties stay in writing order
        assert read_all(reader) == in_order
        assert read_all(reader, reverse=True) == in_order[::-1]
        t0, t1 = 1_400_000_000, 1_700_000_000
        for topics in ([TOPICS[1]], [TOPICS[0], TOPICS[2]]):
            assert read_all(reader, topics=topics, starting_at=t0, ending_before=t1) == sorted(
                (m for m in messages if m[0] in topics and t0 <= m[1] < t1), key=lambda m: m[1])
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [
            ("run", {"seed": "0", "vehicle": "1"}), ("params", {"BS_POS_A1": "1.0"})]


def test_message_indexes_point_at_their_messages(sample):
    """Each chunk index's Message Index records follow its chunk back to back, and list exactly the chunk's
    messages: (log_time, offset in the uncompressed records) of each, per channel."""
    path, _ = sample
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    for index in summary.chunk_indexes:
        start = index.chunk_start_offset
        assert data[start] == 0x06 and struct.unpack_from("<Q", data, start + 1)[0] == index.chunk_length - 9
        chunk = Chunk.read(ReadDataStream(io.BytesIO(data[start + 9:start + index.chunk_length])))
        assert (chunk.message_start_time, chunk.message_end_time) == (index.message_start_time,
                                                                      index.message_end_time)
        assert (len(chunk.data), chunk.uncompressed_size) == (index.compressed_size, index.uncompressed_size)
        assert chunk.compression == index.compression == "zstd"
        records = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        in_chunk, p = {}, 0
        while p < len(records):
            opcode, length = struct.unpack_from("<BQ", records, p)
            if opcode == 0x05:
                channel_id, _, log_time = struct.unpack_from("<HIQ", records, p + 9)
                in_chunk[p] = (channel_id, log_time)
            p += 9 + length
        indexed, end = {}, start + index.chunk_length
        for channel_id, offset in sorted(index.message_index_offsets.items(), key=lambda kv: kv[1]):
            assert offset == end
            end += 9 + struct.unpack_from("<Q", data, offset + 1)[0]
            record = next(StreamReader(io.BytesIO(data[offset:end]), skip_magic=True).records)
            assert isinstance(record, MessageIndex) and record.channel_id == channel_id
            indexed.update((o, (channel_id, t)) for t, o in record.records)
        assert end == start + index.chunk_length + index.message_index_length
        assert indexed == in_chunk
        assert index.message_start_time == min(t for _, t in in_chunk.values())
        assert index.message_end_time == max(t for _, t in in_chunk.values())


def test_every_chunk_describes_its_own_channels(sample):
    """Schema before Channel before the channel's first message, inside every chunk (so a file cut short
    recovers from any chunk); the summary repeats them all."""
    path, _ = sample
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    for chunk in chunks:
        schemas, channels = set(), {}
        for record in breakup_chunk(chunk, validate_crc=True):
            if isinstance(record, Schema):
                schemas.add(record.id)
            elif isinstance(record, Channel):
                assert record.schema_id == 0 or record.schema_id in schemas
                channels[record.id] = record
            else:
                assert record.channel_id in channels


def test_stream_reader_checks_every_crc(sample):
    """The streaming reader with validate_crcs reads the whole file: chunk CRCs and the data section's CRC
    (which must be non-zero to be checked). A flipped bit in a Message Index fails the data section's CRC;
    the summary CRC (which mcap's reader does not check) covers the summary and the footer's offsets."""
    path, messages = sample
    data = path.read_bytes()
    records = list(StreamReader(io.BytesIO(data), validate_crcs=True).records)
    assert sum(isinstance(r, Message) for r in records) == len(messages)
    assert read_all(NonSeekingReader(io.BytesIO(data), validate_crcs=True)) == sorted(messages, key=lambda m: m[1])
    footer = records[-1]
    assert isinstance(footer, Footer) and data.endswith(MAGIC)
    data_end_offset = footer.summary_start - (9 + 4)  # Data End is the data section's last record
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    assert data[data_end_offset] == 0x0F
    assert data_end.data_section_crc == zlib.crc32(data[:data_end_offset]) != 0
    footer_offset = len(data) - len(MAGIC) - (9 + 8 + 8 + 4)
    assert footer.summary_crc == zlib.crc32(data[footer.summary_start:footer_offset + 9 + 8 + 8])
    offsets = [r for r in records if isinstance(r, SummaryOffset)]
    assert [o.group_opcode for o in offsets] == [0x03, 0x04, 0x0B, 0x08, 0x0D]
    assert offsets[0].group_start == footer.summary_start
    assert offsets[-1].group_start + offsets[-1].group_length == footer.summary_offset_start
    for o in offsets:
        p = o.group_start
        while p < o.group_start + o.group_length:
            assert data[p] == o.group_opcode
            p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
        assert p == o.group_start + o.group_length

    bad = bytearray(data)
    bad[_first_message_index(data) + 9 + 2 + 4] ^= 0x01  # a log_time in the first Message Index
    with pytest.raises(CRCValidationError):
        list(StreamReader(io.BytesIO(bytes(bad)), validate_crcs=True).records)


def test_uncompressed_chunks_are_checked_too():
    out = io.BytesIO()
    messages = write_sample(McapWriter(out, chunk_size=4096, compression="none"))
    data = out.getvalue()
    assert not out.closed  # a stream handed in is the caller's to close
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    assert {c.compression for c in reader.get_summary().chunk_indexes} == {""}
    assert read_all(reader) == sorted(messages, key=lambda m: m[1])
    bad = bytearray(data)
    payload = next(m[2] for m in messages if len(m[2]) > 16)
    bad[data.index(payload)] ^= 0x01  # a byte of a payload inside an uncompressed chunk
    with pytest.raises(CRCValidationError):
        read_all(make_reader(io.BytesIO(bytes(bad)), validate_crcs=True))


def test_same_content_as_the_library_writer():
    ours, theirs = io.BytesIO(), io.BytesIO()
    messages = write_sample(McapWriter(ours, chunk_size=8192))
    assert write_sample(Writer(theirs, chunk_size=8192)) == messages
    a, b = (make_reader(io.BytesIO(s.getvalue()), validate_crcs=True) for s in (ours, theirs))
    assert read_all(a) == read_all(b)
    sa, sb = a.get_summary(), b.get_summary()
    fields = ("message_count", "channel_message_counts", "message_start_time", "message_end_time", "schema_count",
              "channel_count", "metadata_count")
    assert [getattr(sa.statistics, f) for f in fields] == [getattr(sb.statistics, f) for f in fields]
    assert sa.channels == sb.channels and sa.schemas == sb.schemas
    assert list(a.iter_metadata()) == list(b.iter_metadata())


def test_an_empty_log_is_valid():
    out = io.BytesIO()
    writer = McapWriter(out)
    writer.start()
    writer.register_channel("/status", "json", 0)
    writer.finish()
    reader = make_reader(io.BytesIO(out.getvalue()), validate_crcs=True)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 0 and summary.chunk_indexes == []
    assert summary.statistics.message_start_time == summary.statistics.message_end_time == 0
    assert [c.topic for c in summary.channels.values()] == ["/status"]
    assert read_all(reader) == []
    with pytest.raises(ValueError):
        McapWriter(io.BytesIO(), compression="lz4")


def test_time_based_flush_puts_each_message_on_disk(tmp_path):
    """With flush_interval_s = 1 and the clock 1.1 s further on at each message, each message finishes a
    chunk of its own and is in the file (flushed, readable by another reader) before finish()."""
    now = [0.0]
    path = tmp_path / "slow.mcap"
    writer = McapWriter(path, flush_interval_s=1.0, clock=lambda: now[0])
    writer.start()
    channel = writer.register_channel("/status", "json", 0)
    writer.add_message(channel, 5, b"not yet", 5)
    assert _messages_on_disk(path) == []  # neither 1 MiB nor 1 s: still in memory
    writer.flush()
    assert _messages_on_disk(path) == [b"not yet"]
    for i in range(5):
        now[0] += 1.1
        writer.add_message(channel, 10 + i, b"message %d" % i, 10 + i)
        assert _messages_on_disk(path) == [b"not yet"] + [b"message %d" % k for k in range(i + 1)]
    now[0] += 0.5
    writer.add_message(channel, 20, b"within the second", 20)
    assert len(_messages_on_disk(path)) == 6
    writer.finish()
    with open(path, "rb") as f:
        indexes = make_reader(f).get_summary().chunk_indexes
    assert [(c.message_start_time, c.message_end_time) for c in indexes] == [
        (5, 5), (10, 10), (11, 11), (12, 12), (13, 13), (14, 14), (20, 20)]


def test_size_based_flush():
    out = io.BytesIO()
    writer = McapWriter(out, chunk_size=1000, flush_interval_s=1e9)
    writer.start()
    channel = writer.register_channel("/imu", "json", 0)
    for i in range(100):
        writer.add_message(channel, i, bytes(100), i)  # 131 bytes a Message record
    writer.finish()
    indexes = make_reader(io.BytesIO(out.getvalue())).get_summary().chunk_indexes
    assert len(indexes) > 10 and sum(c.message_end_time - c.message_start_time + 1 for c in indexes) == 100
    assert all(1000 < c.uncompressed_size <= 1000 + 131 for c in indexes[:-1])  # finished by the message past 1000


def _messages_on_disk(path) -> list[bytes]:
    """The message payloads an independent reader finds in the (unfinished) file."""
    found = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    found.append(record.data)
        except EndOfFile:  # the file ends where the writer's last flush left it
            pass
    return found


def _first_message_index(data: bytes) -> int:
    """Offset of the first Message Index record (after the first chunk)."""
    p = len(MAGIC)
    while data[p] != 0x07:
        p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
    return p
