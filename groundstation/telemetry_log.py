"""The ground station's telemetry log: every MAVLink message it receives, with its receive time, in an MCAP file
of its own (the vehicle's on-board log is logs/; this is what the ground heard, losses and all).

One channel per (system id, message type), topic "/mavlink/{sysid}/{MSGNAME}", JSON messages with a jsonschema
per message type made from pymavlink's field list: numbers as numbers (NaN and infinities as null), arrays as
arrays, char[] as strings, plus "header" (system, component, sequence) and "raw", the frame as received, base64,
which pymavlink parses back into exactly the message. log_time = publish_time = receive time (wall clock, ns
since 1970); the MCAP sequence is the MAVLink one. zstd chunks, flushed at least once a second of wall time
while messages arrive, so a crash loses at most the last second.
"""

import base64
import importlib.metadata
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import orjson
from mcap.writer import CompressionType, Writer

FLUSH_S = 1.0
UNKNOWN = -2  # pymavlink's message id for a message not in its dialect (type UNKNOWN_<id>)
_INTEGER = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t"}


def default_path(root: Path = Path("var")) -> Path:
    """ROOT/telemetry/{UTC start time}.mcap, e.g. var/telemetry/20250101T120000Z.mcap."""
    return root / "telemetry" / f"{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}.mcap"


def _ids(msg) -> tuple[int, int, int, int]:
    """(system, component, sequence, message id) of msg, read from the frame where pymavlink leaves them unset
    (a message not in its dialect)."""
    if msg.get_msgId() != UNKNOWN:
        return msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(), msg.get_msgId()
    f = msg.get_msgbuf()
    if f[0] == 0xFD:  # MAVLink 2
        return f[5], f[6], f[4], int.from_bytes(f[7:10], "little")
    return f[3], f[4], f[2], f[5]


def _field_schema(ctype: str, length: int, unit: str) -> dict:
    description = f"{ctype}[{length}]" if length else ctype
    if unit:
        description += f", {unit}"
    if ctype == "char":
        return {"type": "string", "maxLength": max(length, 1), "description": description}
    item = {"type": "integer"} if ctype in _INTEGER else {"type": ["number", "null"]}
    if not length:
        return {**item, "description": description}
    return {"type": "array", "items": item, "minItems": length, "maxItems": length, "description": description}


def message_schema(msg, message_id: int) -> dict:
    """The jsonschema of msg's type, from its pymavlink field list."""
    lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths))
    units = getattr(msg, "fieldunits_by_name", {})
    fields = {name: _field_schema(ctype, lengths[name], units.get(name, ""))
              for name, ctype in zip(msg.fieldnames, msg.fieldtypes)}
    header = {"type": "object", "required": ["system_id", "component_id", "sequence"],
              "properties": {k: {"type": "integer"} for k in ("system_id", "component_id", "sequence")}}
    raw = {"type": "string", "contentEncoding": "base64", "description": "the MAVLink frame as received"}
    return {"$schema": "http://json-schema.org/draft-07/schema#", "title": f"mavlink.{msg.get_type()}",
            "description": f"MAVLink message {message_id} as the ground station received it", "type": "object",
            "properties": {**fields, "header": header, "raw": raw}, "required": [*fields, "header", "raw"]}


class TelemetryRecorder:
    def __init__(self, path: str | Path, link_address: str = "", clock: Callable[[], float] = time.monotonic):
        """Start the MCAP file at path (its folder is made); link_address, e.g. udpin:127.0.0.1:14550, goes
        into the metadata with the software version and the start time; clock (s) times the flushes."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(library=f"quadstack {importlib.metadata.version('quadstack')}")
        start_ns = time.time_ns()
        self._writer.add_metadata("quadstack.telemetry", {
            "software_version": importlib.metadata.version("quadstack"),
            "pymavlink_version": importlib.metadata.version("pymavlink"),
            "start_time_ns": str(start_ns),
            "start_time_utc": datetime.fromtimestamp(start_ns / 1e9, timezone.utc).isoformat(),
            "link_address": link_address,
        })
        self._schemas: dict[str, tuple[int, list[tuple[str, bool]]]] = {}  # type -> (schema id, (field, is char))
        self._channels: dict[tuple[int, str], int] = {}
        self.clock = clock
        self._next_flush_s = clock() + FLUSH_S
        self.count = 0  # messages recorded

    def record(self, msg, receive_time_ns: int) -> None:
        """Add one parsed message (BAD_DATA, which has no frame to keep, is skipped); receive_time_ns: wall clock."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        sysid, compid, seq, message_id = _ids(msg)
        channel = self._channels.get((sysid, kind))
        if channel is None:
            channel = self._channel(msg, sysid, kind, message_id)
        fields = self._schemas[kind][1]
        row = {name: getattr(msg, name) for name, _ in fields}
        for name, is_char in fields:
            if is_char and isinstance(row[name], bytes):  # pymavlink leaves undecodable text as bytes
                row[name] = row[name].decode("ascii", "replace")
        row["header"] = {"system_id": sysid, "component_id": compid, "sequence": seq}
        row["raw"] = base64.b64encode(msg.get_msgbuf()).decode("ascii")
        self._writer.add_message(channel, receive_time_ns, orjson.dumps(row), receive_time_ns, seq)
        self.count += 1
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Write the chunk in progress to disk when FLUSH_S has passed since the last time (also called by
        the link's poll, so a link gone quiet still gets its last messages written)."""
        now = self.clock()
        if now >= self._next_flush_s:
            self._writer.flush()
            self._next_flush_s = now + FLUSH_S

    def _channel(self, msg, sysid: int, kind: str, message_id: int) -> int:
        if kind not in self._schemas:
            schema = orjson.dumps(message_schema(msg, message_id))
            fields = [(name, ctype == "char") for name, ctype in zip(msg.fieldnames, msg.fieldtypes)]
            self._schemas[kind] = (self._writer.register_schema(f"mavlink.{kind}", "jsonschema", schema), fields)
        channel = self._writer.register_channel(f"/mavlink/{sysid}/{kind}", "json", self._schemas[kind][0],
                                                {"system_id": str(sysid), "message_id": str(message_id)})
        self._channels[(sysid, kind)] = channel
        return channel

    def close(self) -> None:
        """Write the summary and close the file."""
        self._writer.finish()
        self._file.close()
