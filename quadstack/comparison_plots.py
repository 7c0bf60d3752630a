"""The figures of `quadstack compare controllers`: the controllers' pentagon paths seen from above, their commanded
torques, and the drift at the corners while the vehicle turns on the spot (one seed's paths, every seed's worst)."""

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from quadstack.pentagon import PentagonFlight, corner_turns

DPI = 110
COLOURS = {"backstepping": "k", "mu": "tab:red", "mu_xy_frame": "tab:blue"}
AXES = "xyz"


def write_comparison_plots(flights: dict[str, PentagonFlight], drift_max: dict[str, list[float]], seeds: list[int],
                           out_dir: str | Path) -> list[Path]:
    """flights: one seed's pentagon per controller; drift_max: yaw_turn_drift_max_m per controller over `seeds`.
    Writes three PNG files into out_dir (created) and returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_paths_from_above(flights, out / "compare_paths_xy.png"),
            _torques(flights, out / "compare_torques.png"),
            _corner_drift(flights, drift_max, seeds, out / "compare_corner_drift.png")]


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    fig.clear()
    return path


def _paths_from_above(flights: dict[str, PentagonFlight], path: Path) -> Path:
    """True x-y paths (m, K_E) of every controller over the pentagon's edges."""
    fig = Figure(figsize=(7.0, 6.5), layout="constrained")
    ax = fig.add_subplot()
    any_flight = next(iter(flights.values()))
    corners = np.array(any_flight.pentagon.vertices() + any_flight.pentagon.vertices()[:1])
    ax.plot(corners[:, 0], corners[:, 1], color="tab:orange", lw=1.0, ls="--", label="pentagon")
    for name, flight in flights.items():
        r = flight.record.arrays()
        xy = r["true_pos"][r["armed"], :2]
        ax.plot(xy[:, 0], xy[:, 1], color=COLOURS.get(name), lw=0.8, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title("Pentagon paths from above (truth)")
    return _save(fig, path)


def _torques(flights: dict[str, PentagonFlight], path: Path) -> Path:
    """Commanded torques (N m) of every controller against time from arming, the first controller drawn on top."""
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for name, flight in reversed(flights.items()):
        r = flight.record.arrays()
        t = r["time"] - r["time"][np.argmax(r["armed"])]
        for k, ax in enumerate(axes):
            ax.plot(t, r["torque"][:, k], color=COLOURS.get(name), lw=0.6, label=name)
    for k, ax in enumerate(axes):
        ax.set_ylabel(f"$\\tau_{AXES[k]}$ (N m)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize="small", ncol=len(flights))
    axes[-1].set_xlabel("time from arming (s)")
    fig.suptitle("Commanded torques")
    return _save(fig, path)


def corner_offsets(r: dict) -> list[np.ndarray]:
    """Per corner turn (quadstack/pentagon.py corner_turns), the true horizontal offset (m) from the corner while
    held, in the arriving edge's frame: along the edge, then to its left."""
    offsets = []
    for d, edge in corner_turns(r):
        heading = math.atan2(edge[1], edge[0])
        c, s = math.cos(heading), math.sin(heading)
        offsets.append(np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1))
    return offsets


def _corner_drift(flights: dict[str, PentagonFlight], drift_max: dict[str, list[float]], seeds: list[int],
                  path: Path) -> Path:
    """Left: the offset from each corner while turning on the spot, one seed, every corner, in the arriving edge's
    frame. Right: the largest such drift (yaw_turn_drift_max_m) per seed and controller."""
    fig = Figure(figsize=(11.0, 5.0), layout="constrained")
    left, right = fig.subplots(1, 2)
    for name, flight in flights.items():
        for k, offset in enumerate(corner_offsets(flight.record.arrays())):
            left.plot(offset[:, 0], offset[:, 1], color=COLOURS.get(name), lw=0.8, label=name if k == 0 else None)
    left.plot(0.0, 0.0, marker="+", color="tab:orange", ms=12, ls="none", label="corner")
    left.set_aspect("equal")
    left.set_xlabel("along the arriving edge (m)")
    left.set_ylabel("to its left (m)")
    left.grid(True, alpha=0.3)
    left.legend(fontsize="small")
    left.set_title("Drift while turning at the corners")
    width = 0.8 / max(len(drift_max), 1)
    for k, (name, values) in enumerate(drift_max.items()):
        right.bar(np.arange(len(seeds)) + (k - (len(drift_max) - 1) / 2) * width, values, width,
                  color=COLOURS.get(name), label=name)
    right.set_xticks(np.arange(len(seeds)), [str(s) for s in seeds])
    right.set_xlabel("seed")
    right.set_ylabel("yaw_turn_drift_max_m (m)")
    right.grid(True, axis="y", alpha=0.3)
    right.legend(fontsize="small")
    right.set_title("Largest corner drift per seed")
    return _save(fig, path)
