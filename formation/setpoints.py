"""A plan's paths as setpoints on its clock: where each vehicle should be, and how fast, at plan time t.

Paths are a plan's breakpoints (k x 4: t in s, x, y, z in m, K_E; `Plan.paths()` or the plan JSON's "paths"),
all on one clock from 0 to the makespan. Between breakpoints a vehicle moves in a straight line at constant
speed; before 0 it is at its first breakpoint, after its last at its last, at rest.

A flight stack does not follow a setpoint at once: quadstack's reference prefilter (2.94), 1 / (T_f s + 1)^3,
trails a ramp by 3 T_f. `lead_s` advances the setpoints by that much, so the filtered reference, and the
vehicle, is where the plan says at t; the OFFBOARD headless runner and the MAVLink executor both use it.
"""

import numpy as np


def prefilter_lead(tf_pos: float) -> float:
    """The time (s) by which 1 / (T_f s + 1)^3 trails a ramp: 3 T_f, the mean of its impulse response."""
    return 3.0 * tf_pos


class PlanSetpoints:
    """Position (m) and velocity (m/s) setpoints of every vehicle of a plan at plan time t (s)."""

    def __init__(self, paths: list[np.ndarray], lead_s: float = 0.0):
        self.paths = [np.asarray(p, dtype=np.float64).reshape(-1, 4) for p in paths]
        if any(len(p) == 0 or np.any(np.diff(p[:, 0]) < 0) for p in self.paths):
            raise ValueError("every path needs breakpoints in time order")
        self.lead_s = float(lead_s)
        self.makespan = max(float(p[-1, 0]) for p in self.paths) if self.paths else 0.0

    @classmethod
    def from_plan_json(cls, data: dict, lead_s: float = 0.0) -> "PlanSetpoints":
        """From the plan JSON of `quadstack formation plan --json` (its "paths")."""
        return cls([np.asarray(p) for p in data["paths"]], lead_s)

    def __len__(self) -> int:
        return len(self.paths)

    def start(self, vehicle: int) -> np.ndarray:
        return self.paths[vehicle][0, 1:].copy()

    def end(self, vehicle: int) -> np.ndarray:
        return self.paths[vehicle][-1, 1:].copy()

    def planned(self, vehicle: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the plan has the vehicle at plan time t (s), and its velocity: (position m, velocity m/s).
        At a breakpoint the velocity is the one of the segment that starts there."""
        path = self.paths[vehicle]
        times = path[:, 0]
        if t <= times[0] or len(path) == 1:
            return path[0, 1:].copy(), np.zeros(3)
        if t >= times[-1]:
            return path[-1, 1:].copy(), np.zeros(3)
        k = int(np.searchsorted(times, t, side="right")) - 1  # times[k] <= t < times[k + 1]
        span = times[k + 1] - times[k]
        velocity = (path[k + 1, 1:] - path[k, 1:]) / span
        return path[k, 1:] + velocity * (t - times[k]), velocity

    def setpoint(self, vehicle: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The setpoint to send at plan time t (s): the plan lead_s ahead (position m, velocity m/s)."""
        return self.planned(vehicle, t + self.lead_s)

    def all_setpoints(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's setpoint at t: positions (N x 3, m), velocities (N x 3, m/s)."""
        pairs = [self.setpoint(i, t) for i in range(len(self.paths))]
        return np.array([p for p, _ in pairs]), np.array([v for _, v in pairs])

    def all_planned(self, t: float) -> np.ndarray:
        """Every vehicle's planned position at t (N x 3, m)."""
        return np.array([self.planned(i, t)[0] for i in range(len(self.paths))])

    def done(self, t: float) -> bool:
        """Whether plan time t (s) is past the makespan and the lead, so every setpoint rests at its end."""
        return t + self.lead_s >= self.makespan


def there_and_back(paths: list[np.ndarray], hold_s: float) -> list[np.ndarray]:
    """Each path (k x 4), then hold_s (s) at its end, then the path backwards to its start, on one clock.

    Run backwards, a safe plan is safe: at every instant each vehicle is where it was at the mirrored instant
    of the plan, so every pairwise distance is one the plan had. The clock ends at 2 makespan + hold_s."""
    paths = [np.asarray(p, dtype=np.float64).reshape(-1, 4) for p in paths]
    makespan = max(float(p[-1, 0]) for p in paths)
    back_from = makespan + hold_s
    out = []
    for path in paths:
        reverse = path[::-1].copy()
        reverse[:, 0] = back_from + makespan - reverse[:, 0]
        out.append(np.vstack([path, reverse]))
    return out
