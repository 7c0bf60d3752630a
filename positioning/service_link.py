"""Sockets and clock around positioning.service.PositioningService: the loop of `quadstack positioning serve`,
and the service's MAVLink edge (positioning/mavlink_batch.py packs the messages and converts K_E to NED).

- Units: readings frames (positioning/readings_wire.py) arrive on the `listen` UDP address; predicted windows
  go back to the address each unit's frames come from.
- Vehicles: the poses of an instant leave as soon as they are computed (packed together), each a
  VISION_POSITION_ESTIMATE to its vehicle's MAVLink address: NED position (m), FRD-in-NED roll, pitch, yaw (rad), usec = the readings' instant (us on the
  units' clock: simulation time in the SITL), covariance = the upper triangle, row-major, of the 6 x 6 of
  (x, y, z, roll, pitch, yaw) in that frame (positioning.service: first order, scaled by the residuals).
- Identity: system 200, component 197 (MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY), MAVLink 2, common dialect; a
  HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID) at 1 Hz to the vehicles and ground stations.
- Health, to the ground stations: at 1 Hz NAMED_VALUE_FLOAT POS_HZ (the slowest vehicle's pose rate, Hz of
  readings time over the last second) and POS_LAT_MS (the worst vehicle's median latency, ms, from the arrival
  of an instant's last frame to its pose leaving), and per vehicle K HZ_K and LAT_MS_K; at 10 Hz
  NAMED_VALUE_INT SEEN_K, bit 4 s + m set when unit s reported vehicle K's marker m at the last instant
  (int32: units 0..7); at 1 Hz NAMED_VALUE_INT of the frames rejected since the start: REJ_WIRE (malformed
  datagrams, positioning/readings_wire.py), REJ_TIME (implausible instants), REJ_UNIT (unknown unit ids) and
  LATE (frames of an instant already solved, or a unit's second frame of one instant); and REJ_READ, the
  readings left out of the poses as outliers.
  time_boot_ms is the service's uptime.
- Console: a line, at most once a second, whenever frames were rejected since the last one (`console`).
"""

import errno
import gc
import math
import select
import socket
import time
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as M

from positioning.mavlink_batch import named_values, vision_position_estimates
from positioning.readings_wire import ReadingsArrays, ReadingsFrame, WireError, decode, decode_arrays, encode
from positioning.service import DEADLINE_NS, Health, PoseEstimate, PositioningService

SERVICE_SYSTEM_ID = 200
SERVICE_COMPONENT_ID = M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
HEALTH_PERIOD_NS = 1_000_000_000
SEEN_PERIOD_NS = 100_000_000
SIGNING_EPOCH_S = 1_420_070_400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01 UTC


def receive_datagrams(sock: socket.socket):
    """(bytes, sender, decoded frame or None if malformed) of every datagram waiting on a non-blocking UDP
    socket. An ICMP port-unreachable (the peer not up yet) is skipped."""
    while True:
        try:
            data, address = sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as err:
            if err.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                continue
            raise
        try:
            msg = decode(data)
        except WireError:
            msg = None
        yield data, address, msg

class ServiceLink:
    """The service's loop: frames from the units on `listen`, poses to `vehicles` (system id -> address),
    answers to the units, health to `gcs`, rejected frames to `console` (one line); clock: ns, monotonic.
    signing_key: the vehicles' 32-byte MAVLink 2 key, every message signed with it (pymavlink signs; a vehicle
    that signs refuses unsigned poses)."""

    def __init__(self, core: PositioningService, listen: tuple[str, int], vehicles: dict[int, tuple[str, int]],
                 gcs: list[tuple[str, int]], clock=time.monotonic_ns, console: Callable[[str], None] | None = None,
                 signing_key: bytes | None = None):
        self.core, self.vehicles, self.gcs, self.clock = core, dict(vehicles), list(gcs), clock
        self.console = console
        self.units_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.units_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.units_sock.bind(listen)
        self.units_sock.setblocking(False)
        self.address = self.units_sock.getsockname()
        self.mav_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.mav_sock.bind((listen[0], 0))
        self.mav_sock.setblocking(False)
        self.mav = M.MAVLink(None, srcSystem=SERVICE_SYSTEM_ID, srcComponent=SERVICE_COMPONENT_ID)
        self.mav.signing.secret_key, self.mav.signing.sign_outgoing = signing_key, signing_key is not None
        self.health = Health(core.system_ids)
        self.unit_addresses: dict[int, tuple] = {}
        self.bad_datagrams = 0
        self.last_wire_error = ""  # why the last malformed datagram was refused
        self._rejected_told: dict[str, int] = {}
        self.poses_sent = 0
        self.running = False
        self._start_ns = clock()
        self._next_health_ns = self._next_seen_ns = self._start_ns
        named_values(M.MAVLink(None), 0, [b"WARM_UP"], [0], integer=True)  # numba's loading, before serving
        self._seen_names = [f"SEEN_{sid}".encode() for sid in core.seen]
        self._health_names = [name for sid in core.system_ids for name in (f"HZ_{sid}".encode(),
                                                                             f"LAT_MS_{sid}".encode())]

    # ----- wire -----
    def _advance_signing_timestamp(self) -> None:
        """Signing timestamps at least the wall clock's (pymavlink adds one per frame only), so that a vehicle
        never takes ours for more than a minute stale."""
        s = self.mav.signing
        s.timestamp = max(s.timestamp, int((time.time() - SIGNING_EPOCH_S) * 100_000))

    def _send(self, msg, addresses) -> None:
        if self.mav.signing.sign_outgoing:
            self._advance_signing_timestamp()
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it (MAVLink.send would)
        for address in addresses:
            try:
                self.mav_sock.sendto(data, address)
            except (BlockingIOError, ConnectionRefusedError):
                pass

    def _send_frames(self, frames: list[bytes], addresses) -> None:
        """Packed frames (positioning.mavlink_batch) to every address."""
        for data in frames:
            for address in addresses:
                try:
                    self.mav_sock.sendto(data, address)
                except (BlockingIOError, ConnectionRefusedError):
                    pass

    def _send_poses(self, estimates: list[PoseEstimate]) -> None:
        """Each pose's VISION_POSITION_ESTIMATE to its vehicle, packed together."""
        if not estimates:
            return
        if self.mav.signing.sign_outgoing:
            self._advance_signing_timestamp()
        frames = vision_position_estimates(self.mav, np.array([e.time_ns for e in estimates], np.int64),
                                           np.array([e.position for e in estimates]),
                                           np.array([e.attitude for e in estimates]),
                                           np.array([e.covariance for e in estimates]))
        for estimate, data in zip(estimates, frames):
            try:
                self.mav_sock.sendto(data, self.vehicles[estimate.system_id])
            except (BlockingIOError, ConnectionRefusedError):
                pass
        sent_ns = self.clock()
        for estimate in estimates:
            self.health.record(estimate, sent_ns)
        self.poses_sent += len(estimates)

    def _receive_units(self) -> None:
        while True:
            try:
                data, address = self.units_sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:  # ICMP port unreachable from a unit that went away
                if err.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            now = self.clock()
            try:
                frame = decode_arrays(data)
                if not isinstance(frame, ReadingsArrays):
                    raise WireError("a predicted-windows frame sent to the central unit")
            except WireError as err:
                self.bad_datagrams += 1
                self.last_wire_error = str(err)
                continue
            self.unit_addresses[frame.unit_id] = address
            self.core.on_frame(frame, now)

    def _drain_mavlink(self) -> None:
        """The vehicles send their telemetry to every peer, the service too: it needs none of it."""
        while True:
            try:
                self.mav_sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:
                if err.errno not in (errno.ECONNREFUSED, errno.ECONNRESET):
                    raise

    def _send_windows(self) -> None:
        for windows in self.core.windows:
            address = self.unit_addresses.get(windows.unit_id)
            if address is not None:
                try:
                    self.units_sock.sendto(encode(windows), address)
                except (BlockingIOError, ConnectionRefusedError):
                    pass
        self.core.windows.clear()

    def _health(self, now_ns: int) -> None:
        boot_ms = (now_ns - self._start_ns) // 1_000_000 & 0xFFFFFFFF
        if now_ns >= self._next_seen_ns:
            self._next_seen_ns = now_ns + SEEN_PERIOD_NS
            low = np.array([mask & 0xFFFFFFFF for mask in self.core.seen.values()], np.uint32)  # units 0..7's bits
            if self.mav.signing.sign_outgoing:
                self._advance_signing_timestamp()
            self._send_frames(named_values(self.mav, boot_ms, self._seen_names, low.view(np.int32), integer=True),
                              self.gcs)
        if now_ns < self._next_health_ns:
            return
        self._next_health_ns = now_ns + HEALTH_PERIOD_NS
        heartbeat = self.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                              M.MAV_STATE_ACTIVE)
        self._send(heartbeat, self.gcs + list(self.vehicles.values()))
        report = self.health.report(now_ns)
        values = [v for sid in report for v in report[sid]]  # HZ_K, LAT_MS_K per vehicle
        if self.mav.signing.sign_outgoing:
            self._advance_signing_timestamp()
        self._send_frames(named_values(self.mav, boot_ms, self._health_names, values, integer=False), self.gcs)
        rates = [hz for hz, _ in report.values()]
        latencies = [ms for _, ms in report.values() if math.isfinite(ms)]
        self._send(self.mav.named_value_float_encode(boot_ms, b"POS_HZ", min(rates, default=0.0)), self.gcs)
        self._send(self.mav.named_value_float_encode(boot_ms, b"POS_LAT_MS", max(latencies, default=math.nan)),
                   self.gcs)
        rejected = self.rejected()
        for name, count in rejected.items():
            self._send(self.mav.named_value_int_encode(boot_ms, name.encode(), min(count, 2**31 - 1)), self.gcs)
        refused = {name: n for name, n in rejected.items() if name != "LATE"}  # late frames are no fault
        if self.console is not None and refused != self._rejected_told and any(refused.values()):
            self._rejected_told = refused
            wire = f" (last: {self.last_wire_error})" if self.last_wire_error else ""
            self.console(f"rejected frames so far: {rejected['REJ_WIRE']} malformed{wire}, {rejected['REJ_TIME']} "
                         f"with an implausible time, {rejected['REJ_UNIT']} from unknown units, "
                         f"{rejected['LATE']} late; {rejected['REJ_READ']} outlying readings")

    def rejected(self) -> dict[str, int]:
        """The health report's counts of rejected frames and readings since the start, by their NAMED_VALUE_INT
        names."""
        stats = self.core.stats
        return {"REJ_WIRE": self.bad_datagrams, "REJ_TIME": stats["bad_times"], "REJ_UNIT": stats["unknown_units"],
                "LATE": stats["late_frames"] + stats["duplicate_frames"], "REJ_READ": stats["rejected_readings"]}

    # ----- loop -----
    def step(self, max_wait_s: float = 0.1) -> None:
        """Wait for datagrams (until the next deadline or health message at most), then serve them."""
        now = self.clock()
        due = min(self._next_health_ns, self._next_seen_ns)
        deadline = self.core.next_deadline_ns()
        if deadline is not None:
            due = min(due, deadline)
        select.select([self.units_sock, self.mav_sock], [], [], min(max(due - now, 0) * 1e-9, max_wait_s))
        self._receive_units()
        self._drain_mavlink()
        self._send_poses(self.core.tick(self.clock()))
        self._send_windows()
        self._health(self.clock())

    def run(self) -> None:
        """Serve until `stop`."""
        gc.collect()
        gc.freeze()  # what is loaded by now is no garbage, and a full collection would scan it: ~25 ms
        self.running = True
        while self.running:
            self.step()

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        self.units_sock.close()
        self.mav_sock.close()


class Relay:
    """The front of `positioning serve --workers W`: the units' address for W worker services, each serving
    some of the vehicles. An instant's frames go to every worker together, once all `units` are in (or
    DEADLINE_NS after the first), so that a worker wakes once per instant; the workers' answers to a frame
    become one answer to its unit, holding all their windows, once all W have answered."""

    MAX_PENDING = 4096  # frames awaiting answers: beyond this the oldest are dropped (a worker went silent)

    def __init__(self, listen: tuple[str, int], workers: list[tuple[str, int]], units: int,
                 clock=time.monotonic_ns):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(listen)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.workers, self.units, self.clock = list(workers), units, clock
        self._workers = set(self.workers)
        self.unit_addresses: dict[int, tuple] = {}
        self._instants: dict[int, tuple[int, list[bytes]]] = {}  # time_ns -> (first arrival, datagrams)
        self._answers: dict[tuple[int, int], tuple[int, list]] = {}  # (unit, frame) -> (answers so far, windows)
        self.bad_datagrams = 0
        self.running = False

    def _sendto(self, data: bytes, address) -> None:
        try:
            self.sock.sendto(data, address)
        except (BlockingIOError, ConnectionRefusedError):
            pass

    def step(self, max_wait_s: float = 0.1) -> None:
        wait = max_wait_s
        if self._instants:
            first = min(f for f, _ in self._instants.values())
            wait = min(wait, max(first + DEADLINE_NS - self.clock(), 0) * 1e-9)
        select.select([self.sock], [], [], wait)
        for data, address, msg in receive_datagrams(self.sock):
            if msg is None:
                self.bad_datagrams += 1
                continue
            if address in self._workers and not isinstance(msg, ReadingsFrame):
                self._answer(msg)
            elif isinstance(msg, ReadingsFrame):
                self.unit_addresses[msg.unit_id] = address
                datagrams = self._instants.setdefault(msg.time_ns, (self.clock(), []))[1]
                datagrams.append(data)
                if len(datagrams) == self.units:
                    self._forward(msg.time_ns)
            else:
                self.bad_datagrams += 1
        now = self.clock()
        for t in [t for t, (first, _) in self._instants.items() if now - first >= DEADLINE_NS]:
            self._forward(t)

    def _forward(self, time_ns: int) -> None:
        for data in self._instants.pop(time_ns)[1]:
            for worker in self.workers:
                self._sendto(data, worker)

    def _answer(self, msg) -> None:
        key = (msg.unit_id, msg.frame)
        count, windows = self._answers.pop(key, (0, []))
        windows += msg.windows
        if count + 1 < len(self.workers):
            self._answers[key] = (count + 1, windows)
            while len(self._answers) > self.MAX_PENDING:
                del self._answers[next(iter(self._answers))]
        elif msg.unit_id in self.unit_addresses:
            self._sendto(encode(msg._replace(windows=tuple(windows))), self.unit_addresses[msg.unit_id])

    def stop(self, *_args) -> None:
        self.running = False

    def close(self) -> None:
        self.sock.close()
