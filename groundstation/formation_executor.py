"""Flying a formation plan from the ground station, as a state machine with time and telemetry passed in (no
sockets): the caller feeds it each vehicle's latest time and estimate and sends what it returns.

The plan is every vehicle's piecewise-linear path (t, x, y, z breakpoints, s and m, K_E) on one clock. The
executor streams each vehicle's position and velocity on that path as OFFBOARD setpoints; the plan's clock is
the vehicles' simulated time (their LOCAL_POSITION_NED time_boot_ms), so `quadstack sitl --speed X` flies it
X times faster and a stalled simulation stalls the plan. Phases:

- lead: every vehicle is streamed its start (OFFBOARD needs a fresh stream before the switch), then after
  LEAD_S of vehicle time all are asked for OFFBOARD; the clock starts when all report OFFBOARD;
- running: setpoints at plan time t;
- settling: from the makespan the final points are streamed until every estimate has stayed within ARRIVAL_M
  of its own for ARRIVAL_S (the vehicles' reference prefilter lags the stream, and HOLD holds where a vehicle
  is when it switches) or SETTLE_MAX_S have passed, then all go to HOLD;
- done, or held: proximity (two estimates closer than ds - margin), an abort, or a refused OFFBOARD put every
  vehicle in HOLD at once.
"""

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import enu_to_ned

LEAD_S = 1.0  # s of vehicle time streaming the starts before OFFBOARD is asked for
OFFBOARD_WAIT_S = 5.0  # s of vehicle time after the request for every vehicle to report OFFBOARD
SETPOINT_PERIOD_S = 0.05  # s of vehicle time between setpoints (20 Hz; OFB_TIMEOUT is 0.5 s)
PROXIMITY_MARGIN_M = 0.1  # HOLD all when two estimates come closer than ds minus this
ARRIVAL_M = 0.05  # a vehicle this close to its final point for ARRIVAL_S has arrived
ARRIVAL_S = 1.0
SETTLE_MAX_S = 10.0  # s of vehicle time after the makespan before HOLD regardless
START_TOLERANCE_M = 0.3  # a vehicle may start the plan this far from its path's start
#: SET_POSITION_TARGET_LOCAL_NED type_mask: position and velocity used; acceleration, yaw and yaw rate ignored.
POSITION_AND_VELOCITY = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                         | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


@dataclass(frozen=True)
class Setpoint:
    """Send this vehicle a position (m, K_E) and velocity (m/s, K_E) setpoint."""

    system_id: int
    position: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class ModeRequest:
    """Ask this vehicle for a mode: "OFFBOARD" or "HOLD"."""

    system_id: int
    mode: str


def path_state(path: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and velocity (m/s) at time t (s) on a path of breakpoints (k x 4: t, x, y, z); held (zero
    velocity) before its first and after its last breakpoint. At a breakpoint the next segment's velocity."""
    times = path[:, 0]
    if t <= times[0] or len(path) == 1:
        return path[0, 1:].copy(), np.zeros(3)
    if t >= times[-1]:
        return path[-1, 1:].copy(), np.zeros(3)
    k = int(np.searchsorted(times, t, side="right")) - 1
    dt = times[k + 1] - times[k]
    velocity = (path[k + 1, 1:] - path[k, 1:]) / dt
    return path[k, 1:] + velocity * (t - times[k]), velocity


def closest_pair(positions: dict[int, np.ndarray]) -> tuple[float, int, int] | None:
    """(distance m, system id, system id) of the two closest finite positions, or None with fewer than two."""
    ids = [k for k, p in positions.items() if np.all(np.isfinite(p))]
    if len(ids) < 2:
        return None
    p = np.array([positions[k] for k in ids])
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    d[np.diag_indices(len(ids))] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[i, j]), ids[min(i, j)], ids[max(i, j)]


def not_ready(paths: list[np.ndarray], system_ids: list[int], estimates: dict[int, np.ndarray],
              flying: dict[int, bool]) -> str | None:
    """Why the plan cannot start now (a vehicle unheard, on the ground, or farther than START_TOLERANCE_M from
    its path's start), or None. estimates: positions (m, K_E); flying: armed and in the air."""
    for sid, path in zip(system_ids, paths):
        if sid not in estimates or not np.all(np.isfinite(estimates[sid])):
            return f"vehicle {sid}: no position"
        if not flying.get(sid, False):
            return f"vehicle {sid} is not flying (take off first)"
        off = float(np.linalg.norm(estimates[sid] - path[0, 1:]))
        if off > START_TOLERANCE_M:
            return f"vehicle {sid} is {off:.2f} m from its start (at most {START_TOLERANCE_M} m)"
    return None


def setpoint_message(mav: M.MAVLink, setpoint: Setpoint, time_boot_ms: int = 0):
    """SET_POSITION_TARGET_LOCAL_NED (position and velocity, LOCAL_NED) for a setpoint in K_E."""
    n, e, d = enu_to_ned(setpoint.position)
    vn, ve, vd = enu_to_ned(setpoint.velocity)
    return mav.set_position_target_local_ned_encode(time_boot_ms & 0xFFFFFFFF, setpoint.system_id, 1,
                                                    M.MAV_FRAME_LOCAL_NED, POSITION_AND_VELOCITY, n, e, d, vn, ve, vd,
                                                    0, 0, 0, 0, 0)


class FormationExecutor:
    """One run of a plan: paths[i] is flown by system_ids[i]. `update` returns what to send now."""

    def __init__(self, paths: list[np.ndarray], system_ids: list[int], ds: float,
                 margin: float = PROXIMITY_MARGIN_M):
        if len(paths) != len(system_ids) or len(set(system_ids)) != len(system_ids):
            raise ValueError("one distinct system id per path")
        self.paths = {sid: np.asarray(p, float) for sid, p in zip(system_ids, paths)}
        self.makespan = max(float(p[-1, 0]) for p in self.paths.values())
        self.hold_distance = ds - margin  # m
        self.phase = "lead"  # lead -> running -> settling -> done, or held
        self.reason = ""  # why it is held, or what it is waiting for
        self.plan_time = 0.0  # s on the plan's clock (0 until running)
        self.min_distance: tuple[float, int, int] | None = None  # the closest pair seen so far (m, ids)
        self._anchor: dict[int, float] = {}  # each vehicle's time (s) when the phase's clock started
        self._offboard_asked = False
        self._last_setpoint_s = -math.inf
        self._apart_s = 0.0  # vehicle time (s) when a vehicle was last away from its final point

    @property
    def active(self) -> bool:
        return self.phase in ("lead", "running", "settling")

    def _elapsed(self, vehicle_time_s: dict[int, float]) -> float | None:
        """Vehicle time (s) since the phase's clock started: the slowest vehicle's, None until all have one."""
        if any(sid not in vehicle_time_s for sid in self.paths):
            return None
        if not self._anchor:
            self._anchor = {sid: vehicle_time_s[sid] for sid in self.paths}
        return min(vehicle_time_s[sid] - self._anchor[sid] for sid in self.paths)

    def _hold_all(self, phase: str, reason: str) -> list[ModeRequest]:
        self.phase, self.reason = phase, reason
        return [ModeRequest(sid, "HOLD") for sid in self.paths]

    def abort(self, reason: str = "aborted") -> list[ModeRequest]:
        """Stop now: every vehicle to HOLD (where it is)."""
        return self._hold_all("held", reason) if self.active else []

    def mode_refused(self, system_id: int, text: str) -> list[ModeRequest]:
        """A vehicle refused OFFBOARD: hold them all."""
        return self.abort(f"vehicle {system_id} refused OFFBOARD ({text})")

    def update(self, vehicle_time_s: dict[int, float], estimates: dict[int, np.ndarray],
               modes: dict[int, str]) -> list[Setpoint | ModeRequest]:
        """vehicle_time_s: each vehicle's latest time (s, its time_boot_ms); estimates: positions (m, K_E);
        modes: each vehicle's mode name as its HEARTBEAT says."""
        if not self.active:
            return []
        pair = closest_pair({sid: estimates[sid] for sid in self.paths if sid in estimates})
        if pair is not None:
            if self.min_distance is None or pair[0] < self.min_distance[0]:
                self.min_distance = pair
            if pair[0] < self.hold_distance:
                return self._hold_all("held", f"vehicles {pair[1]} and {pair[2]} {pair[0]:.2f} m apart, "
                                              f"below {self.hold_distance:.2f} m")
        elapsed = self._elapsed(vehicle_time_s)
        if elapsed is None:
            self.reason = "waiting for every vehicle's telemetry"
            return []
        out: list[Setpoint | ModeRequest] = []
        if self.phase == "lead":
            if elapsed >= LEAD_S and not self._offboard_asked:
                self._offboard_asked = True
                self.reason = "waiting for OFFBOARD"
                out += [ModeRequest(sid, "OFFBOARD") for sid in self.paths]
            if self._offboard_asked and all(modes.get(sid) == "OFFBOARD" for sid in self.paths):
                self.phase, self.reason = "running", ""
                self._anchor = {sid: vehicle_time_s[sid] for sid in self.paths}
                elapsed = 0.0
                self._last_setpoint_s = -math.inf
            elif elapsed >= LEAD_S + OFFBOARD_WAIT_S:
                late = [sid for sid in self.paths if modes.get(sid) != "OFFBOARD"]
                return self._hold_all("held", f"vehicles {late} not in OFFBOARD after {OFFBOARD_WAIT_S:g} s")
        if self.phase == "running" and elapsed >= self.makespan:
            self.phase, self.reason = "settling", "waiting for every vehicle to arrive"
            self._last_setpoint_s = -math.inf  # the final points go out now
        if self.phase != "lead":
            self.plan_time = min(elapsed, self.makespan)
        if elapsed - self._last_setpoint_s >= SETPOINT_PERIOD_S or out:
            self._last_setpoint_s = elapsed
            out += [Setpoint(sid, *path_state(path, self.plan_time)) for sid, path in self.paths.items()]
        if self.phase == "settling":
            if not all(sid in estimates and np.linalg.norm(estimates[sid] - path[-1, 1:]) <= ARRIVAL_M
                       for sid, path in self.paths.items()):
                self._apart_s = elapsed
            arrived = elapsed - self._apart_s >= ARRIVAL_S
            if arrived or elapsed >= self.makespan + SETTLE_MAX_S:
                out += self._hold_all("done", "" if arrived else f"not every vehicle arrived in {SETTLE_MAX_S:g} s")
        return out
