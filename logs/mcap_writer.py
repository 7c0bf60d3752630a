"""A fast MCAP writer (https://mcap.dev/spec) for the flight log: the subset of `mcap.writer.Writer` that
quadstack uses, same method names and argument order, at well under 1 us of framing per message.

Chunked and indexed like the library's output: Chunks (zstd or uncompressed) each followed by one Message
Index per channel, Metadata between chunks, then Data End (with the data section's CRC32), a Summary
(Schema, Channel, Statistics, Chunk Index, Metadata Index groups), Summary Offsets and the Footer (with
the summary CRC32). Unlike the library, every chunk carries the Schema and Channel records of the channels
it holds, ahead of their first message, so any one complete chunk decodes on its own: a file cut short
(SIGKILL) loses only its tail, see logs/recover.py. A chunk is written and the stream flushed when the chunk
exceeds chunk_size bytes or, checked on each message, when flush_interval_s of clock() time has passed
since the last flush; messages added before an idle spell stay in memory until the next message or flush().
Times (log_time, publish_time) are integer ns; ids are 1, 2, ... in registration order.
"""

import struct
import time
import zlib
from pathlib import Path
from typing import BinaryIO, Callable, Literal

import numpy as np
import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX = range(1, 9)
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = range(0x0B, 0x10)

_RECORD = struct.Struct("<BQ")  # opcode, content length
_pack_message = struct.Struct("<BQHIQQ").pack  # record prefix + channel_id, sequence, log_time, publish_time
_MESSAGE_HEAD = 2 + 4 + 8 + 8
MESSAGE_RECORD_HEAD = 1 + 8 + _MESSAGE_HEAD  # bytes of a Message record ahead of its data


def _string(value: str) -> bytes:
    raw = value.encode()
    return struct.pack("<I", len(raw)) + raw


def _string_map(items: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in items.items())
    return struct.pack("<I", len(body)) + body


def _id_map(items: dict[int, int]) -> bytes:
    """Map<uint16, uint64>."""
    return struct.pack(f"<I{'HQ' * len(items)}", 10 * len(items), *(x for kv in items.items() for x in kv))


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD.pack(opcode, len(body)) + body


class McapWriter:
    """Writes one MCAP file to output (a path, replacing any file there, or a binary stream positioned at its
    start; a stream is flushed but not closed). chunk_size in bytes of uncompressed records, flush_interval_s in
    clock() s."""

    def __init__(self, output: str | Path | BinaryIO, chunk_size: int = 1 << 20,
                 compression: Literal["zstd", "none"] = "zstd", flush_interval_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic):
        if compression not in ("zstd", "none"):
            raise ValueError(f"compression must be 'zstd' or 'none', not {compression!r}")
        self._owns_stream = isinstance(output, (str, Path))
        if self._owns_stream:
            # A new file, not the old one truncated: ext4 writes a truncated file's data back when it is
            # closed (auto_da_alloc), 8 ms for a 20 MB log, which the flight's close would wait for.
            Path(output).unlink(missing_ok=True)
        self._stream: BinaryIO = open(output, "wb") if self._owns_stream else output
        self._chunk_size = chunk_size
        self._compression = "zstd" if compression == "zstd" else ""
        # zstd level 1: on flight-log JSON no larger than the library's level 3, and 2-3x faster
        self._compress = zstandard.ZstdCompressor(level=1).compress if compression == "zstd" else bytes
        self._flush_interval_s = flush_interval_s
        self._clock = clock
        self._flush_due = clock() + flush_interval_s  # clock() time of the next time-based flush
        self._offset = 0  # bytes written so far: the file offset of the next record
        self._data_crc = 0  # CRC32 of the data section so far, magic included (as the library's reader checks)
        self._schemas: dict[int, bytes] = {}  # id -> Schema record
        self._channels: dict[int, tuple[bytes, int]] = {}  # id -> (Channel record, schema id)
        self._chunk = bytearray()  # the current chunk's uncompressed records
        self._index: dict[int, list[int]] = {}  # channel id -> [log_time, offset in chunk, ...] this chunk
        self._chunk_schemas: set[int] = set()  # schema ids already in the current chunk
        self._message_counts: dict[int, int] = {}  # channel id -> messages in finished chunks
        self._start_time = self._end_time = 0  # ns, over finished chunks
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []

    def start(self, profile: str = "", library: str = "quadstack") -> None:
        """Write the magic and the Header."""
        self._write(MAGIC + _record(OP_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema; returns its id (1, 2, ...)."""
        schema_id = len(self._schemas) + 1
        self._schemas[schema_id] = _record(
            OP_SCHEMA, struct.pack("<H", schema_id) + _string(name) + _string(encoding)
            + struct.pack("<I", len(data)) + data)
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A new channel (schema_id 0: none); returns its id (1, 2, ...)."""
        if schema_id and schema_id not in self._schemas:
            raise ValueError(f"unknown schema id {schema_id}")
        channel_id = len(self._channels) + 1
        record = _record(OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic)
                         + _string(message_encoding) + _string_map(metadata or {}))
        self._channels[channel_id] = (record, schema_id)
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """Append one message to the current chunk; finish the chunk if it is full or the flush is due."""
        head = _pack_message(OP_MESSAGE, _MESSAGE_HEAD + len(data), channel_id, sequence, log_time, publish_time)
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._open_channel(channel_id)
        index.append(log_time)
        index.append(len(chunk))
        chunk += head
        chunk += data
        if len(chunk) > self._chunk_size or self._clock() >= self._flush_due:
            self.flush()

    def add_records(self, channel_id: int, log_times: np.ndarray, records: np.ndarray, offsets: np.ndarray) -> None:
        """Append Message records of channel_id already laid out end to end (records, uint8; offsets: where
        each starts, its log time in log_times, ns, in time order; see logs/json_batch.py), as add_message
        would one by one."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._open_channel(channel_id)
        entries = np.empty((len(offsets), 2), np.int64)
        entries[:, 0] = log_times
        entries[:, 1] = offsets + len(chunk)
        index += entries.ravel().tolist()
        chunk += memoryview(records)
        if len(chunk) > self._chunk_size or self._clock() >= self._flush_due:
            self.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (outside chunks: it goes out ahead of the chunk in progress)."""
        record = _record(OP_METADATA, _string(name) + _string_map(data))
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", self._offset, len(record))
                                              + _string(name)))
        self._write(record)

    def flush(self) -> None:
        """Write the chunk in progress (if it holds a message) and its Message Indexes; flush the stream."""
        if self._index:
            self._write_chunk()
        self._stream.flush()
        self._flush_due = self._clock() + self._flush_interval_s

    def finish(self) -> None:
        """Write the last chunk, Data End, the Summary, Summary Offsets, Footer and magic; close a path's file."""
        if self._index:
            self._write_chunk()
        self._write(_record(OP_DATA_END, struct.pack("<I", self._data_crc)))
        summary_start = self._offset
        summary = bytearray()
        offsets = bytearray()
        stats = _record(OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", sum(self._message_counts.values()), len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), len(self._chunk_indexes), self._start_time, self._end_time)
            + _id_map(self._message_counts))
        groups = ((OP_SCHEMA, self._schemas.values()), (OP_CHANNEL, [r for r, _ in self._channels.values()]),
                  (OP_STATISTICS, [stats]), (OP_CHUNK_INDEX, self._chunk_indexes),
                  (OP_METADATA_INDEX, self._metadata_indexes))
        for opcode, records in groups:
            group = b"".join(records)
            if group:
                offsets += _record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, summary_start + len(summary),
                                                                  len(group)))
                summary += group
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 8 + 8 + 4, summary_start, summary_start + len(summary))
        summary += offsets
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary + footer_head + struct.pack("<I", summary_crc) + MAGIC)
        self._stream.flush()
        if self._owns_stream:
            self._stream.close()

    def _open_channel(self, channel_id: int) -> list[int]:
        """First message on channel_id in this chunk: put its Schema and Channel records in the chunk."""
        if channel_id not in self._channels:
            raise ValueError(f"unknown channel id {channel_id}")
        record, schema_id = self._channels[channel_id]
        if schema_id and schema_id not in self._chunk_schemas:
            self._chunk_schemas.add(schema_id)
            self._chunk += self._schemas[schema_id]
        self._chunk += record
        index = self._index[channel_id] = []
        return index

    def _write_chunk(self) -> None:
        records, index = self._chunk, self._index
        self._chunk, self._index, self._chunk_schemas = bytearray(), {}, set()
        start = min(min(entries[0::2]) for entries in index.values())
        end = max(max(entries[0::2]) for entries in index.values())
        data = self._compress(records)
        compression = _string(self._compression)
        head = _RECORD.pack(OP_CHUNK, 8 + 8 + 8 + 4 + len(compression) + 8 + len(data)) + struct.pack(
            "<QQQI", start, end, len(records), zlib.crc32(records)) + compression + struct.pack("<Q", len(data))
        chunk_offset = self._offset
        self._write(head)
        self._write(data)
        index_offsets: dict[int, int] = {}
        message_indexes = bytearray()
        for channel_id, entries in index.items():
            index_offsets[channel_id] = self._offset + len(message_indexes)
            message_indexes += struct.pack(f"<BQHI{len(entries)}Q", OP_MESSAGE_INDEX, 2 + 4 + 8 * len(entries),
                                           channel_id, 8 * len(entries), *entries)
            self._message_counts[channel_id] = self._message_counts.get(channel_id, 0) + len(entries) // 2
        self._write(message_indexes)
        if self._chunk_indexes:
            self._start_time, self._end_time = min(self._start_time, start), max(self._end_time, end)
        else:
            self._start_time, self._end_time = start, end
        self._chunk_indexes.append(_record(OP_CHUNK_INDEX, struct.pack(
            "<QQQQ", start, end, chunk_offset, len(head) + len(data)) + _id_map(index_offsets)
            + struct.pack("<Q", len(message_indexes)) + compression + struct.pack("<QQ", len(data), len(records))))

    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._offset += len(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
