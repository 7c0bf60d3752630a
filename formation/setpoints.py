"""A plan's paths as setpoints: where each vehicle should be, and how fast, at plan time and at flight time.

Paths are a plan's breakpoints (k x 4: t in s, x, y, z in m, K_E; `Plan.paths()` or the plan JSON's "paths"),
all on one clock from 0 to the makespan. Between breakpoints a vehicle moves in a straight line at constant
speed; before 0 it is at its first breakpoint, after its last at its last, at rest.

Flown as they are, the paths would have every vehicle jump from rest to full speed at its breakpoints, which
no vehicle does, and quadstack's reference prefilter (2.94), 1 / (T_f s + 1)^3, trails them by 3 T_f and
rounds every corner off. So a `FlightProgram` flies them on a smooth common clock: plan time sigma(t) runs
through each interval between consecutive breakpoints (of any vehicle) on a quintic minimum-jerk law, at rest
at both ends and never faster than real time. The paths are unchanged and every vehicle is where the plan has
it at sigma(t), so every pairwise distance is one the plan had: the plan's proof of safety holds as it is.
The setpoint sent is the prefilter's inverse applied to that motion, u = p + 3 T_f p' + 3 T_f^2 p'' + T_f^3 p''',
so the prefilter's output, the reference the cascades track, is the plan itself.
"""

import numpy as np

#: Flight time per plan time of an interval: the quintic's peak rate, so plan speeds are never exceeded.
STRETCH = 1.875
#: Shortest flight time of an interval (s): shorter ones would need setpoints above 2 m/s (see `FlightProgram`).
MIN_INTERVAL_S = 2.0
#: The prefilter's time constant (REF_TF_POS, s) to fly with, shorter than the flight stack's default 0.5 s:
#: the setpoints undo the prefilter and run about 3 T_f v ahead of the plan, which must stay inside the geofence.
FLIGHT_TF_POS = 0.2
#: Plan time (s) at the targets between a plan and its return in `there_and_back` as flown (7.5 s of flight).
HOLD_AT_TARGETS_S = 4.0


class PlanSetpoints:
    """Position (m) and velocity (m/s) of every vehicle of a plan at plan time t (s)."""

    def __init__(self, paths: list[np.ndarray]):
        self.paths = [np.asarray(p, dtype=np.float64).reshape(-1, 4) for p in paths]
        if not self.paths or any(len(p) == 0 or np.any(np.diff(p[:, 0]) < 0) for p in self.paths):
            raise ValueError("every path needs breakpoints in time order")
        self.makespan = max(float(p[-1, 0]) for p in self.paths)

    @classmethod
    def from_plan_json(cls, data: dict) -> "PlanSetpoints":
        """From the plan JSON of `quadstack formation plan --json` (its "paths")."""
        return cls([np.asarray(p) for p in data["paths"]])

    def __len__(self) -> int:
        return len(self.paths)

    def start(self, vehicle: int) -> np.ndarray:
        return self.paths[vehicle][0, 1:].copy()

    def end(self, vehicle: int) -> np.ndarray:
        return self.paths[vehicle][-1, 1:].copy()

    def breakpoints(self, resolution_s: float = 1e-6) -> np.ndarray:
        """Every vehicle's breakpoint times, sorted, those within resolution_s (s) of the previous one left out."""
        times = np.unique(np.concatenate([p[:, 0] for p in self.paths]))
        keep = np.concatenate([[True], np.diff(times) > resolution_s])
        return times[keep]

    def planned(self, vehicle: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the plan has the vehicle at plan time t (s), and its velocity: (position m, velocity m/s).
        At a breakpoint the velocity is the one of the segment that starts there."""
        path = self.paths[vehicle]
        times = path[:, 0]
        if t < times[0] or len(path) == 1:
            return path[0, 1:].copy(), np.zeros(3)
        if t >= times[-1]:
            return path[-1, 1:].copy(), np.zeros(3)
        k = int(np.searchsorted(times, t, side="right")) - 1  # times[k] <= t < times[k + 1]
        velocity = (path[k + 1, 1:] - path[k, 1:]) / (times[k + 1] - times[k])
        return path[k, 1:] + velocity * (t - times[k]), velocity

    def all_planned(self, t: float) -> np.ndarray:
        """Every vehicle's planned position at plan time t (N x 3, m)."""
        return np.array([self.planned(i, t)[0] for i in range(len(self.paths))])


def _quintic(u: float) -> np.ndarray:
    """s(u) = 10 u^3 - 15 u^4 + 6 u^5 and its first four derivatives at u in [0, 1]."""
    return np.array([u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2, 60 * u - 180 * u * u + 120 * u**3,
                     60 - 360 * u + 360 * u * u, -360 + 720 * u])


class FlightProgram:
    """A plan flown on the smooth common clock (see the module): setpoints at flight time t (s, 0 = the program's
    start) for a vehicle whose prefilter has time constant tf_pos (s; 0: none)."""

    def __init__(self, paths: list[np.ndarray], tf_pos: float, min_interval_s: float = MIN_INTERVAL_S):
        self.plan = PlanSetpoints(paths)
        self.tf_pos = float(tf_pos)
        self.plan_times = self.plan.breakpoints()
        durations = np.maximum(STRETCH * np.diff(self.plan_times), min_interval_s)
        self.flight_times = np.concatenate([[0.0], np.cumsum(durations)])
        self.duration = float(self.flight_times[-1])

    def __len__(self) -> int:
        return len(self.plan)

    def flight_time(self, plan_t: float) -> float:
        """The flight time (s) at which the clock reaches plan time plan_t (s), interpolated between breakpoints."""
        return float(np.interp(plan_t, self.plan_times, self.flight_times))

    def clock(self, t: float) -> np.ndarray:
        """sigma(t) and its first four derivatives at flight time t (s): (5,), in s and s/s^n."""
        k = int(np.searchsorted(self.flight_times, t, side="right")) - 1
        if k < 0 or k >= len(self.plan_times) - 1:
            return np.array([self.plan_times[0 if k < 0 else -1], 0.0, 0.0, 0.0, 0.0])
        span, length = self.plan_times[k + 1] - self.plan_times[k], self.flight_times[k + 1] - self.flight_times[k]
        s = _quintic((t - self.flight_times[k]) / length)
        out = span * s / length ** np.arange(5)
        out[0] += self.plan_times[k]
        return out

    def plan_time(self, t: float) -> float:
        """sigma(t): the plan time (s) at flight time t (s)."""
        return float(self.clock(t)[0])

    def planned(self, vehicle: int, t: float) -> np.ndarray:
        """Where the plan has the vehicle at flight time t (m)."""
        return self.plan.planned(vehicle, self.plan_time(t))[0]

    def all_planned(self, t: float) -> np.ndarray:
        return self.plan.all_planned(self.plan_time(t))

    def setpoint(self, vehicle: int, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The setpoint at flight time t: the prefilter's input u (m) whose output is the plan, and du/dt (m/s)."""
        sigma = self.clock(t)
        p, w = self.plan.planned(vehicle, sigma[0])  # within an interval every path is straight in plan time
        tf = self.tf_pos
        ahead = 3 * tf * sigma[1] + 3 * tf * tf * sigma[2] + tf**3 * sigma[3]  # plan time (s) u runs ahead of p
        rate = sigma[1] + 3 * tf * sigma[2] + 3 * tf * tf * sigma[3] + tf**3 * sigma[4]
        return p + w * ahead, w * rate

    def all_setpoints(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's setpoint at flight time t: positions (N x 3, m), velocities (N x 3, m/s)."""
        pairs = [self.setpoint(i, t) for i in range(len(self.plan))]
        return np.array([p for p, _ in pairs]), np.array([v for _, v in pairs])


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
