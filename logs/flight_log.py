"""The on-board flight log: one MCAP file per flight of a step record's rows and of events, filled from the
flight loop. The record is a StepSchema (logs/step_schema.py) handed in by its owner: this module knows its
columns and topics from the schema alone.

Flight side (`FlightLogger`): after each control step, its owner calls `publish`, one compiled call that
copies the step's numbers and arrays into the next float64 row of a ring in memory shared with a writer
process and publishes the row by advancing the ring's written count (logs/row_ring.py). Nothing else happens
per step: no system call and no wake-up of the writer, which looks at the ring every POLL_S on its own (the
flight waits only if the writer is RING_ROWS rows behind). Events (status, log lines, mission, parameters)
are rare and go over a pipe at once. A flight process that dies loses no row: the writer drains the ring
and completes the file.

Writer side: the schema's RowEncoder and `encode_event` (pure) turn rows and events into JSON messages. Rows
are encoded in batches of up to BATCH_ROWS (logs/row_encoder.py, logs/json_batch.py): orjson formats all of
a batch's numbers in two calls, each number once, a compiled pass finds each one's text, and another lays
out each topic's messages as MCAP records, template parts and number texts in turn. The process
(`_writer_main`) moves bytes: shared rows and pipe in, McapWriter out. It serves one log after another
(`_Writer`): a log does not fork a process.
"""

import functools
import gc
import json
import mmap
import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Protocol

import numpy as np
import orjson

from frames.constants import NS
from logs import topics
from logs.mcap_writer import McapWriter
from logs.row_encoder import RowEncoder
from logs.row_ring import gather_table, publisher, ring_bytes, ring_views
from logs.step_schema import StepSchema

RING_ROWS = 2048  # rows in the shared ring: 2.4 MB of the vehicle's record, 20 s of flight, for the writer's stalls
POLL_S = 0.005  # s of wall time between the writer's looks at the ring; it encodes what it finds ...
BATCH_ROWS = 256  # ... up to this many rows at a time (its fixed costs are per batch, about 0.1 ms)
EVENT_TOPICS = (topics.STATUS, topics.LOG, topics.MISSION, topics.PARAMS)


class ParamSource(Protocol):
    """What the log reads of a parameter registry: a version that changes with every change, and the values."""

    version: int

    def values(self) -> dict[str, float]: ...


@functools.cache
def encoder(schema: StepSchema) -> RowEncoder:
    return RowEncoder(schema)


def _stamp(time_ns: int) -> dict:
    return {"sec": time_ns // NS, "nsec": time_ns % NS}


def encode_event(event: tuple) -> tuple[str, int, bytes]:
    """(topic, log time ns, JSON payload) of a queued event (topic, time_ns, *fields)."""
    topic, time_ns, *fields = event
    if topic == topics.STATUS:
        mode, armed, landed_state, failsafe, what = fields
        message = {"mode": mode, "armed": armed, "landed_state": landed_state, "failsafe": failsafe, "event": what}
    elif topic == topics.LOG:
        level, text, name = fields
        message = {"timestamp": _stamp(time_ns), "level": level, "message": text, "name": name, "file": "",
                   "line": 0}
    elif topic == topics.MISSION:
        message = {"items": [{"kind": kind, "position": list(position), "yaw": yaw, "tag": tag}
                             for kind, position, yaw, tag in fields[0]]}
    else:
        values, initial = fields
        message = {"values": values, "initial": initial}
    return topic, time_ns, orjson.dumps(message)


# ----- the writer process -----
def _schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()


def _writer_main(conn, sender, done, ring, schema: StepSchema) -> None:
    """Write one log after another: each starts with its (path, metadata) over conn; say on `done` when its
    file is complete. Ends when the flight process is gone (after completing the log in progress)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the flight, which then closes the log
    gc.disable()  # the writer makes no reference cycles: collections would only cost time
    sender.close()  # the flight process's end: without this copy, its death would not end the pipe
    counts, rows = ring_views(ring, schema, RING_ROWS)
    while True:
        try:
            path, metadata = conn.recv()
        except EOFError:
            return
        flight_alive = _write_log(conn, counts, rows, path, metadata, schema)
        done.send(True)
        if not flight_alive:
            return


def _write_log(conn, counts: np.ndarray, rows: np.ndarray, path: str, metadata: dict[str, str],
               schema: StepSchema) -> bool:
    """Write the flight's events as they come over conn and the ring's rows in batches, until None comes (or
    the flight process is gone: its rows are all in the ring); complete the file. False: the flight is gone."""
    writer = McapWriter(path)
    writer.start("quadstack", f"quadstack {metadata['software_version']}")
    schema_ids: dict[str, int] = {}
    channels = {}
    for topic, json_schema in [*((t.name, t.schema) for t in schema.topics),
                               *((t, topics.SCHEMAS[t]) for t in EVENT_TOPICS)]:
        name = json_schema["title"]
        if name not in schema_ids:
            schema_ids[name] = writer.register_schema(name, "jsonschema", _schema_bytes(json_schema))
        channels[topic] = writer.register_channel(topic, "json", schema_ids[name], {})
    writer.add_metadata(topics.METADATA_NAME, metadata)
    encode_rows = encoder(schema).encode
    written = consumed = 0
    flying = flight_alive = True
    while flying or consumed < written:
        try:  # the events, waiting for the next look at the ring unless a batch of rows is waiting already
            while flying and conn.poll(0 if int(counts[0]) - consumed >= BATCH_ROWS else POLL_S):
                if (event := conn.recv()) is None:
                    flying = False
                else:
                    topic, t, data = encode_event(event)
                    writer.add_message(channels[topic], t, data, t)
        except EOFError:  # the flight process died: what it wrote is in the ring
            flying = flight_alive = False
        written = int(counts[0])  # read after the end came: the flight published its last row before
        while consumed < written:
            start = consumed % RING_ROWS
            n = min(written - consumed, BATCH_ROWS, RING_ROWS - start)  # not across the ring's end
            for batch in encode_rows(rows[start:start + n]):
                channel = channels[batch.topic]
                writer.add_records(channel, batch.log_times, *batch.records(channel))
            consumed += n
            counts[1] = consumed  # the flight may now reuse those rows
    writer.finish()
    return flight_alive


class _Writer:
    """A writer process of one schema's logs and the ring it shares with this process. It serves one log
    after another, so that a flight's log does not fork a process (5 ms, and copy-on-write faults in the
    flight loop after it)."""

    def __init__(self, schema: StepSchema):
        _load_encoder_kernels(schema)  # loaded here, inherited by the child
        ctx = multiprocessing.get_context("fork")
        # shared with the child across fork; populated now rather than faulted in page by page in flight
        size = ring_bytes(schema, RING_ROWS)
        self.ring = mmap.mmap(-1, size, flags=mmap.MAP_SHARED | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)
        self.counts, self.rows = ring_views(self.ring, schema, RING_ROWS)
        receiver, self.conn = ctx.Pipe(duplex=False)
        self.done, done = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_writer_main, name="flight-log writer", daemon=True,
                                   args=(receiver, self.conn, done, self.ring, schema))
        self.process.start()
        receiver.close()
        done.close()


#: Writers between logs, by schema: this process's own (not inherited across fork).
_idle_writers: dict[StepSchema, list[_Writer]] = {}
os.register_at_fork(after_in_child=_idle_writers.clear)


def _take_writer(schema: StepSchema) -> _Writer:
    idle = _idle_writers.setdefault(schema, [])
    while idle:
        writer = idle.pop()
        if writer.process.is_alive():
            return writer
    return _Writer(schema)


def start_writers(schema: StepSchema, count: int = 1) -> None:
    """Have count writer processes of the schema's logs waiting (start the missing ones now): flight loops
    that open their logs later do not pay for the fork."""
    idle = _idle_writers.setdefault(schema, [])
    while len(idle) < count:
        idle.append(_Writer(schema))


def status_change(old: tuple | None, new: tuple) -> str:
    """What changed between two (mode, armed, landed_state, failsafe) states, e.g. "armed, mode TAKEOFF"."""
    if old is None:
        return "start"
    mode, armed, landed, failsafe = new
    parts = []
    if armed != old[1]:
        parts.append("armed" if armed else "disarmed")
    if mode != old[0]:
        parts.append(f"mode {mode}")
    if landed != old[2]:
        parts.append(f"landed state {landed}")
    if failsafe != old[3]:
        parts.append(f"failsafe: {failsafe}" if failsafe else "failsafe cleared")
    return ", ".join(parts) or "unchanged"


@functools.cache
def _load_encoder_kernels(schema: StepSchema) -> None:
    """Load the encoder's numba kernels in this process, once: forked writers inherit them (each would
    otherwise load them from numba's cache, 20 ms)."""
    for batch in encoder(schema).encode(np.zeros((1, schema.row_size))):
        batch.payloads()


class FlightLogger:
    """Logs one flight to the MCAP file `path` (the schema's topics and topics.py's events), written by a
    writer process of this one (`start_writers`). Parameters: all of `params` at the start, then every change
    `check_params` sees. metadata: the file's `quadstack` metadata record (topics.METADATA_KEYS).

    Per step, the record's owner calls `publish(table_address, *arrays, *handed)` (logs.row_ring.publisher)
    once `bind` has given the gathered views, and `await_room` when it returns -1."""

    def __init__(self, path: str | Path, schema: StepSchema, metadata: dict[str, str], params: ParamSource,
                 start_ns: int = 0, name: str = "vehicle"):
        """start_ns: simulated time of the start (events before the first row carry it); name: the log
        lines' source."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.schema = schema
        self.publish = publisher(schema)
        self._time_column = schema.row.start(schema.time)
        self._start_ns = start_ns
        self._name = name
        self._registry = params
        self._params: dict[str, float] = {}
        self.param_version = -1  # the params' version last logged
        self._detached = False  # the writer died (the flight goes on unlogged; close() reports it) or the log closed
        self._final: tuple[int, int] | None = None  # (rows, time_ns) once closed: the ring serves other logs then
        self._table: np.ndarray | None = None  # see bind
        self.table_address = 0
        self._views: list[np.ndarray] = []
        self._status: tuple | None = None  # the last status recorded
        self._writer = writer = _take_writer(schema)
        writer.counts[:] = 0  # the writer is between logs: nobody reads the ring
        self._counts, self._rows, self._conn = writer.counts, writer.rows, writer.conn
        self._send((str(self.path), dict(metadata)))
        self.check_params()

    @property
    def rows(self) -> int:
        """Rows published to the writer so far."""
        return self._final[0] if self._final else int(self._counts[0])

    @property
    def time_ns(self) -> int:
        """Simulated time of the last logged step (of the start before the first): the events' time."""
        if self._final:
            return self._final[1]
        rows = int(self._counts[0])
        return int(self._rows[(rows - 1) % RING_ROWS, self._time_column]) if rows else self._start_ns

    @property
    def bound(self) -> bool:
        """Whether rows can be published: the views are bound and the log is open."""
        return self._table is not None

    @property
    def detached(self) -> bool:
        """Whether the log is closed or its writer gone: nothing published or sent reaches a file."""
        return self._detached

    # ----- per step -----
    def bind(self, views: list[np.ndarray]) -> None:
        """Bind the gathered columns to these views (1-D float64, in column order), which their owners
        update in place: the table `publish` reads holds their addresses; this logger keeps them alive."""
        if self._detached:
            return
        self._views = list(views)
        self._table = gather_table(self.schema, self._rows, self._views)
        self.table_address = self._table.ctypes.data

    def await_room(self) -> bool:
        """The ring is full: wait for the writer to free a row; False if it is gone (the flight goes on
        unlogged)."""
        while self.rows - int(self._counts[1]) >= RING_ROWS:
            if self._writer is None or not self._writer.process.is_alive():
                self._unbind()
                return False
            time.sleep(POLL_S / 5)
        return True

    def _unbind(self) -> None:
        self._detached, self._table, self.table_address = True, None, 0

    # ----- events -----
    def status(self, mode: str, armed: bool, landed_state: str, failsafe: str | None, event: str | None = None) -> None:
        """The commander's state, recorded when it differs from the last one recorded (or with an event
        given); event: what changed it (default: which fields changed)."""
        now = (mode, armed, landed_state, failsafe)
        if event is None:
            if now == self._status:
                return
            event = status_change(self._status, now)
        self._status = now
        self._send((topics.STATUS, self.time_ns, *now, event))

    def log_line(self, level: int, text: str) -> None:
        """A foxglove.Log line: level 1 debug, 2 info, 3 warning, 4 error, 5 fatal."""
        self._send((topics.LOG, self.time_ns, level, text, self._name))

    def mission(self, items: list[tuple[str, tuple[float, float, float], float | None, int]]) -> None:
        """The mission the vehicle holds: (kind, position m K_E, yaw rad or None, tag) per item."""
        self._send((topics.MISSION, self.time_ns, items))

    def params(self, values: dict[str, float], initial: bool) -> None:
        self._send((topics.PARAMS, self.time_ns, dict(values), initial))

    def check_params(self) -> None:
        """Log the parameters that changed since the last look (all of them the first time)."""
        values = self._registry.values()
        changed = {k: v for k, v in values.items() if self._params.get(k) != v}
        if changed:
            self.params(changed, initial=not self._params)
        self._params, self.param_version = values, self._registry.version

    # ----- to the writer -----
    def _send(self, message: tuple | None) -> None:
        """An event (or None: the end) to the writer."""
        if not self._detached:
            try:
                self._conn.send(message)
            except BrokenPipeError:
                self._unbind()

    def close(self) -> None:
        """Tell the writer the flight is over, and wait until it has completed the file; the writer then
        serves the next log. Raises if the writer failed."""
        writer, self._writer = self._writer, None
        if writer is None:
            return  # closed already
        self._final = self.rows, self.time_ns
        self._send(None)
        self._unbind()  # later steps and events of this logger go nowhere
        try:
            writer.done.recv()
        except EOFError:  # the writer died before completing the file
            writer.process.join()
            raise RuntimeError(f"flight log writer for {self.path} exited with status {writer.process.exitcode}")
        _idle_writers.setdefault(self.schema, []).append(writer)
