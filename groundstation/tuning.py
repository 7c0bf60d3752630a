"""What the tuning plots draw: one quantity's estimate against its setpoint over the last seconds, from a
vehicle's telemetry series (groundstation.vehicle_state.SERIES). Pure: arrays in, arrays out."""

import math
from typing import NamedTuple

import numpy as np

MAX_GAP_S = 0.5  # a setpoint older than this at an estimate's time counts as absent (no flight commanded)


class Quantity(NamedTuple):
    label: str
    unit: str
    axes: tuple[str, ...]
    scale: float  # plotted value = telemetry value * scale


QUANTITIES = {
    "position": Quantity("position", "m", ("x", "y", "z"), 1.0),
    "velocity": Quantity("velocity", "m/s", ("x", "y", "z"), 1.0),
    "attitude": Quantity("attitude", "deg", ("roll", "pitch", "yaw"), math.degrees(1.0)),
    "thrust": Quantity("thrust", "fraction of max", ("collective",), 1.0),
}


def _column(samples, axis: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.fromiter((s[0] for s in samples), float, len(samples))
    v = np.fromiter((np.ravel(s[1])[axis] for s in samples), float, len(samples))
    return t, v


def plot_range(*series: np.ndarray, pad: float = 0.05, least_span: float = 0.1) -> tuple[float, float] | None:
    """(low, high) of the finite values of every series, padded by pad x the span (at least least_span wide,
    in the series' unit) and rounded outwards to a tenth of that span, so that it changes only when the data
    move by a visible amount; None when no value is finite. The tuning plot sets its y range so (uPlot's own
    autoscale turns NaN into an empty plot)."""
    values = np.concatenate([np.ravel(v) for v in series])
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return None
    low, high = float(values.min()), float(values.max())
    span = max(high - low, least_span)
    grid = 10 ** math.floor(math.log10(span / 10))
    centre = (low + high) / 2
    low, high = min(low, centre - span / 2) - pad * span, max(high, centre + span / 2) + pad * span
    return math.floor(low / grid) * grid, math.ceil(high / grid) * grid


def tracking_window(series: dict, quantity: str, axis: int, span_s: float):
    """(t, estimate, setpoint) over the last `span_s` seconds of vehicle time, with t relative to the newest
    sample (<= 0), or None when there is no estimate to draw. The setpoint is interpolated onto the estimate's
    times and is NaN where there is none within MAX_GAP_S (a vehicle on the ground, or in a mode that sends
    none; the plot's y range comes from `plot_range`), so the estimate shows alone. Angles are
    unwrapped so that a yaw crossing +-180 deg draws as one curve."""
    q = QUANTITIES[quantity]
    estimate, setpoint = list(series[quantity]), list(series[f"{quantity}_sp"])
    if len(estimate) < 2:
        return None
    t, y = _column(estimate, axis)
    keep = t >= t[-1] - span_s
    t, y = t[keep], y[keep]
    if quantity == "attitude":
        y = np.unwrap(y)
    sp = np.full(len(t), np.nan)
    if len(setpoint) >= 2:
        ts, ys = _column(setpoint, axis)
        if quantity == "attitude":
            ys = np.unwrap(ys)
        nearest = np.clip(np.searchsorted(ts, t), 1, len(ts) - 1)
        gap = np.minimum(np.abs(t - ts[nearest - 1]), np.abs(ts[nearest] - t))
        present = (gap <= MAX_GAP_S) & (t >= ts[0] - MAX_GAP_S) & (t <= ts[-1] + MAX_GAP_S)
        sp[present] = np.interp(t[present], ts, ys)
        if quantity == "attitude":  # estimate and setpoint unwrapped independently: put them on the same turn
            sp += 2 * math.pi * np.round((y - sp) / (2 * math.pi))
    return t - t[-1], y * q.scale, sp * q.scale
