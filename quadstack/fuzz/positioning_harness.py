"""The positioning service under fuzz, in process: its core (positioning.service.PositioningService) behind
the decoding the service's loop does (positioning.service_link: a datagram that is not a readings frame is
counted and dropped), fed the instants of quadstack.fuzz.readings_inputs and ticked after each.

Invariants: decoding raises nothing but WireError; taking a frame and solving raise nothing and end within
`hang_s` (quadstack.fuzz.watchdog); every pose is finite with a symmetric covariance of finite entries; each
vehicle keeps getting poses for the good frames: at most STALL_INSTANTS instants without one; the pending
instants stay bounded. A service that stalled or raised is replaced by a new one.
"""

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from positioning.camera import default_units
from positioning.readings_wire import ReadingsFrame, WireError, decode
from positioning.service import PositioningService
from quadstack.fuzz.readings_inputs import PERIOD_NS, VEHICLES, ReadingsDatagram, ReadingsInputs
from quadstack.fuzz.violations import Findings, Violation
from quadstack.fuzz.watchdog import Hang, Watchdog

STALL_INSTANTS = 5  # instants (20 ms each) a vehicle may go without a pose
MAX_PENDING = 64  # instants waiting to be solved


@dataclass
class PositioningReport:
    sent: Counter = field(default_factory=Counter)  # kind -> datagrams
    rejected: Counter = field(default_factory=Counter)  # reason -> datagrams
    poses: int = 0
    rejected_readings: int = 0  # readings the services left out of the poses as outliers
    instants: int = 0
    replacements: int = 0
    slowest_tick_ms: float = 0.0
    findings: Findings = field(default_factory=Findings)


def _describe(data: bytes) -> str:
    try:
        frame = decode(data)
    except WireError as err:
        return f"rejected: {err}"
    return repr(frame)[:300]


class PositioningHarness:
    def __init__(self, seed: int, hostile_per_instant: int = 8, hang_s: float = 1.0, memory_bytes: int = 1 << 30):
        self.seed = seed
        self.inputs = ReadingsInputs(seed, hostile_per_instant).instants()
        self.hang_s, self.memory_bytes = hang_s, memory_bytes
        self.report = PositioningReport()
        self.cameras = default_units()
        self.service = self._new_service()
        self._last_pose = {sid: 0 for sid in VEHICLES}  # instant of each vehicle's last pose
        self._instant_data: list[ReadingsDatagram] = []
        self._stamps: dict[int, ReadingsDatagram] = {}  # time_ns -> the last hostile frame stamped with it

    def _new_service(self) -> PositioningService:
        service = PositioningService(self.cameras, {sid: v.marker_ids for sid, v in VEHICLES.items()})
        service.warm_up()
        return service

    def _violation(self, invariant: str, d: ReadingsDatagram, detail: str, signature: str = "") -> None:
        """A violation by datagram d; signature defaults to its kind."""
        self.report.findings.add(Violation(invariant, self.seed, d.index, d.kind, d.data.hex(), detail,
                                           signature or d.kind))

    def _feed(self, d: ReadingsDatagram) -> bool:
        """One datagram into the service; False when it raised."""
        try:
            frame = decode(d.data)
        except WireError:
            self.report.rejected["malformed"] += 1
            return True
        except Exception as err:
            self._violation("decode_raised", d, f"{type(err).__name__}: {err}", f"{d.kind}: {type(err).__name__}")
            return True
        if not isinstance(frame, ReadingsFrame):
            self.report.rejected["not_readings"] += 1
            return True
        if d.kind != "good":
            self._stamps[frame.time_ns] = d
            if len(self._stamps) > 4096:
                del self._stamps[next(iter(self._stamps))]
        try:
            with Watchdog(self.hang_s, self.memory_bytes):
                self.service.on_frame(frame, d.receive_ns)
        except (Exception, Hang) as err:
            self._violation("frame_raised", d, f"{type(err).__name__}: {err} | {_describe(d.data)}",
                            f"{d.kind}: {type(err).__name__}")
            return False
        return True

    def _tick(self, instant: int) -> bool:
        """Solve what is due at the instant's end; False when the service must be replaced."""
        svc = self.service
        last = self._instant_data[-1]
        hostile = " || ".join(f"#{d.index} {d.kind} {d.data.hex()}" for d in self._instant_data if d.kind != "good")
        start = time.perf_counter()
        rejected_before = svc.stats["rejected_readings"]
        try:
            with Watchdog(self.hang_s, self.memory_bytes):
                poses = svc.tick(instant * PERIOD_NS + svc.deadline_ns)
        except (Exception, Hang) as err:
            self._violation("tick_raised", last, f"{type(err).__name__}: {err} | hostile this instant: {hostile}",
                            type(err).__name__)
            return False
        self.report.slowest_tick_ms = max(self.report.slowest_tick_ms, (time.perf_counter() - start) * 1e3)
        svc.windows.clear()
        self.report.instants += 1
        self.report.rejected_readings += svc.stats["rejected_readings"] - rejected_before
        for pose in poses:
            self.report.poses += 1
            finite = all(np.isfinite(a).all() for a in (pose.position, pose.quaternion, pose.attitude, pose.covariance))
            if not finite or not np.allclose(pose.covariance, pose.covariance.T, equal_nan=True):
                self._violation("pose_not_finite", last, f"vehicle {pose.system_id} | hostile this instant: {hostile}")
            if pose.time_ns <= instant * PERIOD_NS:  # a pose of a good instant (one stamped ahead is not)
                self._last_pose[pose.system_id] = max(self._last_pose[pose.system_id], pose.time_ns // PERIOD_NS)
        if svc.pending_instants > MAX_PENDING:
            self._violation("unbounded_pending", last, f"{svc.pending_instants} instants pending", "pending")
            return False
        stalled = [sid for sid, seen in self._last_pose.items() if instant - seen > STALL_INSTANTS]
        if stalled:
            culprit = self._stamps.get(svc.solved_ns, last)
            self._violation("poses_stopped", culprit, f"no pose of vehicles {stalled} for {STALL_INSTANTS} instants of "
                                                   f"good frames; solved up to {svc.solved_ns} ns at instant "
                                                   f"{instant} | culprit: {_describe(culprit.data)}")
            return False
        return True

    def run(self, datagrams: int, progress=None) -> PositioningReport:
        instant = None
        healthy = True
        for done in range(datagrams):
            d = next(self.inputs)
            if instant is not None and d.instant != instant:
                healthy = self._tick(instant) and healthy
                if not healthy:
                    self._replace(d.instant)
                    healthy = True
                self._instant_data = []
            instant = d.instant
            self._instant_data.append(d)
            self.report.sent[d.kind] += 1
            healthy = self._feed(d) and healthy
            if progress is not None and (done + 1) % 1000 == 0:
                progress(done + 1)
        return self.report

    def _replace(self, instant: int) -> None:
        self.report.replacements += 1
        self.service = self._new_service()
        self._last_pose = {sid: instant for sid in VEHICLES}
