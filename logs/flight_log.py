"""The on-board flight log: one MCAP file of logs/topics.py's messages per flight, filled from the flight loop.

Flight side (`FlightLogger`): after each control step, `step` copies the step's arrays into the next float64
row of a ring in memory shared with a writer process, in one compiled call (the columns are `ROW`, defined
once below), and publishes the row by advancing the ring's written count. Nothing else happens per step: no
system call and no wake-up of the writer, which looks at the ring every POLL_S on its own (the flight waits
only if the writer is RING_ROWS rows behind). Events (status, log lines, mission, parameters) are rare and
go over a pipe at once. A flight process that dies loses no row: the writer drains the ring and completes
the file.

Writer side: `encode_rows` and `encode_event` (pure) turn rows and events into JSON messages. Rows are
encoded in batches of up to BATCH_ROWS (logs/json_batch.py): orjson formats all of a batch's numbers in two
calls, each number once, a compiled pass finds each one's text, and another lays out each topic's messages
as MCAP records, template parts and number texts in turn. The process (`_writer_main`) moves bytes: shared
rows and pipe in, McapWriter out. It serves one log after another (`_Writer`): a log does not fork a process.

Rows start at the first step with an estimate (the estimator starts at the first positioning sample). Every
per-step topic then has one message per logged step, log_time = the step's simulated time (ns).
"""

import functools
import gc
import importlib.metadata
import mmap
import multiprocessing
import os
import signal
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import NamedTuple

import numpy as np
import orjson
from numba import carray, njit, types

from flightstack.estimation.estimator import Estimate
from flightstack.navigator import Phase
from flightstack.onboard import OUT_ATT_REF, OUT_LIFT, OUT_TORQUE
from flightstack.params import ParamRegistry
from frames.rotations import eulers_from_quats, quats_from_eulers
from logs import topics
from logs.json_batch import (
    HOLE,
    Field,
    FieldTable,
    Template,
    choice_field,
    elements,
    nullable_rows_field,
    record_payloads,
    rows_field,
)
from logs.mcap_writer import McapWriter
from logs.native import float64_pointer, int64_pointer, load_acquire, store_release
from sim import dynamics

NS = 1_000_000_000
RING_ROWS = 2048  # rows in the shared ring: 2.4 MB, 20 s of flight, which absorb the writer's stalls
POLL_S = 0.005  # s of wall time between the writer's looks at the ring; it encodes what it finds ...
BATCH_ROWS = 256  # ... up to this many rows at a time (its fixed costs are per batch, about 0.1 ms)
ESTIMATE_FIELDS = ("position", "velocity", "attitude", "omega", "gyro_bias", "accel_bias")  # what ESTIMATE holds

#: The row: (name, columns). First the step's scalars, then the arrays `_bind` gathers (views of the world's
#: and the flight stack's arrays, in this order), then the two arrays handed over each step.
ROW_FIELDS = (
    ("time_ns", 1),  # simulated time at the end of the step, ns
    ("state", 1),  # 0 disarmed, 1 armed and idling (no navigator), 2 + PHASES.index(phase): cascades ran
    ("active_tag", 1),  # tag of the navigator item being flown to; -1: none
    ("pose_time_ns", 1),  # time of the pose fed this step; -1: none
    ("pose_external", 1),  # 1: that pose came over MAVLink
    ("power_time_ns", 1),  # time of the power-module sample fed this step; -1: none
    ("power", 2),  # its voltage (V) and current (A)
    # gathered
    ("truth", dynamics.STATE_SIZE),  # World.state (sim.dynamics layout)
    ("ekf1_state", 6),
    ("ekf1_covariance", 6),  # diagonal
    ("ekf1_innovation", 3),  # NaN: no pose this step
    ("ekf2_state", 9),
    ("ekf2_covariance", 9),
    ("ekf2_innovation", 3),
    *((f"estimate_{name}", 3) for name in ESTIMATE_FIELDS),  # StateEstimator.out rows
    ("imu", 6),  # StateEstimator.inputs: gyro, accel (K_s)
    ("pose", 6),  # the pose's position and attitude (valid when pose_time_ns >= 0)
    ("control", 11),  # FlightStack.out (OUT_* layout), valid when state >= 2
    ("speed_ref", 4),  # Omega_d (rad/s), valid when state >= 2
    ("prefilter", 12),  # Prefilter.state (3, 4), row-major
    ("target", 4),  # FlightStack.target, valid when state >= 2
    # per step
    ("tachometer", 4),  # measured rotor speeds (rad/s)
    ("volts", 4),  # motor voltages applied (V)
)


def _layout(fields) -> tuple[dict[str, slice], int]:
    out, k = {}, 0
    for name, size in fields:
        out[name] = slice(k, k + size)
        k += size
    return out, k


ROW, ROW_SIZE = _layout(ROW_FIELDS)
PHASES = tuple(Phase)
_NO_POWER = (-1, 0.0, 0.0)  # (time_ns, voltage, current) when no power-module sample came this step


def gathered_views(vehicle) -> list[np.ndarray]:
    """The 1-D views of a LockstepVehicle's arrays that a row gathers, ROW_FIELDS from truth to target (the
    estimator's exist from its first positioning sample on)."""
    stack, est = vehicle.stack, vehicle.stack.estimator
    s = est.state
    return [vehicle.world.state, s.x1, np.diagonal(s.p1), s.innovation1, s.x2, np.diagonal(s.p2), s.innovation2,
            *(est.out[Estimate._fields.index(name)] for name in ESTIMATE_FIELDS), est.inputs[0:6],
            est.inputs[6:12], stack.out, stack.memory.speed_ref, stack.prefilter.state.reshape(-1), stack.target]


# ----- the shared ring -----
#: The ring's layout: the written count (rows the flight has published, int64) at byte 0, the consumed count
#: (rows the writer has encoded) at byte 64, a cache line apart so that the two processes' stores do not
#: contend for one line; then RING_ROWS rows of ROW_SIZE float64. Row r lives in row slot r % RING_ROWS.
WRITTEN_AT, CONSUMED_AT, ROWS_AT = 0, 64, 128
_ROW_BYTES = ROW_SIZE * 8
RING_BYTES = ROWS_AT + RING_ROWS * _ROW_BYTES


_F8 = types.Array(types.float64, 1, "C", readonly=True)


@njit(types.int64(types.int64, _F8, _F8, *[types.int64] * 6, types.float64, types.float64), cache=True)
def _publish_row(table, tachometer, volts, time_ns, state, tag, pose_time_ns, pose_external, power_time_ns,
                 voltage, current):
    """Write the next row of the ring (the step's scalars, the gathered arrays, tachometer and volts, in
    ROW_FIELDS order) and publish it; returns the rows written so far, or -1 if the ring is full.

    table: the address of an int64 table that the caller keeps alive: the ring's address, the number m of
    gathered arrays, then m triples (address, size, stride in elements) of float64 arrays. Addresses in one
    table instead of arguments: numba converts an argument in 20-75 ns, about the cost of the whole copy.
    """
    head = carray(int64_pointer(table), 2)
    ring, gathered = head[0], head[1]
    written = carray(int64_pointer(ring + WRITTEN_AT), 1)[0]  # only this process writes it
    if written - load_acquire(ring + CONSUMED_AT) >= RING_ROWS:
        return -1
    row = carray(float64_pointer(ring + ROWS_AT + (written % RING_ROWS) * _ROW_BYTES), ROW_SIZE)
    row[0] = time_ns
    row[1] = state
    row[2] = tag
    row[3] = pose_time_ns
    row[4] = pose_external
    row[5] = power_time_ns
    row[6] = voltage
    row[7] = current
    gather = carray(int64_pointer(table + 16), (gathered, 3))
    i = 8
    for g in range(gathered):
        size, stride = gather[g, 1], gather[g, 2]
        src = carray(float64_pointer(gather[g, 0]), (size - 1) * stride + 1)
        for j in range(size):
            row[i + j] = src[j * stride]
        i += size
    for j in range(4):
        row[i + j] = tachometer[j]
        row[i + 4 + j] = volts[j]
    store_release(ring + WRITTEN_AT, written + 1)
    return written + 1


#: _publish_row's compiled entry point: the dispatcher would resolve the 11 argument types on every call
#: (0.3 us); the signature is declared, and `FlightLogger.step` passes exactly those types (ints, C-contiguous
#: float64 arrays, floats; an int converts in about 10 ns, to a float64 in 30).
_publish_row_compiled = _publish_row.overloads[_publish_row.signatures[0]].entry_point


# ----- rows -> JSON (pure) -----
_S, _A = HOLE, [HOLE]  # a scalar hole; an array hole
_TRUTH = Template({"simulation_truth": True, "position": _A, "velocity": _A, "quaternion": _A, "attitude": _A,
                   "omega": _A, "rotor_speeds": _A})
_IMU = Template({"gyro": _A, "accel": _A})
_TACHOMETER = Template({"rotor_speeds": _A})
_EKF = Template({"state": _A, "covariance_diagonal": _A, "innovation": _S})
_ESTIMATE = Template(dict.fromkeys(ESTIMATE_FIELDS, _A))
_REFERENCE = Template({"target": _A, "active_tag": _S, "phase": _S, "filtered": [_A, _A, _A]})
_CONTROL = Template({"lift": _S, "torque": _A, "attitude_ref": _A, "rotor_speed_ref": _A, "volts": _A})
_STAMP = {"sec": _S, "nsec": _S}
_XYZ, _XYZW = {k: _S for k in "xyz"}, {k: _S for k in "xyzw"}
_POSE = Template({"timestamp": _STAMP, "frame_id": topics.WORLD_FRAME,
                  "pose": {"position": _XYZ, "orientation": _XYZW}})
_TF = Template({"timestamp": _STAMP, "parent_frame_id": topics.WORLD_FRAME, "child_frame_id": _S,
                "translation": _XYZ, "rotation": _XYZW})
_TF_CHILDREN = [orjson.dumps(topics.BODY_FRAME), orjson.dumps(topics.TRUTH_FRAME)]
_POSITIONING = Template({"position": _A, "attitude": _A, "external": _S})
_POWER = Template({"voltage": _S, "current": _S})
_PHASE_JSON = [b"null", b"null"] + [orjson.dumps(p.value) for p in PHASES]  # by row state
_BOOLEAN_JSON = [b"false", b"true"]


#: The numbers the per-step topics print, as one float32 matrix per batch that orjson formats in one call
#: (each number once, though the Foxglove poses and transforms repeat the estimate's and the truth's): the
#: row's columns named here, then the derived ones. _F[name]: a quantity's columns in that matrix.
_ROW_FLOATS = ("truth", "imu", "tachometer", "ekf1_state", "ekf1_covariance", "ekf2_state", "ekf2_covariance",
               *(f"estimate_{name}" for name in ESTIMATE_FIELDS), "prefilter", "volts")
_DERIVED_FLOATS = (("truth_attitude", 3), ("body_quaternion", 4), ("target", 4), ("control", 7), ("speed_ref", 4))
_F, _FLOATS = _layout([(name, ROW[name].stop - ROW[name].start) for name in _ROW_FLOATS] + list(_DERIVED_FLOATS))
_FLOAT_SOURCE = np.concatenate([np.arange(ROW[name].start, ROW[name].stop) for name in _ROW_FLOATS])
_CONTROL_COLUMNS = slice(OUT_LIFT, OUT_ATT_REF.stop)  # lift, torque, attitude_ref (the "control" columns)
assert (OUT_TORQUE.start, OUT_ATT_REF.start) == (OUT_LIFT + 1, OUT_LIFT + 4)


class Batch(NamedTuple):
    """The messages of one topic from a block of rows: the template's holes filled, message i's hole k with
    buffer[starts[k, i]:ends[k, i]], one message per log time."""

    topic: str
    log_times: np.ndarray  # int64 ns
    template: Template
    buffer: np.ndarray  # uint8
    starts: np.ndarray  # (holes, messages) int64
    ends: np.ndarray

    def records(self, channel_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The MCAP Message records (uint8, laid end to end) and their offsets: McapWriter.add_records' input."""
        return self.template.frame_table(self.buffer, self.starts, self.ends, channel_id, self.log_times)

    def payloads(self) -> list[bytes]:
        return record_payloads(*self.records(0))


def _fields_batch(topic: str, log_times: np.ndarray, template: Template, fields: list[Field]) -> Batch:
    return Batch(topic, log_times, template, *FieldTable.of(fields))


def encode_rows(rows: np.ndarray) -> list[Batch]:
    """The messages of a block of rows (n, ROW_SIZE), a Batch per topic: the per-step topics with one message
    per row (TF two: the estimate's, then the truth's), POSITIONING and POWER one per sample fed."""
    n = len(rows)
    time_ns = rows[:, ROW["time_ns"].start].astype(np.int64)
    state = rows[:, ROW["state"].start].astype(np.int64)
    running = (state >= 2)[:, None]  # the cascades and the navigator ran this step
    values = np.empty((n, _FLOATS), np.float32)
    values[:, :len(_FLOAT_SOURCE)] = rows[:, _FLOAT_SOURCE]
    quaternion = np.ascontiguousarray(rows[:, ROW["truth"]][:, dynamics.QUAT])
    values[:, _F["truth_attitude"]] = eulers_from_quats(quaternion)
    values[:, _F["body_quaternion"]] = quats_from_eulers(np.ascontiguousarray(rows[:, ROW["estimate_attitude"]]))
    hold = rows[:, ROW["prefilter"]][:, 0:4]  # the filtered reference's position and yaw: held with no navigator
    values[:, _F["target"]] = np.where(running, rows[:, ROW["target"]], hold)
    values[:, _F["control"]] = np.where(running, rows[:, ROW["control"]][:, _CONTROL_COLUMNS], 0.0)
    values[:, _F["speed_ref"]] = np.where(running, rows[:, ROW["speed_ref"]], 0.0)
    table = FieldTable()
    numbers = table.add(elements(values))  # row of values' column 0
    ints = table.add(elements(np.stack([time_ns // NS, time_ns % NS, rows[:, ROW["active_tag"].start].astype(np.int64)],
                                       axis=1)))
    sec, nsec, tag = ((ints + k, ints + k) for k in range(3))  # holes: (first row, last row)

    def quantity(name: str, part: slice = slice(None)) -> tuple[int, int]:
        """A hole of a quantity's columns (or of a part of them), "v,...,v": its first and last table rows."""
        columns = range(_F[name].start, _F[name].stop)[part]
        return numbers + columns[0], numbers + columns[-1]

    def number(name: str, k: int) -> tuple[int, int]:
        return quantity(name, slice(k, k + 1))

    def field(f: Field) -> tuple[int, int]:
        row = table.add(f)
        return row, row

    q = dynamics.QUAT.start
    estimate_pose = [number("estimate_position", k) for k in range(3)] + [number("body_quaternion", k) for k in (1, 2, 3, 0)]
    truth_pose = [number("truth", k) for k in range(3)] + [number("truth", q + k) for k in (1, 2, 3, 0)]
    holes = {
        topics.TRUTH: (_TRUTH, [quantity("truth", dynamics.POS), quantity("truth", dynamics.VEL),
                                quantity("truth", dynamics.QUAT), quantity("truth_attitude"),
                                quantity("truth", dynamics.OMEGA), quantity("truth", dynamics.ROTORS)]),
        topics.IMU: (_IMU, [quantity("imu", slice(0, 3)), quantity("imu", slice(3, 6))]),
        topics.TACHOMETER: (_TACHOMETER, [quantity("tachometer")]),
        **{topic: (_EKF, [quantity(ekf + "_state"), quantity(ekf + "_covariance"),
                          field(nullable_rows_field(rows[:, ROW[ekf + "_innovation"]]))])
           for topic, ekf in ((topics.EKF1, "ekf1"), (topics.EKF2, "ekf2"))},
        topics.ESTIMATE: (_ESTIMATE, [quantity(f"estimate_{name}") for name in ESTIMATE_FIELDS]),
        topics.REFERENCE: (_REFERENCE, [quantity("target"), tag, field(choice_field(_PHASE_JSON, state)),
                                        *(quantity("prefilter", slice(4 * k, 4 * k + 4)) for k in range(3))]),
        topics.CONTROL: (_CONTROL, [number("control", 0), quantity("control", slice(1, 4)),
                                    quantity("control", slice(4, 7)), quantity("speed_ref"), quantity("volts")]),
        topics.POSE: (_POSE, [sec, nsec, *estimate_pose]),
        topics.TRUTH_POSE: (_POSE, [sec, nsec, *truth_pose]),
    }
    tf = [[sec, nsec, field(choice_field(_TF_CHILDREN, np.full(n, k))), *pose]
          for k, pose in enumerate((estimate_pose, truth_pose))]
    buffer, starts, ends = table.arrays()
    out = []
    for topic, (template, pairs) in holes.items():
        first, last = zip(*pairs)
        out.append(Batch(topic, time_ns, template, buffer, starts[list(first)], ends[list(last)]))
    tf_starts, tf_ends = np.empty((len(tf[0]), 2 * n), np.int64), np.empty((len(tf[0]), 2 * n), np.int64)
    for k, pairs in enumerate(tf):  # the estimate's transform, then the truth's, at each step
        first, last = zip(*pairs)
        tf_starts[:, k::2], tf_ends[:, k::2] = starts[list(first)], ends[list(last)]
    out.append(Batch(topics.TF, np.repeat(time_ns, 2), _TF, buffer, tf_starts, tf_ends))

    fed = rows[:, ROW["pose_time_ns"].start] >= 0
    if fed.any():
        pose = rows[fed][:, ROW["pose"]]
        out.append(_fields_batch(topics.POSITIONING, rows[fed, ROW["pose_time_ns"].start].astype(np.int64),
                                 _POSITIONING, [rows_field(pose[:, 0:3]), rows_field(pose[:, 3:6]),
                                                choice_field(_BOOLEAN_JSON, rows[fed, ROW["pose_external"].start] > 0)]))
    fed = rows[:, ROW["power_time_ns"].start] >= 0
    if fed.any():
        power = rows[fed][:, ROW["power"]]
        out.append(_fields_batch(topics.POWER, rows[fed, ROW["power_time_ns"].start].astype(np.int64), _POWER,
                                 [rows_field(power[:, 0]), rows_field(power[:, 1])]))
    return out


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
def _ring_views(ring) -> tuple[np.ndarray, np.ndarray]:
    """The ring's (2,) int64 counts view (written, consumed) and its (RING_ROWS, ROW_SIZE) rows."""
    counts = np.ndarray((2,), np.int64, ring, WRITTEN_AT, (CONSUMED_AT - WRITTEN_AT,))
    return counts, np.ndarray((RING_ROWS, ROW_SIZE), np.float64, ring, ROWS_AT)


def _writer_main(conn, sender, done, ring) -> None:
    """Write one log after another: each starts with its (path, metadata) over conn; say on `done` when its
    file is complete. Ends when the flight process is gone (after completing the log in progress)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the flight, which then closes the log
    gc.disable()  # the writer makes no reference cycles: collections would only cost time
    sender.close()  # the flight process's end: without this copy, its death would not end the pipe
    counts, rows = _ring_views(ring)
    while True:
        try:
            path, metadata = conn.recv()
        except EOFError:
            return
        flight_alive = _write_log(conn, counts, rows, path, metadata)
        done.send(True)
        if not flight_alive:
            return


def _write_log(conn, counts: np.ndarray, rows: np.ndarray, path: str, metadata: dict[str, str]) -> bool:
    """Write the flight's events as they come over conn and the ring's rows in batches, until None comes (or
    the flight process is gone: its rows are all in the ring); complete the file. False: the flight is gone."""
    writer = McapWriter(path)
    writer.start("quadstack", f"quadstack {metadata['software_version']}")
    schema_ids: dict[str, int] = {}
    channels = {}
    for topic in topics.SCHEMAS:
        name = topics.schema_name(topic)
        if name not in schema_ids:
            schema_ids[name] = writer.register_schema(name, "jsonschema", topics.schema_bytes(topic))
        channels[topic] = writer.register_channel(topic, "json", schema_ids[name], {})
    writer.add_metadata(topics.METADATA_NAME, metadata)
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
    """A writer process and the ring it shares with this process. It serves one log after another, so that
    a flight's log does not fork a process (5 ms, and copy-on-write faults in the flight loop after it)."""

    def __init__(self):
        _load_encoder_kernels()  # loaded here, inherited by the child
        ctx = multiprocessing.get_context("fork")
        # shared with the child across fork; populated now rather than faulted in page by page in flight
        self.ring = mmap.mmap(-1, RING_BYTES, flags=mmap.MAP_SHARED | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)
        self.counts, self.rows = _ring_views(self.ring)
        receiver, self.conn = ctx.Pipe(duplex=False)
        self.done, done = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_writer_main, name="flight-log writer", daemon=True,
                                   args=(receiver, self.conn, done, self.ring))
        self.process.start()
        receiver.close()
        done.close()


_idle_writers: list[_Writer] = []  # writers between logs, this process's own (not inherited across fork)
os.register_at_fork(after_in_child=_idle_writers.clear)


def _take_writer() -> _Writer:
    while _idle_writers:
        writer = _idle_writers.pop()
        if writer.process.is_alive():
            return writer
    return _Writer()


def start_writers(count: int = 1) -> None:
    """Have count writer processes waiting for logs (start the missing ones now): flight loops that open
    their logs later do not pay for the fork."""
    while len(_idle_writers) < count:
        _idle_writers.append(_Writer())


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


def log_level(severity: int) -> int:
    """foxglove.Log level of a MAV_SEVERITY: emergency, alert, critical -> 5 fatal, error -> 4, warning -> 3,
    notice, info -> 2, debug -> 1."""
    return (5, 5, 5, 4, 3, 2, 2, 1)[min(max(severity, 0), 7)]


def software_version() -> str:
    return importlib.metadata.version("quadstack")


@functools.cache
def _load_encoder_kernels() -> None:
    """Load the encoder's numba kernels in this process, once: forked writers inherit them (each would
    otherwise load them from numba's cache, 20 ms)."""
    for batch in encode_rows(np.zeros((1, ROW_SIZE))):
        batch.payloads()


class FlightLogger:
    """Logs one flight of one vehicle to the MCAP file `path` (topics.py's contract), written by a writer
    process of this one (`start_writers`). Parameters: all of `registry` at the start, then every change `step`
    sees."""

    def __init__(self, path: str | Path, seed: int, vehicle_id: int, parameter_file: str | Path | None,
                 registry: ParamRegistry, start_ns: int = 0, name: str | None = None):
        """start_ns: simulated time of the start (events before the first step carry it); name: the log
        lines' source (default vehicle-{vehicle_id})."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._start_ns = start_ns
        self._name = name or f"vehicle-{vehicle_id}"
        self._registry = registry
        self._params: dict[str, float] = {}
        self._param_version = -1
        self._detached = False  # the writer died (the flight goes on unlogged; close() reports it) or the log closed
        self._final: tuple[int, int] | None = None  # (rows, time_ns) once closed: the ring serves other logs then
        self._table: np.ndarray | None = None  # see _bind
        self._views: list[np.ndarray] = []
        self._nav = self._index = self._phase = None  # the navigator, item and phase of the last row ...
        self._nav_state = (0, -1)  # ... and its row state and active tag
        self._status: tuple | None = None  # the last status recorded
        metadata = {"seed": str(seed), "software_version": software_version(), "vehicle_id": str(vehicle_id),
                    "parameter_file": "" if parameter_file is None else str(parameter_file),
                    "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        self._writer = writer = _take_writer()
        writer.counts[:] = 0  # the writer is between logs: nobody reads the ring
        self._counts, self._rows, self._conn = writer.counts, writer.rows, writer.conn
        self._send((str(self.path), metadata))
        self._check_params()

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
        return int(self._rows[(rows - 1) % RING_ROWS, 0]) if rows else self._start_ns

    # ----- per step -----
    def _bind(self, vehicle) -> None:
        """The table `_publish_row` reads: the ring, then the vehicle's arrays. The world and the flight stack
        allocate them once and update them in place (their kernels write into them), so the table stays
        current; self._views keeps them alive."""
        self._views = gathered_views(vehicle)
        self._table = np.array([self._rows.ctypes.data - ROWS_AT, len(self._views),
                                *(x for v in self._views for x in (v.ctypes.data, v.size, v.strides[0] // 8))], np.int64)
        self._table_address = self._table.ctypes.data

    def step(self, vehicle) -> None:
        """Log the control step the LockstepVehicle has just run (nothing before its estimator starts)."""
        stack = vehicle.stack
        if self._table is None:
            if stack.estimator.state is None or self._detached:
                return
            self._bind(vehicle)
        nav = stack.navigator
        if nav is None:
            state, tag = stack.armed, -1
        elif nav is self._nav and nav.index == self._index and nav.phase is self._phase:
            state, tag = self._nav_state
        else:  # the navigator moved on: what the row says of it, found once (PHASES.index searches the phases)
            self._nav, self._index, self._phase, items = nav, nav.index, nav.phase, nav.items
            state, tag = self._nav_state = (2 + PHASES.index(nav.phase),
                                            items[nav.index].tag if nav.index < len(items) else -1)
        pose, power = vehicle.pose, vehicle.power
        if power is None:
            power = _NO_POWER
        while _publish_row_compiled(self._table_address, stack.last_rotor_speeds, vehicle.volts, vehicle.world.time_ns,
                                    state, tag, -1 if pose is None else pose.time_ns, vehicle.pose_external, power[0],
                                    power[1], power[2]) < 0:
            if not self._await_room():
                return
        if self._registry.version != self._param_version:
            self._check_params()

    def _await_room(self) -> bool:
        """The ring is full: wait for the writer to free a row; False if it is gone (the flight goes on
        unlogged)."""
        while self.rows - int(self._counts[1]) >= RING_ROWS:
            if self._writer is None or not self._writer.process.is_alive():
                self._detached, self._table = True, None
                return False
            time.sleep(POLL_S / 5)
        return True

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

    def mission(self, items) -> None:
        """The mission the vehicle holds (flightstack.mission.MissionItem list, K_E)."""
        self._send((topics.MISSION, self.time_ns, [
            (it.kind.value, tuple(map(float, it.position)), None if it.yaw != it.yaw else float(it.yaw), int(it.tag))
            for it in items]))

    def params(self, values: dict[str, float], initial: bool) -> None:
        self._send((topics.PARAMS, self.time_ns, dict(values), initial))

    def _check_params(self) -> None:
        values = self._registry.values()
        changed = {k: v for k, v in values.items() if self._params.get(k) != v}
        if changed:
            self.params(changed, initial=not self._params)
        self._params, self._param_version = values, self._registry.version

    # ----- to the writer -----
    def _send(self, message: tuple | None) -> None:
        """An event (or None: the end) to the writer."""
        if not self._detached:
            try:
                self._conn.send(message)
            except BrokenPipeError:
                self._detached, self._table = True, None

    def close(self) -> None:
        """Tell the writer the flight is over, and wait until it has completed the file; the writer then
        serves the next log. Raises if the writer failed."""
        writer, self._writer = self._writer, None
        if writer is None:
            return  # closed already
        self._final = self.rows, self.time_ns
        self._send(None)
        self._detached, self._table = True, None  # later steps and events of this logger go nowhere
        try:
            writer.done.recv()
        except EOFError:  # the writer died before completing the file
            writer.process.join()
            raise RuntimeError(f"flight log writer for {self.path} exited with status {writer.process.exitcode}")
        _idle_writers.append(writer)
