"""One flight log prepared for replay: per-step arrays and lookups by time. Pure (arrays in, arrays out);
the replay app draws what `frame` returns.

Poses are the on-board estimate (what the ground station showed live) and, when the log has it, the
simulation truth. Times are seconds since the start of the run.
"""

from dataclasses import dataclass

import numpy as np

from frames.rotations import quats_from_eulers
from logs import topics
from logs.reader import Event, FlightLog

TRAIL_S = 10.0  # seconds of path behind the cursor


@dataclass
class Frame:
    t_s: float
    position: np.ndarray  # m, K_E (estimate)
    quaternion: np.ndarray  # (w, x, y, z), FLU in K_E (estimate)
    truth_position: np.ndarray | None
    setpoint: np.ndarray | None  # m, K_E: the prefilter's reference
    trail: np.ndarray  # (n, 3) m, the estimate over the last TRAIL_S
    status: str  # mode and armed state at t


class ReplayTrack:
    def __init__(self, log: FlightLog, label: str):
        self.log, self.label = log, label
        log.load([topics.ESTIMATE, topics.TRUTH, topics.REFERENCE, topics.CONTROL, topics.TACHOMETER, topics.STATUS,
                  topics.PARAMS, topics.LOG])
        self.t, self.position = log.column(topics.ESTIMATE, "position")
        _, self.velocity = log.column(topics.ESTIMATE, "velocity")
        _, self.attitude = log.column(topics.ESTIMATE, "attitude")
        self.quaternion = quats_from_eulers(np.ascontiguousarray(self.attitude.reshape(-1, 3)))
        t_truth, truth = log.column(topics.TRUTH, "position")
        self.truth = truth if len(t_truth) == len(self.t) else None
        _, filtered = log.column(topics.REFERENCE, "filtered")  # (n, 3 rows, 4 columns)
        self.reference = filtered.reshape(-1, 3, 4) if len(filtered) else np.zeros((0, 3, 4))
        flying = np.array([m["phase"] is not None for m in log.messages(topics.REFERENCE)[1]], dtype=bool)
        self.reference[~flying] = np.nan  # no navigator: no setpoint
        _, self.attitude_ref = log.column(topics.CONTROL, "attitude_ref")
        _, self.lift = log.column(topics.CONTROL, "lift")
        _, speeds = log.column(topics.TACHOMETER, "rotor_speeds")
        lift_b = log.params_initial().get("MDL_LIFT_B", np.nan)
        self.lift_measured = lift_b * np.sum(speeds**2, axis=1) if len(speeds) else np.zeros(0)
        self.status_t, status_rows = log.messages(topics.STATUS)
        self.status_text = [f"{r['mode']}{' armed' if r['armed'] else ''}" for r in status_rows]
        self.events: list[Event] = log.events()

    @property
    def start_s(self) -> float:
        return float(self.t[0]) if len(self.t) else 0.0

    @property
    def end_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def index(self, t_s: float) -> int:
        """The last step at or before t_s (the first step before the log starts)."""
        return int(np.clip(np.searchsorted(self.t, t_s, side="right") - 1, 0, len(self.t) - 1))

    def frame(self, t_s: float) -> Frame:
        k = self.index(t_s)
        first = int(np.searchsorted(self.t, self.t[k] - TRAIL_S))
        s = int(np.searchsorted(self.status_t, self.t[k], side="right")) - 1
        armed_flight = len(self.reference) == len(self.t) and np.all(np.isfinite(self.reference[k, 0, :3]))
        return Frame(float(self.t[k]), self.position[k], self.quaternion[k],
                     None if self.truth is None else self.truth[k],
                     self.reference[k, 0, :3] if armed_flight else None,
                     self.position[first:k + 1], self.status_text[s] if s >= 0 else "")

    def tracking(self, quantity: str, axis: int, t_s: float, span_s: float):
        """(t relative to the cursor, estimate, setpoint) over [t_s - span_s, t_s] for the tuning plot:
        position and velocity (m, m/s) against the prefilter's value and rate, attitude (deg) against the
        position loop's reference, thrust (N) commanded against the lift of the measured rotor speeds."""
        k = self.index(t_s)
        first = int(np.searchsorted(self.t, self.t[k] - span_s))
        sl = slice(first, k + 1)
        if quantity == "position":
            est, sp = self.position[sl, axis], self.reference[sl, 0, axis]
        elif quantity == "velocity":
            est, sp = self.velocity[sl, axis], self.reference[sl, 1, axis]
        elif quantity == "attitude":
            est, sp = np.degrees(self.attitude[sl, axis]), np.degrees(self.attitude_ref[sl, axis])
        else:
            est, sp = self.lift_measured[sl], self.lift[sl]
        keep = np.isfinite(est) & np.isfinite(sp)
        if keep.sum() < 2:
            return None
        t = self.t[sl][keep]
        return t - self.t[k], est[keep], sp[keep]
