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
(`_writer_main`) moves bytes: shared rows and pipe in, McapWriter out. It serves one log after another in
each of its slots (`_Writer`: a ring per slot), and the logs of all its slots at once: a log does not fork a
process, and a fleet of any size has a bounded pool of them (`start_writers`), each vehicle its own file.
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
#: A pool's rings together hold at most this many bytes: a fleet's rings shrink (to MIN_RING_ROWS each), so that
#: 1000 vehicles' rings take 0.3 GB, not 2.4.
RING_BUDGET_BYTES = 256 * 1024 * 1024
MIN_RING_ROWS = 256  # 2.6 s of flight
#: Writer processes of a pool at most: the encoding of a fleet's logs needs no more cores than the machine has.
MAX_WRITER_PROCESSES = max(1, os.cpu_count() or 1)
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


def _writer_main(conn, sender, done, ring, schema: StepSchema, slots: int, ring_rows: int) -> None:
    """Write the logs of `slots` slots: ("open", slot, path, metadata), ("event", slot, event) and ("close",
    slot) come over conn; say the slot on `done` when its file is complete. Ends when the flight process is gone
    (after completing the logs in progress)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the flight, which then closes the log
    gc.disable()  # the writer makes no reference cycles: collections would only cost time
    sender.close()  # the flight process's end: without this copy, its death would not end the pipe
    views = [ring_views(_slot_buffer(ring, schema, ring_rows, k), schema, ring_rows) for k in range(slots)]
    logs: dict[int, _OpenLog] = {}
    flight_alive = True
    while flight_alive or logs:
        try:  # the events, waiting for the next look at the rings unless a batch of rows is waiting already
            while flight_alive and conn.poll(_wait_s(logs)):
                kind, slot, *fields = conn.recv()
                if kind == "open":
                    logs[slot] = _OpenLog(*views[slot], *fields, schema, ring_rows)
                elif kind == "event":
                    logs[slot].event(fields[0])
                else:
                    logs[slot].closing = True
        except EOFError:  # the flight process died: what it wrote is in the rings
            flight_alive = False
        for slot, log in list(logs.items()):
            log.drain()  # the written count is read after the close came: the flight published its last row before
            if log.closing or not flight_alive:
                log.finish()
                del logs[slot]
                if flight_alive:
                    done.send(slot)


def _wait_s(logs: dict) -> float | None:
    """How long the writer waits for an event: until one comes with no log open, not at all with a batch of rows
    waiting, else until the next look at the rings."""
    if not logs:
        return None
    return 0 if any(log.waiting() >= BATCH_ROWS for log in logs.values()) else POLL_S


def _slot_buffer(ring, schema: StepSchema, ring_rows: int, slot: int) -> memoryview:
    size = _slot_bytes(schema, ring_rows)
    return memoryview(ring)[slot * size:(slot + 1) * size]


def _slot_bytes(schema: StepSchema, ring_rows: int) -> int:
    """A slot's ring rounded up to whole pages: every ring's counts start on a cache line of their own."""
    return -(-ring_bytes(schema, ring_rows) // mmap.PAGESIZE) * mmap.PAGESIZE


class _OpenLog:
    """The writer's side of one log in progress: its MCAP file, its ring's rows encoded as they come."""

    def __init__(self, counts: np.ndarray, rows: np.ndarray, path: str, metadata: dict[str, str],
                 schema: StepSchema, ring_rows: int):
        self.counts, self.rows, self.ring_rows = counts, rows, ring_rows
        self.closing = False
        self.consumed = 0
        self.writer = writer = McapWriter(path)
        writer.start("quadstack", f"quadstack {metadata['software_version']}")
        schema_ids: dict[str, int] = {}
        self.channels = {}
        for topic, json_schema in [*((t.name, t.schema) for t in schema.topics),
                                   *((t, topics.SCHEMAS[t]) for t in EVENT_TOPICS)]:
            name = json_schema["title"]
            if name not in schema_ids:
                schema_ids[name] = writer.register_schema(name, "jsonschema", _schema_bytes(json_schema))
            self.channels[topic] = writer.register_channel(topic, "json", schema_ids[name], {})
        writer.add_metadata(topics.METADATA_NAME, metadata)
        self.encode_rows = encoder(schema).encode

    def waiting(self) -> int:
        """Rows published and not yet encoded."""
        return int(self.counts[0]) - self.consumed

    def event(self, event: tuple) -> None:
        topic, t, data = encode_event(event)
        self.writer.add_message(self.channels[topic], t, data, t)

    def drain(self) -> None:
        """Encode every row published so far, in batches of up to BATCH_ROWS, freeing them for the flight."""
        written = int(self.counts[0])
        while self.consumed < written:
            start = self.consumed % self.ring_rows
            n = min(written - self.consumed, BATCH_ROWS, self.ring_rows - start)  # not across the ring's end
            for batch in self.encode_rows(self.rows[start:start + n]):
                channel = self.channels[batch.topic]
                self.writer.add_records(channel, batch.log_times, *batch.records(channel))
            self.consumed += n
            self.counts[1] = self.consumed  # the flight may now reuse those rows

    def finish(self) -> None:
        self.writer.finish()


class _Writer:
    """A writer process of one schema's logs, with `slots` rings it shares with this process, one per log it
    writes at a time. It serves one log after another in each slot, so that a flight's log does not fork a
    process (5 ms, and copy-on-write faults in the flight loop after it)."""

    def __init__(self, schema: StepSchema, slots: int = 1, ring_rows: int = RING_ROWS):
        _load_encoder_kernels(schema)  # loaded here, inherited by the child
        ctx = multiprocessing.get_context("fork")
        # shared with the child across fork; populated now rather than faulted in page by page in flight
        self.ring = mmap.mmap(-1, slots * _slot_bytes(schema, ring_rows),
                              flags=mmap.MAP_SHARED | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)
        self.slots = [ring_views(_slot_buffer(self.ring, schema, ring_rows, k), schema, ring_rows)
                      for k in range(slots)]
        self.ring_rows = ring_rows
        receiver, self.conn = ctx.Pipe(duplex=False)
        self.done, done = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_writer_main, name="flight-log writer", daemon=True,
                                   args=(receiver, self.conn, done, self.ring, schema, slots, ring_rows))
        self.process.start()
        receiver.close()
        done.close()


#: Slots of writers between logs, by schema, as (writer, slot): this process's own (not inherited across fork).
_idle_slots: dict[StepSchema, list[tuple[_Writer, int]]] = {}
os.register_at_fork(after_in_child=_idle_slots.clear)


def _take_slot(schema: StepSchema) -> tuple[_Writer, int]:
    idle = _idle_slots.setdefault(schema, [])
    while idle:
        writer, slot = idle.pop()
        if writer.process.is_alive():
            return writer, slot
    return _Writer(schema), 0


def pool_shape(schema: StepSchema, count: int) -> tuple[int, int]:
    """(writer processes, ring rows per slot) of a pool of count slots: at most MAX_WRITER_PROCESSES, rings of
    RING_ROWS within RING_BUDGET_BYTES together, never below MIN_RING_ROWS."""
    rows = RING_BUDGET_BYTES // (max(count, 1) * schema.row_size * 8)
    return min(max(count, 1), MAX_WRITER_PROCESSES), max(MIN_RING_ROWS, min(RING_ROWS, rows))


def start_writers(schema: StepSchema, count: int = 1) -> None:
    """Have count slots for the schema's logs waiting, in a bounded pool of writer processes (pool_shape) started
    now: flight loops that open their logs later do not pay for a fork, and 1000 vehicles are not 1000 processes."""
    idle = _idle_slots.setdefault(schema, [])
    missing = count - len(idle)
    if missing <= 0:
        return
    processes, ring_rows = pool_shape(schema, missing)
    for k in range(processes):
        slots = missing // processes + (k < missing % processes)
        writer = _Writer(schema, slots, ring_rows)
        idle.extend((writer, slot) for slot in reversed(range(slots)))  # taken from the end: slot 0 first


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
    slot of a writer process of this one (`start_writers`). Parameters: all of `params` at the start, then every change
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
        self._writer, self._slot = writer, slot = _take_slot(schema)
        self._counts, self._rows = writer.slots[slot]
        self._ring_rows = writer.ring_rows
        self._counts[:] = 0  # the slot is between logs: nobody reads its ring
        self._conn = writer.conn
        self._send(("open", slot, str(self.path), dict(metadata)))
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
        return int(self._rows[(rows - 1) % self._ring_rows, self._time_column]) if rows else self._start_ns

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
        while self.rows - int(self._counts[1]) >= self._ring_rows:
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
        self._event((topics.STATUS, self.time_ns, *now, event))

    def log_line(self, level: int, text: str) -> None:
        """A foxglove.Log line: level 1 debug, 2 info, 3 warning, 4 error, 5 fatal."""
        self._event((topics.LOG, self.time_ns, level, text, self._name))

    def mission(self, items: list[tuple[str, tuple[float, float, float], float | None, int]]) -> None:
        """The mission the vehicle holds: (kind, position m K_E, yaw rad or None, tag) per item."""
        self._event((topics.MISSION, self.time_ns, items))

    def params(self, values: dict[str, float], initial: bool) -> None:
        self._event((topics.PARAMS, self.time_ns, dict(values), initial))

    def check_params(self) -> None:
        """Log the parameters that changed since the last look (all of them the first time)."""
        values = self._registry.values()
        changed = {k: v for k, v in values.items() if self._params.get(k) != v}
        if changed:
            self.params(changed, initial=not self._params)
        self._params, self.param_version = values, self._registry.version

    # ----- to the writer -----
    def _event(self, event: tuple) -> None:
        self._send(("event", self._slot, event))

    def _send(self, message: tuple) -> None:
        """A message of this log's slot to the writer."""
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
        self._send(("close", self._slot))
        self._unbind()  # later steps and events of this logger go nowhere
        try:
            done = writer.done.recv()  # the flight process closes one log at a time: this slot's
        except EOFError:  # the writer died before completing the file
            writer.process.join()
            raise RuntimeError(f"flight log writer for {self.path} exited with status {writer.process.exitcode}")
        assert done == self._slot, f"the writer completed slot {done}, not this log's {self._slot}"
        _idle_slots.setdefault(self.schema, []).append((writer, self._slot))
