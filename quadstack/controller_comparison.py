"""Backstepping against the mu controllers, as section 2.6.2 compares them: the pentagon flown by each on the same
seeds (and, with gusts, in the same airflow: sim/gusts.py of the flight's seed), and the hover yaw-step test
(quadstack/yaw_step.py) in still air; one row per controller of medians and worst values over the seeds."""

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightstack.geofence import AIRBORNE_HEIGHT
from flightstack.params import ParamRegistry
from quadstack.pentagon import PentagonFlight, fly_pentagon, metrics
from quadstack.yaw_step import HOVER_POINT, hover_yaw_step
from sim.gusts import Gusts

#: The controllers compared: name -> the flight-stack parameters that select it.
CONTROLLERS = {
    "backstepping": {"CTRL_TYPE": 0},
    "mu": {"CTRL_TYPE": 1},
    "mu_xy_frame": {"CTRL_TYPE": 1, "MU_XY_FRAME": 1},  # the design note's mitigation of the yaw coupling
}
#: The pentagon's metrics compared (quadstack/pentagon.py; README's table), each worst at its largest.
PENTAGON_METRICS = (
    "rms_cross_track_m", "max_cross_track_m",  # tracking
    "pos_jitter_rms_m", "torque_rate_rms_nmps",  # smoothness
    "lift_dev_rms_n", "torque_rms_nm", "saturation_steps",  # control effort
    "yaw_turn_drift_max_m", "yaw_turn_drift_rms_m",  # the yaw coupling at the corners
    "max_tilt_deg", "max_abs_lift_dev_n", "max_abs_tau_z_nm",  # the mu design's bounds
)
#: The hover yaw-step test's points (m, K_E): the design note's, at the room's origin, and one 2 m from it. In
#: the heading frame (2.69) the position and its reference are rotated about the origin, so there they are zero
#: whatever the yaw, and a controller holding them has nothing to carry into the new heading.
YAW_STEP_POINTS = {"origin": HOVER_POINT, "off_origin": (2.0, 0.0, 2.0)}
YAW_STEP_TF_S = (5.0, 1.0)  # REF_TF_YAW: the default and a fast one


def torque_rms_nm(flight: PentagonFlight) -> list[float]:
    """RMS of the commanded torque per body axis (N m) over the steps the controller ran in the air."""
    r = flight.record.arrays()
    running = np.isfinite(r["ref_yaw"]) & (r["true_pos"][:, 2] > AIRBORNE_HEIGHT)
    torque = r["torque"][running]
    return [round(float(v), 6) for v in np.sqrt(np.mean(torque * torque, axis=0))]


def registry_of(controller: str, **extra) -> ParamRegistry:
    """The parameters of `controller` (CONTROLLERS) and `extra` on the defaults."""
    registry = ParamRegistry()
    for name, value in {**CONTROLLERS[controller], **extra}.items():
        registry.set(name, value)
    return registry


@dataclass
class ControllerRuns:
    """One controller's flights over the seeds: each pentagon's metrics and each yaw step's result."""

    controller: str
    pentagon: list[dict] = field(default_factory=list)
    yaw_steps: dict[tuple[str, float], list[dict]] = field(default_factory=dict)


def fly_controllers(seeds: list[int], gusts: bool, keep: Callable[[str, int, PentagonFlight], None] | None = None,
                    progress: Callable[[str], None] | None = None) -> dict[str, ControllerRuns]:
    """Fly every controller of CONTROLLERS on every seed: the pentagon (in seed's gusts when `gusts`) and the
    yaw steps (still air). keep(controller, seed, flight) is given each pentagon flight (e.g. for plots);
    progress gets one line per flight."""
    runs = {name: ControllerRuns(name) for name in CONTROLLERS}
    for seed in seeds:
        for name, run in runs.items():
            flight = fly_pentagon(seed, registry_of(name), gusts=Gusts(seed) if gusts else None)
            m = metrics(flight)
            m["torque_rms_nm"] = torque_rms_nm(flight)
            run.pentagon.append(m)
            if keep is not None:
                keep(name, seed, flight)
            if progress is not None:
                progress(f"seed {seed} {name}: pentagon {m['waypoints_reached']}/{m['waypoints_total']} waypoints, "
                         f"cross-track {m['rms_cross_track_m']:.3f} m RMS, corner drift "
                         f"{m['yaw_turn_drift_max_m']:.3f} m")
            for point_name, point in YAW_STEP_POINTS.items():
                for tf in YAW_STEP_TF_S:
                    step = hover_yaw_step(seed, registry_of(name, REF_TF_YAW=tf), point)
                    run.yaw_steps.setdefault((point_name, tf), []).append(step)
            if progress is not None:
                progress(f"seed {seed} {name}: yaw steps " + ", ".join(
                    f"{p} {tf:g} s {steps[-1]['displacement_max_m']:.3f} m" for (p, tf), steps in run.yaw_steps.items()))
    return runs


def _median_and_worst(values: list) -> dict:
    """Median and largest over the seeds (per axis for a vector metric)."""
    a = np.array(values, dtype=float)
    median, worst = np.median(a, axis=0), np.max(a, axis=0)
    if a.ndim == 1:
        return {"median": round(float(median), 6), "worst": round(float(worst), 6)}
    return {"median": [round(float(v), 6) for v in median], "worst": [round(float(v), 6) for v in worst]}


def summary_rows(runs: dict[str, ControllerRuns], seeds: list[int], gusts: bool) -> list[dict]:
    """One row per controller: the flights that reached every waypoint and landed, then each metric's median and
    worst over the seeds, then the yaw steps' largest horizontal displacement (m) per point and REF_TF_YAW."""
    rows = []
    for name, run in runs.items():
        complete = sum(m["waypoints_reached"] == m["waypoints_total"] and m["landed"] for m in run.pentagon)
        row = {"controller": name, "params": CONTROLLERS[name], "seeds": seeds, "gusts": gusts,
               "pentagons_completed": int(complete)}
        row |= {k: _median_and_worst([m[k] for m in run.pentagon]) for k in PENTAGON_METRICS}
        row["hover_yaw_step_max_m"] = {
            f"{point}_tf_yaw_{tf:g}s": _median_and_worst([s["displacement_max_m"] for s in steps])
            for (point, tf), steps in run.yaw_steps.items()}
        row["hover_max_m"] = {point: _median_and_worst([s["hover_max_m"] for s in run.yaw_steps[(point, YAW_STEP_TF_S[0])]])
                              for point in YAW_STEP_POINTS}
        rows.append(row)
    return rows
