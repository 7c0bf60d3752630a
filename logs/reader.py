"""Reading an on-board flight log (logs/topics.py's contract) into arrays: what the log tools and the
replay view use. Times are seconds of simulated time since the start of the run (log_time / 1e9).

Damaged files. A file that is missing, empty, not MCAP, or holds no readable message raises LogError with a
one-line reason. A file without a readable summary (cut short, or its end damaged) is read from what
logs.recover salvages of it, into a temporary copy; a chunk that is not where the summary says, fails its
CRC32 or does not decode is skipped. `FlightLog.damage` then says, in one line, what was skipped.
"""

import struct
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson
import zstandard
from mcap.reader import make_reader

from logs import topics
from logs.mcap_writer import MAGIC
from logs.recover import NothingToSalvage, recover

OP_MESSAGE, OP_CHUNK = 0x05, 0x06
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


class LogError(ValueError):
    """A file that is no readable flight log; the message names the file and says why, in one line."""


_UNREADABLE = (struct.error, ValueError, zstandard.ZstdError)  # ValueError includes orjson's and UnicodeDecodeError


def _chunk_messages(data: bytes, offset: int, wanted: set[int], decompressor) -> list[tuple[int, int, bytes]]:
    """(channel id, log time ns, payload) of the wanted channels in the chunk record at `offset`; ValueError
    (or struct.error, zstandard.ZstdError) if there is no whole chunk there or it fails its CRC32."""
    op, length = _RECORD.unpack_from(data, offset)
    if op != OP_CHUNK or offset + _RECORD.size + length > len(data):
        raise ValueError(f"no whole chunk at offset {offset}")
    pos = offset + _RECORD.size
    _, _, size, crc = _CHUNK.unpack_from(data, pos)
    pos += _CHUNK.size
    (n,) = struct.unpack_from("<I", data, pos)
    compression = bytes(data[pos + 4:pos + 4 + n]).decode()
    pos += 4 + n
    (records_length,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    if compression not in ("zstd", ""):
        raise ValueError(f"chunk compression {compression!r} not supported by the fast reader")
    raw = data[pos:pos + records_length]
    records = decompressor.decompress(raw, max_output_size=size) if compression == "zstd" else bytes(raw)
    if len(records) != size or crc and zlib.crc32(records) != crc:
        raise ValueError(f"the chunk at offset {offset} fails its CRC32")
    out, k = [], 0
    while k < len(records):
        op, rlen = _RECORD.unpack_from(records, k)
        body = k + _RECORD.size
        if op == OP_MESSAGE:
            channel, _, log_time, _ = _MESSAGE.unpack_from(records, body)
            if channel in wanted:
                out.append((channel, log_time, records[body + _MESSAGE.size:body + rlen]))
        k = body + rlen
    return out


@dataclass(frozen=True)
class Event:
    """Something to jump to in a replay: a mode/armed/failsafe change, a parameter change, a log line."""

    t_s: float
    kind: str  # "status", "param", "failsafe", "log"
    text: str


class FlightLog:
    def __init__(self, path: str | Path):
        """The log at path; LogError if it is missing, empty, not MCAP, or has no readable message."""
        self.path = Path(path)
        self._source = self.path  # the file read: path, or the salvaged copy of a damaged one
        self._salvaged = ""  # what salvaging path left out, if it had to be salvaged
        self._bad_chunks: set[int] = set()  # offsets of the chunks skipped
        try:
            size = self.path.stat().st_size
            with open(self.path, "rb") as f:
                magic = f.read(len(MAGIC))
        except OSError as err:
            raise LogError(f"{self.path}: {err.strerror or err}") from None
        if size == 0:
            raise LogError(f"{self.path}: empty file (0 bytes)")
        if not MAGIC.startswith(magic):
            raise LogError(f"{self.path}: not an MCAP file (it does not start with the MCAP magic)")
        if len(magic) < len(MAGIC):
            raise LogError(f"{self.path}: {size} bytes, cut inside the MCAP magic: nothing to read")
        try:
            self._read_summary()
        except Exception:  # the mcap library on a damaged file: whatever it raises, there is no usable summary
            self._salvage(size)
        self._messages: dict[str, tuple[np.ndarray, list[dict]]] | None = None

    def _read_summary(self) -> None:
        with open(self._source, "rb") as f:
            reader = make_reader(f)
            self.summary = reader.get_summary()
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        if self.summary is None or self.summary.statistics is None:
            raise ValueError("no summary with statistics")

    def _salvage(self, size: int) -> None:
        """Read from what logs.recover salvages of the file, in a temporary directory kept with this object."""
        self._salvage_dir = tempfile.TemporaryDirectory(prefix="quadstack-log-")
        copy = Path(self._salvage_dir.name) / self.path.name
        try:
            report = recover(self.path, copy)
        except NothingToSalvage:
            raise LogError(f"{self.path}: no readable summary, and not one whole message in its {size} bytes") from None
        except (OSError, ValueError) as err:
            raise LogError(f"{self.path}: no readable summary, and nothing to salvage ({err})") from None
        self._source = copy
        self._read_summary()
        if report.bytes_read == report.bytes_total and not report.chunks_dropped:
            return  # a whole file without a summary (another writer's): nothing was lost
        dropped = f", {report.chunks_dropped} damaged chunks skipped" if report.chunks_dropped else ""
        self._salvaged = (f"no readable summary (cut short or its end damaged): {report.messages} messages salvaged "
                          f"from the first {report.bytes_read} of {report.bytes_total} bytes{dropped}")

    @property
    def damage(self) -> str | None:
        """What could not be read of a damaged file, in one line (the chunks skipped so far); None if nothing."""
        parts = [self._salvaged] if self._salvaged else []
        if self._bad_chunks:
            total = len(self.summary.chunk_indexes)
            parts.append(f"{len(self._bad_chunks)} of {total} chunks skipped (not where the index says, failing their "
                         f"CRC32 or not decoding)")
        return f"{self.path}: damaged: {'; '.join(parts)}" if parts else None

    # ----- from the summary (no message is read) -----
    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic: the summary's, or those read once a chunk was skipped."""
        if self._bad_chunks:
            return {topic: len(rows) for topic, (_, rows) in self._all().items()}
        channels = self.summary.channels
        return {channels[cid].topic: n for cid, n in self.summary.statistics.channel_message_counts.items()}

    @property
    def start_ns(self) -> int:
        return self.summary.statistics.message_start_time

    @property
    def end_ns(self) -> int:
        return self.summary.statistics.message_end_time

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    # ----- messages -----
    def load(self, wanted_topics=None) -> None:
        """Decode the messages of `wanted_topics` (all when None) once; later calls add what is missing.

        Chunked files (every file logs.mcap_writer or the mcap library writes) are read chunk by chunk
        straight from the summary's chunk index, decoding only the wanted channels: about 10x faster than
        the mcap library's reader. Other files go through the library."""
        self._messages = self._messages or {}
        channels = {cid: ch.topic for cid, ch in self.summary.channels.items()} if self.summary else {}
        names = set(channels.values()) if wanted_topics is None else set(wanted_topics)
        todo = {cid for cid, topic in channels.items() if topic in names and topic not in self._messages}
        if not todo:
            return
        found: dict[int, tuple[list[int], list[dict]]] = {cid: ([], []) for cid in todo}
        if self.summary.chunk_indexes:
            data = memoryview(self._source.read_bytes())
            decompressor = zstandard.ZstdDecompressor()
            for index in sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                offset = index.chunk_start_offset
                if offset in self._bad_chunks:
                    continue
                try:
                    rows = [(cid, log_time, orjson.loads(payload))
                            for cid, log_time, payload in _chunk_messages(data, offset, todo, decompressor)]
                except _UNREADABLE:
                    self._bad_chunks.add(offset)
                    continue
                for cid, log_time, row in rows:
                    found[cid][0].append(log_time)
                    found[cid][1].append(row)
        else:
            try:
                with open(self._source, "rb") as f:
                    for _, channel, message in make_reader(f).iter_messages(topics=[channels[c] for c in todo]):
                        found[channel.id][0].append(message.log_time)
                        found[channel.id][1].append(orjson.loads(message.data))
            except Exception as err:  # the mcap library on a damaged file, whatever it raises
                raise LogError(f"{self.path}: a message does not decode: {err}") from None
        for cid, (times, rows) in found.items():
            t = np.array(times, dtype=np.int64)
            order = np.argsort(t, kind="stable")
            self._messages[channels[cid]] = (t[order] / 1e9, [rows[k] for k in order])

    def _all(self) -> dict[str, tuple[np.ndarray, list[dict]]]:
        self.load()
        return self._messages

    def messages(self, topic: str) -> tuple[np.ndarray, list[dict]]:
        """(times s, decoded messages) of one topic, read on first use; empty if the log has none."""
        if self._messages is None or topic not in self._messages:
            self.load([topic])
        return self._messages.get(topic, (np.zeros(0), []))

    def column(self, topic: str, field: str) -> tuple[np.ndarray, np.ndarray]:
        """(times s, values stacked: one row per message) of one field; None values become NaN rows."""
        t, rows = self.messages(topic)
        if not rows:
            return t, np.zeros((0,))
        values = [r[field] for r in rows]
        width = next((len(v) for v in values if isinstance(v, list)), None)
        if width is None:
            return t, np.array([np.nan if v is None else v for v in values], dtype=float)
        nan = [np.nan] * width
        return t, np.array([nan if v is None else v for v in values], dtype=float)

    # ----- parameters and events -----
    def params_initial(self) -> dict[str, float]:
        _, rows = self.messages(topics.PARAMS)
        return dict(rows[0]["values"]) if rows and rows[0].get("initial") else {}

    def params_final(self) -> dict[str, float]:
        values: dict[str, float] = {}
        for row in self.messages(topics.PARAMS)[1]:
            values.update(row["values"])
        return values

    def events(self) -> list[Event]:
        """Status changes, failsafes, parameter changes and warning-or-worse log lines, in time order."""
        out = []
        t, rows = self.messages(topics.STATUS)
        for ts, r in zip(t, rows):
            kind = "failsafe" if r.get("failsafe") else "status"
            text = f"{r['event']}: {r['mode']}{', armed' if r['armed'] else ', disarmed'}"
            out.append(Event(float(ts), kind, text + (f", failsafe {r['failsafe']}" if r.get("failsafe") else "")))
        t, rows = self.messages(topics.PARAMS)
        for ts, r in zip(t, rows):
            if not r.get("initial"):
                out.extend(Event(float(ts), "param", f"{k} = {v:g}") for k, v in r["values"].items())
        t, rows = self.messages(topics.LOG)
        for ts, r in zip(t, rows):
            if r["level"] >= 3:  # foxglove.Log: 3 warning, 4 error, 5 fatal
                out.append(Event(float(ts), "log", r["message"]))
        return sorted(out, key=lambda e: e.t_s)
