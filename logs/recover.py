"""Rewriting an unfinished MCAP file as a complete, indexed one: the flight log of a process that was
killed (SIGKILL, power loss) is magic, Header, the chunks flushed so far and perhaps part of one more, with
no summary or footer. recover() reads the records in order, keeps every message of every complete chunk
whose CRC32 holds (a complete chunk that fails it is dropped and counted), the schemas, channels and
metadata, stops at the first incomplete or malformed record, and writes it all with McapWriter. A complete
file comes out with the same messages, schemas, channels and metadata. Schema and channel ids are
renumbered in order of appearance; attachments are not carried over (McapWriter writes none). An input with
no whole message to salvage (empty, cut inside its first chunk, not MCAP) is refused: NothingToSalvage, and
no file is written (the output is written beside dst and renamed onto it only when it holds a message).
"""

import math
import os
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator

import zstandard

from logs.mcap_writer import (
    MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    McapWriter,
)

_RECORD = struct.Struct("<BQ")
_DECODE_ERRORS = (struct.error, ValueError, zstandard.ZstdError)  # ValueError includes UnicodeDecodeError


class NothingToSalvage(ValueError):
    """An input of which not one whole message can be recovered."""


@dataclass(frozen=True)
class RecoveryReport:
    messages: int  # messages written to dst
    chunks_kept: int
    chunks_dropped: int  # complete chunks that failed their CRC32 or did not decode
    bytes_read: int  # src bytes up to the end of the last complete, well-formed record
    bytes_total: int  # src size
    last_log_time_ns: int | None  # latest log_time written (None: no message)
    messages_orphaned: int = 0  # messages dropped because their channel was never defined before them


def recover(src: Path, dst: Path) -> RecoveryReport:
    """Write the recoverable content of the MCAP file src to dst as a complete, indexed MCAP file;
    NothingToSalvage (dst untouched) if it holds no whole message, ValueError if it is not MCAP."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError("recover() needs a destination other than its source")
    total = src.stat().st_size
    partial = dst.with_name(dst.name + ".partial")
    with open(src, "rb") as f:
        magic = f.read(len(MAGIC))
        if not MAGIC.startswith(magic):
            raise ValueError(f"{src}: not an MCAP file (it does not start with the MCAP magic)")
        records = _records(f, total) if magic == MAGIC else iter(())
        bytes_read = len(magic) if magic == MAGIC else 0
        first = next(records, None)  # the Header, if it is whole; without it nothing else counts
        header = _header(first[1]) if first is not None and first[0] == OP_HEADER else None
        copier = _Copier(McapWriter(partial, flush_interval_s=math.inf), *(header or ("", "quadstack")))
        try:
            if header:
                bytes_read = first[2]
                for opcode, body, end in records:
                    if not copier.take(opcode, body):
                        break
                    bytes_read = end
                    if opcode == OP_FOOTER:
                        if f.read(len(MAGIC)) == MAGIC:
                            bytes_read += len(MAGIC)
                        break
            copier.writer.finish()
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
    if not copier.messages:
        partial.unlink()
        raise NothingToSalvage(f"{src}: nothing to salvage: no whole message in {bytes_read} readable of {total} "
                               f"bytes{f' ({copier.chunks_dropped} damaged chunks)' if copier.chunks_dropped else ''}")
    os.replace(partial, dst)
    return RecoveryReport(messages=copier.messages, chunks_kept=copier.chunks_kept,
                          chunks_dropped=copier.chunks_dropped, bytes_read=bytes_read, bytes_total=total,
                          last_log_time_ns=copier.last_log_time_ns, messages_orphaned=copier.orphaned)


def _records(f: BinaryIO, total: int) -> Iterator[tuple[int, bytes, int]]:
    """(opcode, content, file offset of the record's end) of each complete record after the magic."""
    offset = len(MAGIC)
    while True:
        prefix = f.read(_RECORD.size)
        if len(prefix) < _RECORD.size:
            return
        opcode, length = _RECORD.unpack(prefix)
        if length > total - offset - _RECORD.size:
            return
        body = f.read(length)
        if len(body) < length:
            return
        offset += _RECORD.size + length
        yield opcode, body, offset


class _Copier:
    """Feeds src's records to the writer, mapping src's schema and channel ids to the writer's."""

    def __init__(self, writer: McapWriter, profile: str, library: str):
        self.writer = writer
        writer.start(profile, library)
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.messages = self.orphaned = self.chunks_kept = self.chunks_dropped = 0
        self.last_log_time_ns: int | None = None

    def take(self, opcode: int, body: bytes) -> bool:
        """Copy one top-level record; False if it is malformed (reading stops there)."""
        if opcode == 0 or 0x10 <= opcode < 0x80:
            return False
        try:
            if opcode == OP_CHUNK:
                records = _chunk_records(body)
            elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                records = [(opcode, _parse(opcode, body))]
            elif opcode == OP_METADATA:
                name, p = _string(body, 0)
                metadata, _ = _string_map(body, p)
            else:
                return True  # Message Index, Data End, summary records, Footer, attachments: nothing to copy
        except _DECODE_ERRORS:
            return False
        if opcode == OP_METADATA:
            self.writer.add_metadata(name, metadata)
        elif records is None:
            self.chunks_dropped += 1
        else:
            self.chunks_kept += opcode == OP_CHUNK
            for record in records:
                self._apply(*record)
        return True

    def _apply(self, opcode: int, record: tuple) -> None:
        if opcode == OP_SCHEMA:
            schema_id, name, encoding, data = record
            if schema_id and schema_id not in self.schema_ids:
                self.schema_ids[schema_id] = self.writer.register_schema(name, encoding, data)
        elif opcode == OP_CHANNEL:
            channel_id, schema_id, topic, encoding, metadata = record
            if channel_id not in self.channel_ids and (schema_id == 0 or schema_id in self.schema_ids):
                self.channel_ids[channel_id] = self.writer.register_channel(
                    topic, encoding, self.schema_ids[schema_id] if schema_id else 0, metadata)
        else:
            channel_id, sequence, log_time, publish_time, data = record
            if channel_id not in self.channel_ids:
                self.orphaned += 1
                return
            self.writer.add_message(self.channel_ids[channel_id], log_time, data, publish_time, sequence)
            self.messages += 1
            if self.last_log_time_ns is None or log_time > self.last_log_time_ns:
                self.last_log_time_ns = log_time


def _chunk_records(body: bytes) -> list[tuple[int, tuple]] | None:
    """The Schema, Channel and Message records of a Chunk; None if it fails its CRC or does not decode.
    Raises on a Chunk record whose own fields do not hold together (a malformed record)."""
    _, _, size, crc = struct.unpack_from("<QQQI", body, 0)
    compression, p = _string(body, 28)
    (length,) = struct.unpack_from("<Q", body, p)
    if p + 8 + length > len(body):
        raise ValueError("chunk records overrun the chunk")
    data = body[p + 8:p + 8 + length]
    try:
        if compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        elif compression:
            return None
        if len(data) != size or crc and zlib.crc32(data) != crc:
            return None
        records = []
        p = 0
        while p < len(data):
            opcode, length = _RECORD.unpack_from(data, p)
            p += _RECORD.size
            if p + length > len(data):
                return None
            if opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                records.append((opcode, _parse(opcode, data[p:p + length])))
            p += length
        return records
    except _DECODE_ERRORS:
        return None


def _parse(opcode: int, body: bytes) -> tuple:
    """(id, name, encoding, data) of a Schema, (id, schema id, topic, encoding, metadata) of a Channel,
    (channel id, sequence, log_time, publish_time, data) of a Message."""
    if opcode == OP_MESSAGE:
        return (*struct.unpack_from("<HIQQ", body, 0), body[22:])
    if opcode == OP_SCHEMA:
        (schema_id,) = struct.unpack_from("<H", body, 0)
        name, p = _string(body, 2)
        encoding, p = _string(body, p)
        data, _ = _bytes(body, p)
        return schema_id, name, encoding, data
    channel_id, schema_id = struct.unpack_from("<HH", body, 0)
    topic, p = _string(body, 4)
    encoding, p = _string(body, p)
    metadata, _ = _string_map(body, p)
    return channel_id, schema_id, topic, encoding, metadata


def _header(body: bytes) -> tuple[str, str] | None:
    """(profile, library) of a Header record; None if malformed."""
    try:
        profile, p = _string(body, 0)
        library, _ = _string(body, p)
    except _DECODE_ERRORS:
        return None
    return profile, library


def _bytes(body: bytes, p: int) -> tuple[bytes, int]:
    """uint32-prefixed bytes at p, and the offset after them."""
    (n,) = struct.unpack_from("<I", body, p)
    if p + 4 + n > len(body):
        raise ValueError("field overruns its record")
    return body[p + 4:p + 4 + n], p + 4 + n


def _string(body: bytes, p: int) -> tuple[str, int]:
    raw, p = _bytes(body, p)
    return raw.decode(), p


def _string_map(body: bytes, p: int) -> tuple[dict[str, str], int]:
    raw, end = _bytes(body, p)
    items: dict[str, str] = {}
    q = 0
    while q < len(raw):
        key, q = _string(raw, q)
        items[key], q = _string(raw, q)
    return items, end
