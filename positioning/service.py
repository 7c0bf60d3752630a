"""The positioning service's core, the thesis's central unit: the units' readings frames in, each vehicle's pose
with its covariance out, and predicted windows back to the units (3.5). Pure: the caller passes the clock.

- Instants. Every unit sends one frame per exposure (positioning/readings_wire.py), all stamped on the shared
  clock. Frames are grouped by their time_ns; an instant is solved as soon as every unit's frame for it is in,
  or `deadline_ns` (caller's clock) after its first frame arrived if it holds most units' frames (a quorum),
  or when a later instant is ready (complete, or a quorum at its deadline). Frames of an instant already
  solved, or older than the newest instant solved with a quorum, are late and dropped. An instant of a
  minority of units (one unit's frame stamped ahead of the others: a bad clock, a flipped bit, a replay)
  waits for the rest of its frames up to MINORITY_DEADLINE_NS: solved at the usual deadline, it would make
  the units' own frames of that instant late (no poses, and no predicted windows for the units). Solved
  alone, it leaves the other instants open. A unit's second frame for one instant is counted, dropped and
  answered with no windows (the first one, possibly a hostile copy, stands: its answer names another frame).
- Implausible times. A frame stamped beyond int64 ns, more than MAX_AHEAD_NS (plus MAX_CLOCK_RATE x the
  caller's time since) ahead of the newest instant solved with a quorum, or more than MAX_BEHIND_NS behind
  it, is counted and dropped: one bad time_ns cannot make every later frame late. Before the first quorum
  every time is plausible. A frame it would drop (implausible or late)
  when no frame has been taken for RESYNC_NS of the caller's clock means the units' clock restarted: the
  service forgets its instants and takes that frame as the new time base (a `resync`).
- Vehicles. A marker's PWM frequency names its vehicle and its place in the vehicle's layout (`vehicles`:
  system id -> the frequencies in layout order). Each vehicle with three markers seen by two units or more
  gets its pose from positioning.pose.estimate_pose (method "penalty" by default, Table 3.3's faster one).
  With that method the vehicles of an instant are solved in one compiled call (positioning/fleet_fit.py: pose,
  covariance, outlier tests and predicted windows, one row per vehicle, its own loops for the linear algebra),
  equal to the per-vehicle path below within rounding and in every decision; that path serves the
  "constrained" method and is the reference.
- Covariance. First order, from the reprojection model at the estimated pose (positioning.reprojection): J
  (2k x 6) the derivative of the k readings' projections with respect to the CoG position and a rotation
  vector in K_E, the readings weighted by 1/area (the premise of (3.15): a window centre's variance grows
  with the window's area), so cov = s^2 (J^T W J)^-1. The scale s^2 (px^2 per px^2 of area) is empirical:
  the weighted reprojection residuals' sum of squares over its 2k - 6 degrees of freedom, averaged per
  vehicle over the last frames (exponentially, VARIANCE_SMOOTHING). The rotation part is mapped to roll,
  pitch, yaw of (2.1) by R_r^-1 R^T. It does not hold the calibration's own error, which is the same in
  every frame.
- Outlying readings. Once the vehicle has an average factor, a pose whose own factor exceeds
  MAX_VARIANCE_FACTOR or OUTLIER_RATIO times the average (readings no rigid pose of the layout explains: a
  corrupted pixel, a reflection), or whose worst reading fails its w-test (positioning.reprojection:
  chi-square with 2 degrees of freedom over the average factor, p = 1e-6), is solved again without that
  reading, at most MAX_REJECTED times per vehicle and instant (Baarda's data snooping; counted
  `rejected_readings`). A pose solved again counts only with every reading passing its test and a factor
  within REJECTED_RATIO of the average: dropping readings must not fit nonsense. A pose still inconsistent
  (e.g. absurd pixels throughout, or no average yet) is counted `inconsistent` and neither sent nor averaged
  in; so is one that is not finite. After OUTLIER_RESET of them in a row the average is forgotten, and a factor
  OUTLIER_RATIO below the average replaces it, so that a changed noise level is taken up again.
- Predicted windows. For every located vehicle, each marker (the layout placed at the pose) that a unit did
  not report, or reported off the pose (a rejected reading), but whose back-projection (3.5.1) falls on that
  unit's panel goes back to the unit as a predicted window for its next frame: a unit that lost a marker
  locks it again at once. Every frame is
  answered, with no windows if there is nothing to predict (or it came late): the answer also tells the unit
  that its frame has been dealt with (the SITL's units wait for it, to run in lockstep with the service).

Frames: K_E z up, m; bodies FLU; quaternions (w, x, y, z) body -> K_E; angles rad.
"""

import math
from collections import deque
from typing import Callable, NamedTuple, Sequence

import numpy as np

from frames.rotations import euler_from_quat
from positioning.camera import Camera
from positioning.fleet_fit import INCONSISTENT, MAX_MARKERS, POSE, UNRESOLVED, FleetFit
from positioning.marker import Rig, back_project
from positioning.pose import Layout, estimate_pose, rotation_matrix
from positioning.readings_wire import MarkerReading, ReadingsArrays, ReadingsFrame, Window, WindowsFrame
from positioning.reprojection import euler_covariance, reprojection

RECENT_SOLVED = 64  # instants remembered as solved, beside the quorum's watermark
DEADLINE_NS = 10_000_000  # an instant missing a unit's frame is solved 10 ms after its first frame
MINORITY_DEADLINE_NS = 200_000_000  # one of a minority of the units' frames waits up to MAX_AHEAD_NS for the others
VARIANCE_SMOOTHING = 1.0 / 25.0  # weight of a new frame in the variance factor: about 0.5 s at 50 Hz
MAX_VARIANCE_FACTOR = 1.0  # px^2 per px^2 of area: 400x the simulated units' worst, a quarter-window error 4x over
OUTLIER_RATIO = 50.0  # a frame's factor this far from the average (chi-square, 6+ degrees of freedom: p < 1e-6)
OUTLIER_RESET = 25  # inconsistent poses of a vehicle in a row (0.5 s at 50 Hz) that make it forget its average
CHI2_READING = 27.6  # a reading's w-test over the variance factor: chi-square, 2 degrees of freedom, p = 1e-6
MAX_REJECTED = 4  # readings dropped per vehicle and instant at most: one unit's view of a four-marker layout
REJECTED_RATIO = 4.0  # a pose solved without readings: its factor within this of the average (chi-square/dof, 1e-6)
MAX_TIME_NS = 2**63 - 1  # the newest plausible instant: int64 ns (292 years of clock)
MAX_AHEAD_NS = 200_000_000  # units' clock: ten 50 Hz frames ahead of the quorum's newest instant ...
MAX_CLOCK_RATE = 100.0  # ... plus this many times the caller's time since (a SITL faster than real time)
MAX_BEHIND_NS = 1_000_000_000  # units' clock: further behind the quorum's newest instant than this is implausible
RESYNC_NS = 1_000_000_000  # caller's clock: no frame taken for this long, the next one sets a new time base


_READINGS = np.dtype([("marker_id", np.int64), ("u", float), ("v", float), ("area", float)])  # a ReadingsFrame's


class PoseEstimate(NamedTuple):
    """One vehicle's pose at one instant."""

    system_id: int
    time_ns: int  # the readings' instant, ns (shared clock)
    position: np.ndarray  # (3,) CoG in K_E, m
    quaternion: np.ndarray  # (4,) w, x, y, z, body FLU -> K_E
    attitude: np.ndarray  # (3,) roll, pitch, yaw of (2.1), rad
    covariance: np.ndarray  # (6, 6) of x, y, z (m, K_E) and roll, pitch, yaw (rad)
    seen: int  # bit N s + m: unit s reported marker m (N markers in the layout)
    ready_ns: int  # caller's clock: arrival of the instant's last frame (the latency's start)


class _Instant:
    __slots__ = ("frames", "first_ns", "last_ns")

    def __init__(self, receive_ns: int):
        self.frames: dict[int, ReadingsFrame | ReadingsArrays] = {}
        self.first_ns = self.last_ns = receive_ns


class PositioningService:
    def __init__(self, cameras: Sequence[Camera], vehicles: dict[int, Sequence[int]], layout: Layout | None = None,
                 method: str = "penalty", deadline_ns: int = DEADLINE_NS, compiled: bool = True):
        """cameras: the calibrated units, index = unit id; vehicles: system id -> marker frequencies (Hz) in
        the layout's order (default layout: section 3.6's). compiled: an instant's vehicles in one compiled call
        (positioning.fleet_fit; the "penalty" method, layouts up to MAX_MARKERS markers), else one vehicle at
        a time (every method; the reference the compiled call agrees with)."""
        self.cameras = list(cameras)
        self.rig = Rig.from_cameras(cameras)
        self.units = len(cameras)
        self.layout = Layout() if layout is None else layout
        self.method = method
        self.deadline_ns = deadline_ns
        self.system_ids = list(vehicles)
        self._marker: dict[int, tuple[int, int]] = {}  # frequency -> (vehicle index, marker index)
        for k, sid in enumerate(self.system_ids):
            if len(vehicles[sid]) != len(self.layout.body):
                raise ValueError(f"vehicle {sid}: {len(vehicles[sid])} frequencies for {len(self.layout.body)} markers")
            for m, frequency in enumerate(vehicles[sid]):
                if frequency in self._marker:
                    raise ValueError(f"frequency {frequency} Hz is used twice")
                self._marker[frequency] = (k, m)
        self._frequencies = {sid: tuple(vehicles[sid]) for sid in self.system_ids}
        self._known_ids = np.array(sorted(self._marker), np.int64)  # frequencies, Hz, and their k N + m
        self._known_places = np.array([k * len(self.layout.body) + m for k, m in map(self._marker.get, self._known_ids)],
                                      np.int64)
        self._pending: dict[int, _Instant] = {}
        self._solved_ns = -1  # newest instant solved with a quorum of the units' frames
        self._solved_recent: deque[int] = deque(maxlen=RECENT_SOLVED)  # the last instants solved, any quorum
        self._newest: tuple[int, int] | None = None  # (time_ns, receive_ns of its last frame) of the quorum's newest
        self._taken_ns: int | None = None  # caller's clock: the last frame taken
        self.variance = np.full(len(self.system_ids), np.nan)  # per vehicle: s^2, the variance factor (NaN: none)
        self._outliers = np.zeros(len(self.system_ids), np.int64)  # per vehicle: inconsistent poses in a row
        self._marker_ids = np.array([self._frequencies[sid] for sid in self.system_ids], np.int64).reshape(
            len(self.system_ids), len(self.layout.body))
        self._fleet = FleetFit(self.rig, self.layout, (CHI2_READING, MAX_VARIANCE_FACTOR, OUTLIER_RATIO, MAX_REJECTED,
                                                       REJECTED_RATIO, VARIANCE_SMOOTHING, OUTLIER_RESET)) \
            if compiled and method == "penalty" and len(self.layout.body) <= MAX_MARKERS else None
        self.seen: dict[int, int] = {sid: 0 for sid in self.system_ids}  # the last instant's bitmask per vehicle
        self.windows: list[WindowsFrame] = []  # predicted windows to send; the caller empties it
        self.stats = dict.fromkeys(("frames", "late_frames", "unknown_units", "unknown_markers", "bad_times",
                                    "resyncs", "duplicate_frames", "instants", "partial_instants", "poses", "unresolved",
                                    "inconsistent", "rejected_readings"), 0)

    @property
    def pending_instants(self) -> int:
        """Instants whose frames are being gathered (only plausible ones: MAX_AHEAD_NS ahead of the quorum's newest
        instant at most, MAX_BEHIND_NS behind)."""
        return len(self._pending)

    @property
    def solved_ns(self) -> int:
        """Units' clock: the newest instant solved with a quorum of the units' frames (-1 before the first)."""
        return self._solved_ns

    def warm_up(self) -> None:
        """Pay the first-use costs (numba's loading, the layout's marker subsets) before serving: a throwaway
        service on the same layout solves a level pose 1.5 m above the room's centre with every marker, then
        without each one in turn."""
        n = len(self.layout.body)
        probe = PositioningService(self.cameras, {0: range(n)}, self.layout, self.method,
                                   compiled=self._fleet is not None)
        uv = back_project(self.rig, self.layout.body + [0.0, 0.0, 1.5])
        for k, dropped in enumerate([None, *range(n)]):
            for s in range(self.units):
                readings = tuple(MarkerReading(m, *map(float, uv[m, s]), 64) for m in range(n)
                                 if m != dropped and not np.isnan(uv[m, s, 0]))
                probe.on_frame(ReadingsFrame(s, k, k, readings), 0)
            probe.tick(0)

    def on_frame(self, frame: ReadingsFrame | ReadingsArrays, receive_ns: int) -> None:
        """A unit's frame, received at receive_ns (caller's clock)."""
        self.stats["frames"] += 1
        if not 0 <= frame.unit_id < self.units:
            self.stats["unknown_units"] += 1
            return
        refused = not self._plausible(frame.time_ns, receive_ns) or self._late(frame.time_ns)
        if refused and self._taken_ns is not None and receive_ns - self._taken_ns > RESYNC_NS:
            self._restart_clock()
        if not self._plausible(frame.time_ns, receive_ns):
            self.stats["bad_times"] += 1
            return
        if self._late(frame.time_ns):  # answered all the same: the unit waits for it in lockstep
            self.stats["late_frames"] += 1
            self.windows.append(WindowsFrame(frame.unit_id, frame.frame, frame.time_ns, ()))
            return
        self._taken_ns = receive_ns
        instant = self._pending.get(frame.time_ns)
        if instant is None:
            instant = self._pending[frame.time_ns] = _Instant(receive_ns)
        if frame.unit_id in instant.frames:  # a unit exposes once per instant: the first frame stands
            self.stats["duplicate_frames"] += 1
            self.windows.append(WindowsFrame(frame.unit_id, frame.frame, frame.time_ns, ()))  # answered, as late
            return
        instant.frames[frame.unit_id] = frame
        instant.last_ns = receive_ns

    def _late(self, time_ns: int) -> bool:
        """Whether a frame of this instant (units' clock) comes after its instant was solved."""
        return time_ns <= self._solved_ns or time_ns in self._solved_recent

    def _plausible(self, time_ns: int, receive_ns: int) -> bool:
        """Whether a frame's instant (units' clock) fits the quorum's newest instant, received at receive_ns."""
        if not 0 <= time_ns <= MAX_TIME_NS:
            return False
        if self._newest is None:
            return True
        newest_ns, newest_receive_ns = self._newest
        ahead_ns = MAX_AHEAD_NS + MAX_CLOCK_RATE * max(receive_ns - newest_receive_ns, 0)
        return newest_ns - MAX_BEHIND_NS <= time_ns <= newest_ns + ahead_ns

    def _restart_clock(self) -> None:
        """Forget the units' time base: the pending instants, the newest solved and taken."""
        self.stats["resyncs"] += 1
        self._pending.clear()
        self._solved_ns = -1
        self._solved_recent.clear()
        self._newest = self._taken_ns = None

    def next_deadline_ns(self) -> int | None:
        """When the oldest incomplete instant falls due (caller's clock), None if nothing is pending."""
        if not self._pending:
            return None
        return min(self._due_ns(i) for i in self._pending.values())

    def _quorum(self, instant: _Instant) -> bool:
        """Whether an instant holds most units' frames."""
        return 2 * len(instant.frames) > self.units

    def _due_ns(self, instant: _Instant) -> int:
        """When an instant is solved if no later one is ready first (caller's clock)."""
        return instant.first_ns + (self.deadline_ns if self._quorum(instant) else MINORITY_DEADLINE_NS)

    def tick(self, now_ns: int, on_pose: Callable[[PoseEstimate], None] | None = None) -> list[PoseEstimate]:
        """Solve every instant that is due, oldest first: the poses, each also given to on_pose as soon as it
        is computed. Predicted windows go to self.windows."""
        if not self._pending:
            return []
        ready = [t for t, i in self._pending.items()
                 if len(i.frames) == self.units or self._quorum(i) and now_ns >= self._due_ns(i)]
        newest_ready = max(ready, default=-1)
        due = sorted(t for t, i in self._pending.items() if t <= newest_ready or now_ns >= self._due_ns(i))
        out = []
        for t in due:
            instant = self._pending.pop(t)
            self._solved_recent.append(t)
            if self._quorum(instant) and t > self._solved_ns:
                self._solved_ns = t
                self._newest = (t, instant.last_ns)
            self.stats["instants"] += 1
            if len(instant.frames) < self.units:
                self.stats["partial_instants"] += 1
            out += self._solve(t, instant, on_pose)
        return out

    def _solve(self, time_ns: int, instant: _Instant, on_pose) -> list[PoseEstimate]:
        uv, area = self._observations(instant)
        if self._fleet is None:
            out, windows = self._solve_each(time_ns, uv, area, instant.last_ns, on_pose)
        else:
            out, windows = self._solve_fleet(time_ns, uv, area, instant.last_ns, on_pose)
        for s, frame in sorted(instant.frames.items()):
            self.windows.append(WindowsFrame(s, frame.frame, time_ns, tuple(windows.get(s, ()))))
        return out

    def _observations(self, instant: _Instant) -> tuple[np.ndarray, np.ndarray]:
        """uv (V, N, S, 2) px and area (V, N, S) px^2 of an instant's frames, NaN where missing."""
        n_markers = len(self.layout.body)
        uv = np.full((len(self.system_ids) * n_markers, self.units, 2), np.nan)
        area = np.full((len(self.system_ids) * n_markers, self.units), np.nan)
        for s, frame in instant.frames.items():
            records = frame.records if isinstance(frame, ReadingsArrays) else np.array(
                [tuple(r) for r in frame.readings], _READINGS)
            at = np.minimum(np.searchsorted(self._known_ids, records["marker_id"]), max(len(self._known_ids) - 1, 0))
            known = self._known_ids[at] == records["marker_id"] if len(self._known_ids) else np.zeros(len(at), bool)
            self.stats["unknown_markers"] += len(records) - int(np.count_nonzero(known))
            place, records = self._known_places[at[known]], records[known]
            uv[place, s, 0], uv[place, s, 1], area[place, s] = records["u"], records["v"], records["area"]
        return uv.reshape(-1, n_markers, self.units, 2), area.reshape(-1, n_markers, self.units)

    def _solve_fleet(self, time_ns: int, uv, area, ready_ns: int, on_pose) -> tuple[list, dict]:
        """Every vehicle in one fleet_fit call: the poses, and the predicted windows per unit."""
        status, rejected, seen, position, quaternion, attitude, covariance, predicted = self._fleet(
            uv, area, self.variance, self._outliers)
        self.seen = dict(zip(self.system_ids, seen.tolist()))
        self.stats["poses"] += int(np.count_nonzero(status == POSE))
        self.stats["unresolved"] += int(np.count_nonzero(status >= UNRESOLVED))
        self.stats["inconsistent"] += int(np.count_nonzero(status == INCONSISTENT))
        self.stats["rejected_readings"] += int(rejected.sum())
        out = []
        for k in np.flatnonzero(status == POSE).tolist():
            sid = self.system_ids[k]
            out.append(PoseEstimate(sid, time_ns, position[k], quaternion[k], attitude[k], covariance[k],
                                    self.seen[sid], ready_ns))
            if on_pose is not None:
                on_pose(out[-1])
        windows: dict[int, list[Window]] = {}
        units, k, m = np.nonzero(~np.isnan(predicted[..., 0]).transpose(2, 0, 1))  # per unit, by vehicle, marker
        for s, marker_id, u, v in zip(units.tolist(), self._marker_ids[k, m].tolist(),
                                      *predicted[k, m, units].T.tolist()):
            windows.setdefault(s, []).append(Window(marker_id, u, v))
        return out, windows

    def _solve_each(self, time_ns: int, uv, area, ready_ns: int, on_pose) -> tuple[list, dict]:
        """One vehicle at a time: the poses, and the predicted windows per unit."""
        n_markers = len(self.layout.body)
        windows: dict[int, list[Window]] = {}
        out = []
        seen_bits = 1 << (np.arange(n_markers)[:, None] + n_markers * np.arange(self.units)[None, :])
        for k, sid in enumerate(self.system_ids):
            seen = ~np.isnan(uv[k, :, :, 0])
            self.seen[sid] = int(seen_bits[seen].sum())
            if not seen.any():
                continue
            try:
                solved = self._estimate(k, time_ns, uv[k], area[k], ready_ns)
            except (np.linalg.LinAlgError, ZeroDivisionError):  # readings no rigid pose explains
                solved = None
            if solved is None:
                self.stats["unresolved"] += 1  # inconsistent ones included
                continue
            estimate, kept = solved
            self.stats["poses"] += 1
            out.append(estimate)
            if on_pose is not None:
                on_pose(estimate)
            if kept.all():
                continue
            markers = estimate.position + self.layout.body @ rotation_matrix(estimate.quaternion).T
            predicted = back_project(self.rig, markers)
            for m, s in zip(*np.nonzero(~kept & ~np.isnan(predicted[..., 0]))):
                windows.setdefault(int(s), []).append(Window(self._frequencies[sid][m], *map(float, predicted[m, s])))
        return out, windows

    def _estimate(self, k: int, time_ns: int, uv, area, ready_ns: int) -> tuple[PoseEstimate, np.ndarray] | None:
        """The pose of the readings uv (N, S, 2) px, area (N, S) px^2 (NaN where missing) with its covariance, and
        the readings it kept (bool (N, S)); None (the variance factor untouched) without a pose, if it stays
        inconsistent, or if any of it is not finite. With the vehicle's average factor known, while the pose is
        inconsistent or its worst reading's w-test exceeds CHI2_READING times the average, that reading is
        dropped and the pose solved again: at most MAX_REJECTED of them, never below three markers seen by two
        units."""
        sid = self.system_ids[k]
        average = None if np.isnan(self.variance[k]) else float(self.variance[k])
        limit = min(MAX_VARIANCE_FACTOR, math.inf if average is None else OUTLIER_RATIO * average)
        chosen = first = None  # first: the fit of every reading when consistent, kept if dropping finds no better
        for rejected in range(MAX_REJECTED + 1):
            fit = self._fit(uv, area)
            if fit is None:
                if rejected == 0:
                    return None
                break
            s2, (tests, worst) = fit[3], fit[4]
            outlying = average is not None and not tests[worst] <= CHI2_READING * average  # NaN too
            consistent = s2 <= (limit if rejected == 0 else REJECTED_RATIO * average)  # not NaN
            if consistent and not outlying:
                chosen = fit, rejected, uv
                break
            droppable = average is not None and rejected < MAX_REJECTED and _solvable_without(uv, worst)
            if consistent and rejected == 0 and not droppable:  # as before: nothing to drop
                chosen = fit, rejected, uv
                break
            if rejected == 0 and consistent:
                first = fit, 0, uv
            if not droppable:
                break
            if rejected == 0:
                uv, area = uv.copy(), area.copy()
            uv[worst], area[worst] = np.nan, np.nan
        if chosen is None:
            chosen = first
        if chosen is None:
            self.stats["inconsistent"] += 1
            self._outliers[k] += 1
            if self._outliers[k] >= OUTLIER_RESET:
                self.variance[k] = np.nan
            return None
        (pose, rotation, normal, s2, _), rejected, uv = chosen
        self.stats["rejected_readings"] += rejected
        if average is not None and s2 * OUTLIER_RATIO >= average:
            s2 = average + VARIANCE_SMOOTHING * (s2 - average)
        attitude = euler_from_quat(pose.quaternion)
        covariance = euler_covariance(normal, s2, attitude, rotation)
        if not np.all(np.isfinite(covariance)):
            return None
        self.variance[k] = s2
        self._outliers[k] = 0
        return PoseEstimate(sid, time_ns, pose.position, pose.quaternion, attitude, covariance, self.seen[sid],
                            ready_ns), ~np.isnan(uv[..., 0])

    def _fit(self, uv, area):
        """The pose of the readings uv (N, S, 2) px, area (N, S) px^2 (NaN where missing), its rotation matrix,
        normal matrix, variance factor (px^2 per px^2 of area) and the readings' w-tests (N, S) with the worst's
        (marker, unit); None without a pose, with any of it not finite or its normal matrix singular."""
        pose = estimate_pose(self.rig, uv, area, self.layout, self.method)
        if pose is None or not (np.all(np.isfinite(pose.position)) and np.all(np.isfinite(pose.quaternion))):
            return None
        rotation = rotation_matrix(pose.quaternion)
        r = reprojection(self.rig, uv, area, self.layout, pose.position, rotation)
        if not np.all(np.isfinite(r.normal)) or np.isnan(r.tests).all():  # the pose's normal matrix singular
            return None
        return pose, rotation, r.normal, r.residual / r.dof, (r.tests, r.worst)


def _solvable_without(uv: np.ndarray, reading: tuple) -> bool:
    """Whether the readings uv (N, S, 2) without one (marker, unit) still hold three markers seen by two units
    and more readings than a pose's 6 unknowns need."""
    seen = ~np.isnan(uv[..., 0])
    seen[reading] = False
    return (seen.sum(axis=1) >= 2).sum() >= 3 and 2 * seen.sum() > 6


class Health:
    """Per vehicle, over the last `window_ns` of readings time: the pose rate (Hz of readings time) and the
    median latency (ms, caller's clock) from an instant's last frame to its pose leaving."""

    def __init__(self, system_ids, window_ns: int = 1_000_000_000):
        self.window_ns = window_ns
        self._poses: dict[int, list[tuple[int, int]]] = {sid: [] for sid in system_ids}  # (time_ns, latency_ns)
        self._newest_ns = -1  # newest readings instant recorded
        self._sent_ns = None  # caller's clock of the last record

    def record(self, estimate: PoseEstimate, sent_ns: int) -> None:
        self._poses[estimate.system_id].append((estimate.time_ns, sent_ns - estimate.ready_ns))
        self._newest_ns = max(self._newest_ns, estimate.time_ns)
        self._sent_ns = sent_ns

    def report(self, now_ns: int) -> dict[int, tuple[float, float]]:
        """system id -> (rate Hz, median latency ms; NaN without poses). Rates are 0 once no pose has left for
        window_ns of the caller's clock (the readings stopped)."""
        stale = self._sent_ns is None or now_ns - self._sent_ns > self.window_ns
        out = {}
        for sid, poses in self._poses.items():
            start = self._newest_ns - self.window_ns
            poses[:] = [p for p in poses if p[0] > start]
            latency = float(np.median([p[1] for p in poses])) * 1e-6 if poses else float("nan")
            out[sid] = (0.0 if stale else len(poses) * 1e9 / self.window_ns, latency)
        return out
