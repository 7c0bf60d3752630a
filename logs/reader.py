"""Reading an on-board flight log (logs/topics.py's contract) into arrays: what the log tools and the
replay view use. Times are seconds of simulated time since the start of the run (log_time / 1e9)."""

import struct
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import orjson
import zstandard
from mcap.reader import make_reader

from logs import topics

OP_MESSAGE, OP_CHUNK = 0x05, 0x06
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


def _chunk_messages(data: bytes, offset: int, wanted: set[int], decompressor) -> list[tuple[int, int, bytes]]:
    """(channel id, log time ns, payload) of the wanted channels in the chunk record at `offset`."""
    _, length = _RECORD.unpack_from(data, offset)
    pos = offset + _RECORD.size
    _, _, size, _ = _CHUNK.unpack_from(data, pos)
    pos += _CHUNK.size
    (n,) = struct.unpack_from("<I", data, pos)
    compression = bytes(data[pos + 4:pos + 4 + n]).decode()
    pos += 4 + n
    (records_length,) = struct.unpack_from("<Q", data, pos)
    pos += 8
    raw = data[pos:pos + records_length]
    records = decompressor.decompress(raw, max_output_size=size) if compression == "zstd" else bytes(raw)
    if compression not in ("zstd", ""):
        raise ValueError(f"chunk compression {compression!r} not supported by the fast reader")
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
        self.path = Path(path)
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            self.summary = reader.get_summary()
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        self._messages: dict[str, tuple[np.ndarray, list[dict]]] | None = None

    # ----- from the summary (no message is read) -----
    @cached_property
    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        if self.summary is None or self.summary.statistics is None:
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
            data = memoryview(self.path.read_bytes())
            decompressor = zstandard.ZstdDecompressor()
            for index in sorted(self.summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                for cid, log_time, payload in _chunk_messages(data, index.chunk_start_offset, todo, decompressor):
                    found[cid][0].append(log_time)
                    found[cid][1].append(orjson.loads(payload))
        else:
            with open(self.path, "rb") as f:
                for _, channel, message in make_reader(f).iter_messages(topics=[channels[c] for c in todo]):
                    found[channel.id][0].append(message.log_time)
                    found[channel.id][1].append(orjson.loads(message.data))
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
