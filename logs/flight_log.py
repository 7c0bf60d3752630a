"""The on-board flight log: one MCAP file of logs/topics.py's messages per flight, filled from the flight loop.

Flight side (`FlightLogger`): after each control step, `step` copies the step's arrays into the next float64
row of a block in one compiled call (the columns are `ROW`, defined once below); events (status, log lines,
mission, parameters) are queued as small tuples. The blocks are a ring of SLOTS in memory shared with the
writer process: when a block is full, or SEND_INTERVAL_S of wall time after the last send, its slot number,
row count and the queued events go over a pipe, and the next free slot is taken (waiting only if the writer
is SLOTS blocks behind). A crash loses at most that interval plus the writer's own 1 s flush.

Writer side: `encode_rows` and `encode_event` (pure) turn rows and events into JSON messages. A block is
encoded a field at a time (logs/json_batch.py): orjson formats the field's column block in one call, and a
compiled pass lays out each topic's messages as MCAP records, template parts and field texts in turn. The
process (`_writer_main`) moves bytes: shared rows and pipe in, McapWriter out.

Rows start at the first step with an estimate (the estimator starts at the first positioning sample). Every
per-step topic then has one message per logged step, log_time = the step's simulated time (ns).
"""

import functools
import gc
import importlib.metadata
import mmap
import multiprocessing
import signal
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import NamedTuple

import numpy as np
import orjson
from numba import carray, njit, types
from numba.extending import intrinsic

from flightstack.estimation.estimator import Estimate
from flightstack.navigator import Phase
from flightstack.onboard import OUT_ATT_REF, OUT_LIFT, OUT_TORQUE
from flightstack.params import ParamRegistry
from frames.rotations import eulers_from_quats, quats_from_eulers
from logs import topics
from logs.json_batch import HOLE, Field, Template, choice_field, nullable_rows_field, rows_field
from logs.mcap_writer import McapWriter
from sim import dynamics

NS = 1_000_000_000
BLOCK_ROWS = 256  # rows per block: 2.56 s of flight (the writer's fixed costs are per block, the close waits for one)
SLOTS = 8  # blocks in the shared ring: 2.4 MB, 20 s of flight, which absorb the writer's stalls
SEND_INTERVAL_S = 0.25  # s of wall time: a block is sent at least this often while rows come in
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


@intrinsic
def _float64_pointer(typingctx, address):
    """The int64 address as a float64 pointer, for carray (addresses of arrays the caller keeps alive)."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))
    return types.CPointer(types.float64)(types.int64), codegen


_F8_ROWS, _F8 = types.Array(types.float64, 2, "C"), types.Array(types.float64, 1, "C", readonly=True)


@njit(types.void(_F8_ROWS, types.int64, types.Array(types.int64, 2, "C"), _F8, _F8, *[types.float64] * 8), cache=True)
def _fill_row(block, k, gather, tachometer, volts, time_ns, state, tag, pose_time_ns, pose_external,
              power_time_ns, voltage, current):
    """Row k of block <- the step's scalars, the gathered arrays, tachometer and volts (ROW_FIELDS order).

    gather: (m, 3) int64 rows (address, size, stride in elements) of float64 arrays that the caller keeps
    alive. One table instead of one argument per array: numba's per-argument cost (about 60 ns per array)
    would otherwise be most of the logging's cost in the flight loop.
    """
    row = block[k]
    row[0] = time_ns
    row[1] = state
    row[2] = tag
    row[3] = pose_time_ns
    row[4] = pose_external
    row[5] = power_time_ns
    row[6] = voltage
    row[7] = current
    i = 8
    for g in range(gather.shape[0]):
        size, stride = gather[g, 1], gather[g, 2]
        src = carray(_float64_pointer(gather[g, 0]), (size - 1) * stride + 1)
        for j in range(size):
            row[i + j] = src[j * stride]
        i += size
    for j in range(4):
        row[i + j] = tachometer[j]
        row[i + 4 + j] = volts[j]


#: _fill_row's compiled entry point: the dispatcher would resolve the 13 argument types on every call
#: (0.3 us, a quarter of a logged step's cost); the signature is declared, and `FlightLogger.step` passes
#: exactly those types (C-contiguous float64 arrays, numbers the entry point converts to float64).
_fill_row_compiled = _fill_row.overloads[_fill_row.signatures[0]].entry_point


# ----- rows -> JSON (pure) -----
_S, _A = HOLE, [HOLE]  # a scalar hole; an array hole
_TRUTH = Template({"simulation_truth": True, "position": _A, "velocity": _A, "quaternion": _A, "attitude": _A,
                   "omega": _A, "rotor_speeds": _A})
_IMU = Template({"gyro": _A, "accel": _A})
_TACHOMETER = Template({"rotor_speeds": _A})
_EKF = Template({"state": _A, "covariance_diagonal": _A, "innovation": _S})
_ESTIMATE = Template(dict.fromkeys(ESTIMATE_FIELDS, _A))
_REFERENCE = Template({"target": _A, "active_tag": _S, "phase": _S, "filtered": [_A]})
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


class Batch(NamedTuple):
    """The messages of one topic from a block of rows: template filled with fields, one message per log time."""

    topic: str
    log_times: np.ndarray  # int64 ns
    template: Template
    fields: list[Field]

    def payloads(self) -> list[bytes]:
        return self.template.payloads(self.fields)


def _pose_fields(head: list[Field], position, quaternion) -> list[Field]:
    """A Foxglove pose's or transform's holes: head (sec, nsec, and a transform's child frame), x, y, z, then
    the quaternion's x, y, z, w."""
    return head + [rows_field(position[:, k]) for k in range(3)] + [rows_field(quaternion[:, k]) for k in (1, 2, 3, 0)]


def _interleave(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty((2 * len(a),) + a.shape[1:], a.dtype)
    out[0::2], out[1::2] = a, b
    return out


def encode_rows(rows: np.ndarray) -> list[Batch]:
    """The messages of a block of rows (n, ROW_SIZE), a Batch per topic: the per-step topics with one message
    per row (TF two: the estimate's, then the truth's), POSITIONING and POWER one per sample fed."""
    col = {name: rows[:, s] for name, s in ROW.items()}
    time_ns = col["time_ns"][:, 0].astype(np.int64)
    stamp = [rows_field(time_ns // NS), rows_field(time_ns % NS)]
    state = col["state"][:, 0].astype(np.int64)
    running = (state >= 2)[:, None]  # the cascades and the navigator ran this step
    out = []

    truth = col["truth"]
    quat = np.ascontiguousarray(truth[:, dynamics.QUAT])
    out.append(Batch(topics.TRUTH, time_ns, _TRUTH, [
        rows_field(truth[:, dynamics.POS]), rows_field(truth[:, dynamics.VEL]), rows_field(quat),
        rows_field(eulers_from_quats(quat)), rows_field(truth[:, dynamics.OMEGA]), rows_field(truth[:, dynamics.ROTORS])]))
    imu = col["imu"]
    out.append(Batch(topics.IMU, time_ns, _IMU, [rows_field(imu[:, 0:3]), rows_field(imu[:, 3:6])]))
    out.append(Batch(topics.TACHOMETER, time_ns, _TACHOMETER, [rows_field(col["tachometer"])]))

    for topic, ekf in ((topics.EKF1, "ekf1"), (topics.EKF2, "ekf2")):
        out.append(Batch(topic, time_ns, _EKF, [rows_field(col[ekf + "_state"]), rows_field(col[ekf + "_covariance"]),
                                                 nullable_rows_field(col[ekf + "_innovation"])]))
    position, attitude = col["estimate_position"], col["estimate_attitude"]
    out.append(Batch(topics.ESTIMATE, time_ns, _ESTIMATE, [rows_field(col[f"estimate_{name}"]) for name in ESTIMATE_FIELDS]))

    filtered = col["prefilter"].reshape(-1, 3, 4)
    target = np.where(running, col["target"], filtered[:, 0, :])  # no navigator: the reference holds
    out.append(Batch(topics.REFERENCE, time_ns, _REFERENCE, [
        rows_field(target), rows_field(col["active_tag"][:, 0].astype(np.int64)), choice_field(_PHASE_JSON, state),
        rows_field(filtered)]))
    control = np.where(running, col["control"], 0.0)
    out.append(Batch(topics.CONTROL, time_ns, _CONTROL, [
        rows_field(control[:, OUT_LIFT]), rows_field(control[:, OUT_TORQUE]), rows_field(control[:, OUT_ATT_REF]),
        rows_field(np.where(running, col["speed_ref"], 0.0)), rows_field(col["volts"])]))

    body_quat = quats_from_eulers(np.ascontiguousarray(attitude))
    true_position = truth[:, dynamics.POS]
    out.append(Batch(topics.POSE, time_ns, _POSE, _pose_fields(stamp, position, body_quat)))
    out.append(Batch(topics.TRUTH_POSE, time_ns, _POSE, _pose_fields(stamp, true_position, quat)))
    both = np.repeat(time_ns, 2)
    out.append(Batch(topics.TF, both, _TF, _pose_fields(
        [rows_field(both // NS), rows_field(both % NS), choice_field(_TF_CHILDREN, np.arange(len(both)) % 2)],
        _interleave(position, true_position), _interleave(body_quat, quat))))
    fed = col["pose_time_ns"][:, 0] >= 0
    if fed.any():
        out.append(Batch(topics.POSITIONING, col["pose_time_ns"][fed, 0].astype(np.int64), _POSITIONING, [
            rows_field(col["pose"][fed, 0:3]), rows_field(col["pose"][fed, 3:6]),
            choice_field(_BOOLEAN_JSON, col["pose_external"][fed, 0] > 0)]))
    fed = col["power_time_ns"][:, 0] >= 0
    if fed.any():
        power = col["power"][fed]
        out.append(Batch(topics.POWER, col["power_time_ns"][fed, 0].astype(np.int64), _POWER,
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
def _writer_main(conn, sender, closed, blocks: np.ndarray, free, path: str, metadata: dict[str, str]) -> None:
    """Write the (slot, rows, events) headers coming over conn, releasing each slot of `blocks` to `free`
    once encoded, until None (or the flight process is gone); then say on `closed` that the file is complete."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the flight, which then closes the log
    gc.disable()  # the writer makes no reference cycles: collections would only cost time
    sender.close()  # the flight process's end: without this copy, its death would not end the pipe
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
    try:
        while (header := conn.recv()) is not None:
            slot, n, events = header
            for event in events:
                topic, t, data = encode_event(event)
                writer.add_message(channels[topic], t, data, t)
            if n:
                for batch in encode_rows(blocks[slot, :n]):
                    channel = channels[batch.topic]
                    writer.add_records(channel, batch.log_times, *batch.template.frame(batch.fields, channel,
                                                                                       batch.log_times))
            free.release()
    except EOFError:
        pass  # the flight process died: keep what arrived
    writer.finish()
    closed.send(True)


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
    """Logs one flight of one vehicle to the MCAP file `path` (topics.py's contract), written by a child
    process. Parameters: all of `registry` at the start, then every change `step` sees."""

    def __init__(self, path: str | Path, seed: int, vehicle_id: int, parameter_file: str | Path | None,
                 registry: ParamRegistry, start_ns: int = 0, name: str | None = None):
        """start_ns: simulated time of the start (events before the first step carry it); name: the log
        lines' source (default vehicle-{vehicle_id})."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.time_ns = start_ns  # events carry the time of the last logged step
        self.rows = 0  # rows handed to the writer so far
        self._name = name or f"vehicle-{vehicle_id}"
        self._registry = registry
        self._params: dict[str, float] = {}
        self._param_version = -1
        self._n = 0  # rows in the current block
        self._events: list[tuple] = []
        self._writer_gone = False  # the pipe broke: the flight goes on unlogged, close() reports it
        self._gather: np.ndarray | None = None  # see _bind
        self._views: list[np.ndarray] = []
        self._status: tuple | None = None  # the last status recorded
        self._send_due = time.monotonic() + SEND_INTERVAL_S
        metadata = {"seed": str(seed), "software_version": software_version(), "vehicle_id": str(vehicle_id),
                    "parameter_file": "" if parameter_file is None else str(parameter_file),
                    "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        _load_encoder_kernels()
        ctx = multiprocessing.get_context("fork")
        # shared with the child across fork; populated now rather than faulted in page by page in flight
        ring = mmap.mmap(-1, SLOTS * BLOCK_ROWS * ROW_SIZE * 8, flags=mmap.MAP_SHARED | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)
        self._blocks = np.frombuffer(ring, dtype=np.float64).reshape(SLOTS, BLOCK_ROWS, ROW_SIZE)
        self._slot = 0  # the block being filled (taken: the semaphore counts the others that are free)
        self._block = self._blocks[0]
        self._free = ctx.Semaphore(SLOTS - 1)
        receiver, self._conn = ctx.Pipe(duplex=False)
        self._closed, closed = ctx.Pipe(duplex=False)
        self._process = ctx.Process(target=_writer_main, name=f"flight-log {self.path.name}", daemon=True,
                                    args=(receiver, self._conn, closed, self._blocks, self._free, str(self.path),
                                          metadata))
        self._process.start()
        receiver.close()
        closed.close()
        self._check_params()

    # ----- per step -----
    def _bind(self, vehicle) -> None:
        """The gather table of the vehicle's arrays. The world and the flight stack allocate them once and
        update them in place (their kernels write into them), so the table stays current; self._views keeps
        them alive."""
        self._views = gathered_views(vehicle)
        self._gather = np.array([(v.ctypes.data, v.size, v.strides[0] // 8) for v in self._views], dtype=np.int64)

    def step(self, vehicle) -> None:
        """Log the control step the LockstepVehicle has just run (nothing before its estimator starts)."""
        stack = vehicle.stack
        if self._gather is None:
            if stack.estimator.state is None:
                return
            self._bind(vehicle)
        nav = stack.navigator
        if nav is None:
            state, tag = stack.armed, -1
        else:
            state, items, index = 2 + PHASES.index(nav.phase), nav.items, nav.index  # no Enum.__hash__ (Python)
            tag = items[index].tag if index < len(items) else -1
        pose, power = vehicle.pose, vehicle.power
        self.time_ns = time_ns = vehicle.world.time_ns
        n = self._n
        if power is None:
            power = _NO_POWER
        _fill_row_compiled(self._block, n, self._gather, stack.last_rotor_speeds, vehicle.volts, time_ns, state, tag,
                           -1 if pose is None else pose.time_ns, vehicle.pose_external, power[0], power[1], power[2])
        self._n = n = n + 1
        if self._registry.version != self._param_version:
            self._check_params()
        if n == BLOCK_ROWS or time.monotonic() >= self._send_due:
            self._send()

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
        self._events.append((topics.STATUS, self.time_ns, *now, event))

    def log_line(self, level: int, text: str) -> None:
        """A foxglove.Log line: level 1 debug, 2 info, 3 warning, 4 error, 5 fatal."""
        self._events.append((topics.LOG, self.time_ns, level, text, self._name))

    def mission(self, items) -> None:
        """The mission the vehicle holds (flightstack.mission.MissionItem list, K_E)."""
        self._events.append((topics.MISSION, self.time_ns, [
            (it.kind.value, tuple(map(float, it.position)), None if it.yaw != it.yaw else float(it.yaw), int(it.tag))
            for it in items]))

    def params(self, values: dict[str, float], initial: bool) -> None:
        self._events.append((topics.PARAMS, self.time_ns, dict(values), initial))

    def _check_params(self) -> None:
        values = self._registry.values()
        changed = {k: v for k, v in values.items() if self._params.get(k) != v}
        if changed:
            self.params(changed, initial=not self._params)
        self._params, self._param_version = values, self._registry.version

    # ----- to the writer -----
    def _send(self) -> None:
        """Hand the current block and the events to the writer; take the next slot."""
        if not self._writer_gone:
            try:
                self._conn.send((self._slot, self._n, self._events))
            except BrokenPipeError:
                self._writer_gone = True
            while not self._writer_gone and not self._free.acquire(timeout=1.0):
                self._writer_gone = not self._process.is_alive()
        self.rows += self._n
        self._slot = (self._slot + 1) % SLOTS
        self._block = self._blocks[self._slot]
        self._n, self._events = 0, []
        self._send_due = time.monotonic() + SEND_INTERVAL_S

    def close(self) -> None:
        """Send what is left, and wait until the writer has completed the file (not for its process to exit,
        which takes milliseconds more; multiprocessing reaps it). Raises if the writer failed."""
        self._send()
        if not self._writer_gone:
            self._conn.send(None)
        self._conn.close()
        try:
            self._closed.recv()
        except EOFError:  # the writer died before completing the file
            self._process.join()
            raise RuntimeError(f"flight log writer for {self.path} exited with status {self._process.exitcode}")
        finally:
            self._closed.close()
