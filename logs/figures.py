"""Thesis-style PNG figures of a flight: Figs. 2.10-2.13 (3D path, position and yaw, torques, lift),
estimate against truth with +-3 sigma bands, bias estimates, motors and, from a flight log, the EKFs'
innovations. Drawn from a dict of per-step arrays (the keys of quadstack.recorder.FlightRecord, which
`logs.tools.record_from_log` also builds from an MCAP log).

Figures are drawn on `matplotlib.figure.Figure` with the Agg canvas, so no pyplot state is touched and
no display is needed. Angles are plotted in degrees, everything else in SI units.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from frames.room import BOUNDS_M as ROOM

__all__ = ["write_figures"]

FIG_SIZE = (8.0, 5.0)  # in
TALL_FIG_SIZE = (8.0, 7.0)  # in, for four stacked axes
DPI = 110
AXES = "xyz"
ANGLES = ("roll", "pitch", "yaw")
TRUE = {"color": "k", "lw": 1.0}
EST = {"color": "tab:blue", "lw": 1.0, "ls": "--"}
REF = {"color": "tab:orange", "lw": 1.0, "ls": ":"}
DOTS = {"color": "tab:gray", "ls": "none", "marker": ".", "ms": 1.5, "alpha": 0.4}
BAND = {"facecolor": (0.84, 0.15, 0.16, 0.12), "edgecolor": "tab:red", "lw": 0.6, "zorder": 3}


@dataclass(frozen=True)
class Series:
    """One curve of a time plot. With `lower` set, the band between `lower` and `y` is shaded instead."""

    x: np.ndarray  # s
    y: np.ndarray
    label: str
    style: dict = field(default_factory=dict)
    lower: np.ndarray | None = None


def write_figures(r: dict, out_dir: str | Path, vertices: np.ndarray | None = None, hover_lift: float | None = None,
                  title: str = "Flight") -> list[Path]:
    """Write the PNG figures of the arrays `r` into `out_dir` (created if needed); return their paths.
    vertices: mission corners to mark in the 3D path (m, K_E); hover_lift: m g (N) for the lift plot.
    The innovations figure is drawn when `r` has them (flight logs do; the in-memory record does not)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _path_3d(r, vertices, title, out / "path_3d.png"),
        _position_yaw(r, out / "position_yaw.png"),
        _torques(r, out / "torques.png"),
        _lift(r, hover_lift, out / "lift.png"),
        _estimate_position(r, out / "estimate_position.png"),
        _estimate_attitude(r, out / "estimate_attitude.png"),
        _estimate_biases(r, out / "estimate_biases.png"),
        _motors(r, out / "motors.png"),
    ]
    if "innovation_pos" in r:
        paths.append(_innovations(r, out / "innovations.png"))
    return paths


def _save(fig: Figure, path: Path) -> Path:
    """Render `fig` to `path` as PNG and free it."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    fig.clear()
    return path


def _stacked(path: Path, title: str, rows: list[tuple[str, list[Series]]], size=FIG_SIZE) -> Path:
    """Axes stacked over a shared time axis, one per (y label, curves) row, with grids; a row gets a legend
    unless its curve labels repeat the row above's."""
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    above = None
    for ax, (ylabel, curves) in zip(axes, rows):
        for c in curves:
            if c.lower is None:
                ax.plot(c.x, c.y, label=c.label, **c.style)
            else:
                ax.fill_between(c.x, c.lower, c.y, label=c.label, **c.style)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.4)
        labels = [c.label for c in curves]
        if labels != above:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", markerscale=4, frameon=False)
        above = labels
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    return _save(fig, path)


def _path_3d(r: dict, vertices: np.ndarray | None, title: str, path: Path) -> Path:
    """Fig. 2.10: true and planned 3D paths in the room, the mission's vertices marked."""
    fig = Figure(figsize=FIG_SIZE, layout="constrained")
    ax = fig.add_subplot(projection="3d")
    planned = _planned_path(r)
    ax.plot(*r["true_pos"].T, color="k", lw=1.0, label="true path")
    ax.plot(*planned.T, color="tab:orange", lw=1.0, ls="--", marker=".", ms=4, label="planned path (waypoints)")
    if vertices is not None and len(vertices):
        ax.scatter(*np.asarray(vertices).T, color="tab:red", s=40, marker="^", label="mission vertices")
    ax.set_xlim(*ROOM[0])
    ax.set_ylim(*ROOM[1])
    ax.set_zlim(*ROOM[2])
    ax.set_box_aspect([hi - lo for lo, hi in ROOM])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{title}: 3D path (Fig. 2.10)")
    ax.legend(loc="upper left", fontsize="small")
    return _save(fig, path)


def _planned_path(r: dict) -> np.ndarray:
    """Planned path (m): resting start, each waypoint target in the order the navigator held them (the
    armed steps where the target changed), touchdown below the last."""
    target, start = r["target_pos"], r["true_pos"][0]
    held = r["armed"] & np.all(np.isfinite(target), axis=1)
    changed = np.r_[True, np.linalg.norm(np.diff(target, axis=0), axis=1) > 1e-6]
    waypoints = target[held & changed]
    if not len(waypoints):
        return start[None, :]
    return np.array([start, *waypoints, [*waypoints[-1][:2], start[2]]])


def _position_yaw(r: dict, path: Path) -> Path:
    """Fig. 2.11: x, y, z (m) and continuous yaw (deg), true, estimated and reference."""
    t = r["time"]
    rows = [(f"{a} (m)", [Series(t, r["true_pos"][:, k], "true", TRUE),
                          Series(t, r["est_pos"][:, k], "estimate", EST),
                          Series(t, r["ref_pos"][:, k], "reference", REF)]) for k, a in enumerate(AXES)]
    rows.append(("yaw (deg)", [Series(t, np.degrees(np.unwrap(r["true_att"][:, 2])), "true", TRUE),
                               Series(t, np.degrees(r["est_att"][:, 2]), "estimate", EST),
                               Series(t, np.degrees(r["ref_yaw"]), "reference", REF)]))
    return _stacked(path, "Position and yaw (Fig. 2.11)", rows, TALL_FIG_SIZE)


def _torques(r: dict, path: Path) -> Path:
    """Fig. 2.12: commanded torques (N m)."""
    t = r["time"]
    rows = [(f"$\\tau_{a}$ (N m)", [Series(t, r["torque"][:, k], f"$\\tau_{a}$", TRUE)]) for k, a in enumerate(AXES)]
    return _stacked(path, "Commanded torques (Fig. 2.12)", rows)


def _lift(r: dict, hover_lift: float | None, path: Path) -> Path:
    """Fig. 2.13: commanded total lift (N) and the hover lift m g."""
    t = r["time"]
    curves = [Series(t, r["lift"], "lift f", TRUE)]
    if hover_lift is not None:
        curves.append(Series(t[[0, -1]], np.full(2, hover_lift), f"hover m g = {hover_lift:.2f} N",
                             {"color": "tab:red", "lw": 1.0, "ls": "--"}))
    rows = [("f (N)", curves)]
    return _stacked(path, "Commanded total lift (Fig. 2.13)", rows)


def _error_rows(t: np.ndarray, err: np.ndarray, std: np.ndarray, meas_t: np.ndarray, meas_err: np.ndarray,
                labels: list[str]) -> list[tuple[str, list[Series]]]:
    """Per component: measurement error dots, +-3 sigma band and estimate error."""
    return [(label, [Series(meas_t, meas_err[:, k], "measurement error", DOTS),
                     Series(t, 3 * std[:, k], "EKF $\\pm 3\\sigma$", BAND, lower=-3 * std[:, k]),
                     Series(t, err[:, k], "estimate error", {"color": "tab:blue", "lw": 0.8})])
            for k, label in enumerate(labels)]


def _interp_rows(at: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Each column of v (n, k) sampled at times t, linearly interpolated at times `at`."""
    return np.stack([np.interp(at, t, v[:, k]) for k in range(v.shape[1])], axis=1)


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    """Angles (deg) wrapped into [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


def _estimate_position(r: dict, path: Path) -> Path:
    """Position estimate error (m) with its +-3 sigma band, and the raw positioning error."""
    t, mt = r["time"], r["meas_time"]
    meas_err = r["meas_pos"] - _interp_rows(mt, t, r["true_pos"])
    rows = _error_rows(t, r["est_pos"] - r["true_pos"], r["est_pos_std"], mt, meas_err,
                       [f"{a} error (m)" for a in AXES])
    return _stacked(path, "Position: estimate - truth", rows)


def _estimate_attitude(r: dict, path: Path) -> Path:
    """Roll, pitch, yaw estimate error (deg) with its +-3 sigma band, and the raw positioning error."""
    t, mt = r["time"], r["meas_time"]
    true_unwrapped = r["true_att"].copy()
    true_unwrapped[:, 2] = np.unwrap(true_unwrapped[:, 2])
    err, meas_err = (np.degrees(e) for e in (r["est_att"] - r["true_att"],
                                              r["meas_att"] - _interp_rows(mt, t, true_unwrapped)))
    err[:, 2], meas_err[:, 2] = _wrap_deg(err[:, 2]), _wrap_deg(meas_err[:, 2])
    rows = _error_rows(t, err, np.degrees(r["est_att_std"]), mt, meas_err, [f"{a} error (deg)" for a in ANGLES])
    return _stacked(path, "Attitude: estimate - truth", rows)


def _estimate_biases(r: dict, path: Path) -> Path:
    """Gyro (deg/s) and accelerometer (m/s^2) bias estimates against the true constant biases."""
    t = r["time"]
    colors = ("tab:blue", "tab:orange", "tab:green")

    def curves(est: np.ndarray, true: np.ndarray) -> list[Series]:
        return [s for k, a in enumerate(AXES) for s in (
            Series(t, est[:, k], f"{a} estimate", {"color": colors[k], "lw": 1.0}),
            Series(t[[0, -1]], np.full(2, true[k]), f"{a} true", {"color": colors[k], "lw": 1.0, "ls": "--"}))]

    rows = [("gyro bias (deg/s)", curves(np.degrees(r["est_gyro_bias"]), np.degrees(r["true_gyro_bias"]))),
            ("accel bias (m/s$^2$)", curves(r["est_accel_bias"], r["true_accel_bias"]))]
    return _stacked(path, "IMU bias estimates", rows)


def _motors(r: dict, path: Path) -> Path:
    """Motor voltages (V) and rotor speeds (rad/s)."""
    t = r["time"]
    rows = [(label, [Series(t, r[name][:, i], f"motor {i + 1}", {"lw": 0.8}) for i in range(4)])
            for label, name in (("voltage (V)", "volts"), ("rotor speed (rad/s)", "rotor_speed"))]
    return _stacked(path, "Motors", rows)


def _innovations(r: dict, path: Path) -> Path:
    """The EKFs' innovations at each pose update: EKF2's position (mm) and EKF1's attitude (deg)."""
    t = r["innovation_time"]
    dots = {"ls": "none", "marker": ".", "ms": 1.5}
    rows = [(f"{a} (mm)", [Series(t, 1000 * r["innovation_pos"][:, k], f"EKF2 {a}", dots)]) for k, a in enumerate(AXES)]
    rows += [(f"{a} (deg)", [Series(t, np.degrees(r["innovation_att"][:, k]), f"EKF1 {a}", dots)])
             for k, a in enumerate(ANGLES)]
    return _stacked(path, "Innovations (measurement - prediction)", rows, TALL_FIG_SIZE)
