"""The world side of the positioning system in the SITL (`quadstack sitl --positioning udp:HOST:PORT`): every
20 ms of simulated time each sensor unit reads every vehicle's LEDs and sends its frame, one datagram per unit
(positioning/readings_wire.py), to the positioning service; the predicted windows the service sends back are
applied at the units' next frame.

- The room: the four corner units of the default room (ARCHITECTURE.md) with the intrinsics of the simulated
  calibration's room, quadstack.positioning_calibrate.room_units(ROOM_SEED), so that the service's calibration is of this room.
- The LEDs: vehicle K (system id) carries sim.sensor_units.thesis_vehicle(K - 1)'s markers, PWM frequencies
  2000 + 100 (4 (K - 1) + j) Hz for j = 0..3, its front, left, rear and right markers (`marker_frequencies`).
- Visibility: each unit's own model (panel, range, the vehicle's own body) and the other vehicles' bodies: a
  marker whose ray to the pinhole crosses another vehicle's hub is not read, and the unit loses it (when it
  reappears the unit scans, or locks at once on a predicted window).
- Noise: unit s draws from its own Generator, SeedSequence([seed, 0]).spawn(S)[s] (vehicles use [seed, K]).
- Lockstep: the units wait for the service's answer to each frame (UnitLink), so the service's pose of an
  instant reaches the vehicles before the simulation goes on, at any --speed.

`UnitEmitter` is pure (true states in, frames out); `UnitLink` is its UDP socket.
"""

import select
import socket
import sys
import time

import numpy as np

from frames.rotations import rot_from_quat
from positioning.readings_wire import MarkerReading, ReadingsFrame, WindowsFrame, encode
from positioning.service_link import receive_datagrams
from quadstack.positioning_calibrate import ROOM_SEED, room_units
from sim import dynamics
from sim.sensor_units import SensorUnit, UnitSpec, Vehicle, box_hit, thesis_vehicle

FRAME_PERIOD_NS = 20_000_000  # 50 Hz, the units' frame rate
#: Wall seconds the units wait for the service's answer to a frame (lockstep). Generous: a loaded machine can
#: leave the service unscheduled for half a second, and giving up then lets a speed-0 simulation run ahead of its
#: poses (46 poses per simulated second instead of 50, seen at load average 13); a service that is down costs
#: one such wait, after which the units stop waiting until it answers again.
SYNC_TIMEOUT_S = 5.0


def marker_frequencies(system_id: int) -> tuple[int, ...]:
    """The PWM frequencies (Hz) of vehicle `system_id`'s four LEDs, in the layout's order."""
    return thesis_vehicle(system_id - 1).marker_ids


def room_sensor_units(spec: UnitSpec = UnitSpec()) -> list[SensorUnit]:
    """The simulated room's sensor units, unit id = index."""
    return [SensorUnit(k, cam.K, cam.R, cam.c, spec) for k, cam in enumerate(room_units(ROOM_SEED))]


class UnitEmitter:
    """The room's units reading the vehicles of the given system ids: true states in, frames out; the service's
    predicted windows in (`apply`)."""

    def __init__(self, units: list[SensorUnit], system_ids: list[int], seed: int = 1):
        self.units = units
        self.vehicles: dict[int, Vehicle] = {sid: thesis_vehicle(sid - 1) for sid in system_ids}
        self.rngs = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0]).spawn(len(units))]
        self.tracks = {(u.unit_id, sid): {} for u in units for sid in system_ids}  # nothing tracked at start
        self.hints: dict[int, dict[int, tuple[float, float]]] = {}  # unit id -> marker id -> (u, v) px
        self.frame = 0

    def apply(self, windows: WindowsFrame) -> None:
        """Predicted windows from the service, used at the unit's next frame."""
        self.hints[windows.unit_id] = {w.marker_id: (w.u, w.v) for w in windows.windows}

    def frames(self, time_ns: int, states: dict[int, np.ndarray]) -> list[ReadingsFrame]:
        """Every unit's frame at time_ns from the vehicles' true states (sim.dynamics layout, by system id)."""
        poses = {sid: (x[dynamics.POS], rot_from_quat(x[dynamics.QUAT])) for sid, x in states.items()}
        out = []
        for unit, rng in zip(self.units, self.rngs):
            hints = self.hints.pop(unit.unit_id, None)
            hidden = self._hidden(unit, poses) if len(poses) > 1 else set()
            readings = []
            for sid, (position, rotation) in poses.items():
                key = (unit.unit_id, sid)
                found, tracks = unit.observe(self.tracks[key], self.vehicles[sid], position, rotation, rng, hints)
                for marker_id in hidden.intersection(tracks):
                    del tracks[marker_id]  # its light is hidden: the unit loses it (and scans when it reappears)
                readings += [MarkerReading(r.marker_id, r.u, r.v, r.area) for r in found if r.marker_id not in hidden]
                self.tracks[key] = tracks
            out.append(ReadingsFrame(unit.unit_id, self.frame, time_ns, tuple(readings)))
        self.frame = (self.frame + 1) % (1 << 32)
        return out

    def _hidden(self, unit: SensorUnit, poses: dict) -> set[int]:
        """Marker ids whose segment to the unit's pinhole crosses another vehicle's body box."""
        ids, points, owners = [], [], []
        for sid, (position, rotation) in poses.items():
            v = self.vehicles[sid]
            ids += v.marker_ids
            points.append(position + v.markers_body @ rotation.T)
            owners += [sid] * len(v.marker_ids)
        points, owners = np.concatenate(points), np.array(owners)
        hidden = np.zeros(len(ids), bool)
        for sid, (position, rotation) in poses.items():
            half = self.vehicles[sid].body_half_extents
            if half is not None:
                hit = box_hit((points - position) @ rotation, rotation.T @ (unit.c - position), np.asarray(half))
                hidden |= hit & (owners != sid)
        return {ids[i] for i in np.flatnonzero(hidden)}


class UnitLink:
    """The units' UDP socket: frames to the service at `target`, its answers (predicted windows) back.

    Lockstep: after sending a frame the units wait, up to SYNC_TIMEOUT_S of wall time, until the service has
    answered it for every unit, so that its poses of that instant are at the vehicles before the simulation
    goes on, at any --speed (the pose of instant t is fused from the control step after t, as the built-in
    positioning's). A service that does not answer in time (not started yet, stopped, overloaded) is not
    waited for again until it answers a frame in full. The service must run in another process or thread."""

    def __init__(self, emitter: UnitEmitter, target: tuple[str, int]):
        self.emitter, self.target = emitter, target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((target[0], 0))
        self.sock.setblocking(False)
        self.bad_datagrams = 0
        self.synced = False  # the service answered the last frame: wait for its answers
        self.missed = 0  # frames not answered within SYNC_TIMEOUT_S while synced
        self._sent: int | None = None  # frame counter of the last frame sent
        self._answered: set[int] = set()  # units whose last frame the service answered

    def _receive(self) -> None:
        for _, _, msg in receive_datagrams(self.sock):
            if msg is None:
                self.bad_datagrams += 1
                continue
            if isinstance(msg, WindowsFrame):
                self.emitter.apply(msg)
                if msg.frame == self._sent:
                    self._answered.add(msg.unit_id)
                    self.synced = self.synced or len(self._answered) == len(self.emitter.units)

    def step(self, time_ns: int, states: dict[int, np.ndarray]) -> None:
        """Take the answers that came in; on the frame period, send every unit's frame of time_ns and, in
        lockstep, wait for the service's answers."""
        self._receive()
        if time_ns % FRAME_PERIOD_NS:
            return
        frames = self.emitter.frames(time_ns, states)
        self._sent, self._answered = frames[0].frame, set()
        for frame in frames:
            try:
                self.sock.sendto(encode(frame), self.target)
            except (BlockingIOError, ConnectionRefusedError):
                pass
        end = time.monotonic() + SYNC_TIMEOUT_S
        while self.synced and len(self._answered) < len(frames):
            left = end - time.monotonic()
            if left <= 0:
                self.synced = False
                self.missed += 1
                print(f"quadstack sitl: the positioning service did not answer frame {self._sent} within "
                      f"{SYNC_TIMEOUT_S} s; not waiting for it until it answers", file=sys.stderr, flush=True)
                break
            select.select([self.sock], [], [], left)
            self._receive()

    def close(self) -> None:
        self.sock.close()


def sitl_units(address: tuple[str, int], system_ids: list[int], seed: int) -> UnitLink:
    """The SITL's units for its vehicles, sending to the service at address."""
    return UnitLink(UnitEmitter(room_sensor_units(), system_ids, seed), address)
