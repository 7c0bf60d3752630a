"""Step-response metrics for the ground station's step-test helper: rise time, overshoot, settling time,
peak time and final error of one recorded step. Arrays in, numbers out.

The response is normalised to s = (y - y_initial) / (y_target - y_initial), which mirrors negative steps, and
only samples at or after t_step count. Crossing times are interpolated linearly between samples.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: float | None  # 10 % to 90 % of the step, first crossings; None if 90 % is never reached
    overshoot_pct: float  # largest excursion beyond the target, % of the step size, >= 0
    settling_time_s: float | None  # after t_step, from which y stays within the band; None if not settled
    peak_time_s: float  # after t_step, of the largest excursion in the step's direction
    final_error: float  # mean of y - y_target over the last 10 % of the window, units of y
    band: float  # settling band, fraction of the step size

    def summary(self) -> str:
        rise = "rise not reached" if self.rise_time_s is None else f"rise {self.rise_time_s:.2f} s"
        settling = "not settled" if self.settling_time_s is None else f"settling {self.settling_time_s:.2f} s"
        return f"{rise}, overshoot {self.overshoot_pct:.1f} %, {settling} ({self.band * 100:g} % band)"


def _crossing(t: np.ndarray, s: np.ndarray, i: int, level: float) -> float:
    """Time s reaches `level` between samples i - 1 and i (at t[i] for the first sample)."""
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - s[i - 1]) / (s[i] - s[i - 1]) * (t[i] - t[i - 1]))


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float | None:
    reached = np.flatnonzero(s >= level)
    return _crossing(t, s, int(reached[0]), level) if reached.size else None


def analyse_step(t: np.ndarray, y: np.ndarray, t_step: float, y_initial: float, y_target: float,
                 band: float = 0.05) -> StepMetrics:
    """Metrics of the step from y_initial to y_target commanded at t_step (s); `band` is a fraction of the
    step size. t must increase."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    step = y_target - y_initial
    if step == 0:
        raise ValueError("zero step: y_target equals y_initial")
    if band <= 0:
        raise ValueError(f"band must be positive, got {band}")
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError(f"t and y must be 1-D of the same length, got {t.shape} and {y.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    after = t >= t_step
    if not after.any():
        raise ValueError(f"no samples at or after t_step = {t_step} s")
    t, y = t[after], y[after]
    s = (y - y_initial) / step

    t10, t90 = _first_crossing(t, s, 0.1), _first_crossing(t, s, 0.9)
    rise = None if t90 is None else t90 - t10

    peak = int(np.argmax(s))
    outside = np.flatnonzero(np.abs(s - 1.0) > band)
    if outside.size == 0:
        settling = float(t[0]) - t_step
    elif outside[-1] == s.size - 1:
        settling = None
    else:
        j = int(outside[-1]) + 1  # first sample of the final stay inside the band
        level = 1.0 + band if s[j - 1] > 1.0 else 1.0 - band
        settling = _crossing(t, s, j, level) - t_step

    last = t >= t[-1] - 0.1 * (t[-1] - t_step)
    return StepMetrics(rise_time_s=rise, overshoot_pct=max(0.0, (float(s[peak]) - 1.0) * 100.0),
                       settling_time_s=settling, peak_time_s=float(t[peak]) - t_step,
                       final_error=float(np.mean(y[last] - y_target)), band=band)
