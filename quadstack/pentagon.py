"""The headless pentagon flight of section 2.6 and its metrics (`quadstack fly pentagon`)."""

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.commander import landed_state
from flightstack.geofence import AIRBORNE_HEIGHT
from flightstack.mission import Pentagon
from flightstack.navigator import Phase
from flightstack.params import ParamRegistry
from frames.constants import GRAVITY
from quadstack.flight_log import FlightLogger, start_writers
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle, compile_kernels
from quadstack.recorder import FlightRecord, attitude_error
from sim.gusts import Gusts
from sim.world import World

GROUND_SETTLE_S = 10.0  # s on the floor, disarmed, for the filters to converge before take-off
TIMEOUT_S = 900.0  # s of simulated time before the flight is declared failed
AFTER_LANDING_S = 2.0  # s recorded after the motors stop
TURN_REFERENCE_M = 0.01  # m: the reference is at the corner (yaw_turn_drift_*)
JITTER_WINDOW_S = 1.0  # s: the centred moving average pos_jitter_rms_m subtracts


@dataclass
class PentagonFlight:
    record: FlightRecord
    pentagon: Pentagon
    legs: list[int]
    waypoints_reached: int
    waypoints_total: int
    landed: bool
    wall_seconds: float
    hover_lift: float  # m g of the on-board model (MDL_MASS), N


def fly_pentagon(seed: int = 1, registry: ParamRegistry | None = None, pentagon: Pentagon = Pentagon(),
                 record: bool = True, log: Path | None = None, gusts: Gusts | None = None) -> PentagonFlight:
    """Fly take-off, lead-in, pentagon and landing; every step recorded when `record`, and written to the
    MCAP flight log `log` when given; in the airflow `gusts` when given (still air otherwise). The wall time excludes numba's compilation (see
    lockstep.compile_kernels) and the start of the log's writer process (flight_log.start_writers), and, with a
    log, runs until the file is complete."""
    compile_kernels()
    if log is not None:
        start_writers()
    vehicle = LockstepVehicle(seed, registry, None if gusts is None else World(seed, gusts=gusts))
    stack = vehicle.stack
    rec = FlightRecord()
    rec.true_gyro_bias = vehicle.world.gyro_bias.copy()
    rec.true_accel_bias = vehicle.world.accel_bias.copy()
    takeoff_height = stack.params["MIS_TAKEOFF_ALT"]
    start_xy = tuple(vehicle.world.state[0:2])
    items = pentagon.items(start_xy, takeoff_height)
    legs = pentagon.waypoint_legs(start_xy, takeoff_height)
    settle_steps = int(GROUND_SETTLE_S * 1e9 / CONTROL_PERIOD_NS)
    max_steps = int(TIMEOUT_S * 1e9 / CONTROL_PERIOD_NS)
    after_steps = int(AFTER_LANDING_S * 1e9 / CONTROL_PERIOD_NS)
    wall = time.perf_counter()
    logger = None if log is None else FlightLogger(log, seed, 1, None, stack.params, vehicle.time_ns)
    landed_at, nav, phase = None, None, None
    if logger is not None:
        logger.status(*_status(stack))
    for k in range(max_steps):
        if k == settle_steps:
            stack.start_mission(items)
            nav = stack.navigator
            if logger is not None:
                logger.mission(items)
        vehicle.step()
        if record:
            rec.sample(vehicle)
        if logger is not None:
            logger.step(vehicle)
            now = stack.navigator.phase if stack.navigator else None
            if now is not phase:  # the status can only change with the phase here
                phase = now
                logger.status(*_status(stack))
        if landed_at is None and nav is not None and nav.phase is Phase.LANDED:
            landed_at = k
        if landed_at is not None and k - landed_at >= after_steps:
            break
    if logger is not None:
        logger.close()
    wall = time.perf_counter() - wall
    return PentagonFlight(rec, pentagon, legs, nav.reached, nav.waypoint_total, landed_at is not None, wall,
                         stack.params["MDL_MASS"] * GRAVITY)


def _status(stack) -> tuple[str, bool, str, None]:
    """The flight log's status of a vehicle flown without a commander: MISSION while the navigator flies."""
    return "MISSION" if stack.navigator else "HOLD", stack.armed, landed_state(stack).name, None


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (n, 3) from the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def metrics(flight: PentagonFlight) -> dict:
    """The JSON line of `quadstack fly pentagon` (see README for each field's meaning)."""
    r = flight.record.arrays()
    t = r["time"]
    sim_seconds = float(t[-1] - t[0] + CONTROL_PERIOD_NS * 1e-9)
    active = r["active_waypoint"]
    legs = np.array(flight.legs)
    on_edge = (active >= 0) & (legs[np.maximum(active, 0)] >= 1)
    edges = flight.pentagon.edges()
    cross = np.zeros(int(on_edge.sum()))
    pos_on_edge = r["true_pos"][on_edge]
    leg_on_edge = legs[active[on_edge]]
    for leg in range(1, 6):
        sel = leg_on_edge == leg
        a, b = (np.array(v) for v in edges[leg - 1])
        cross[sel] = _segment_distance(pos_on_edge[sel], a, b)

    flying = r["armed"]
    est_err = r["est_pos"][flying] - r["true_pos"][flying]
    meas_in_flight = np.isin(np.round(r["meas_time"], 6), np.round(t[flying], 6))
    meas_err = r["meas_pos"][meas_in_flight] - r["meas_true_pos"][meas_in_flight]
    att_err = attitude_error(r["est_att"][flying], r["true_att"][flying])
    half = slice(len(t) // 2, None)
    gyro_err = np.mean(r["est_gyro_bias"][half], axis=0) - r["true_gyro_bias"]
    accel_err = np.mean(r["est_accel_bias"][half], axis=0) - r["true_accel_bias"]

    def rms(e):
        return float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) if len(e) else float("nan")

    wall = flight.wall_seconds
    return {
        "waypoints_reached": int(flight.waypoints_reached),
        "waypoints_total": int(flight.waypoints_total),
        "landed": bool(flight.landed),
        "rms_cross_track_m": rms(cross[:, None]),
        "max_cross_track_m": float(cross.max()) if len(cross) else float("nan"),
        "est_pos_rms_m": rms(est_err),
        "meas_pos_rms_m": rms(meas_err),
        "est_att_rms_deg": math.degrees(rms(att_err)),
        "gyro_bias_err_dps": [round(math.degrees(v), 6) for v in gyro_err],
        "accel_bias_err_mps2": [round(float(v), 6) for v in accel_err],
        "sim_seconds": round(sim_seconds, 3),
        "wall_seconds": round(wall, 3),
        "realtime_factor": round(sim_seconds / wall, 1) if wall > 0 else None,
        **_control_bounds(r, flight.hover_lift),
        **_yaw_turn_drift(r),
        **_smoothness(r),
    }


def corner_turns(r: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per corner where the vehicle turns on the spot, while the navigator holds the corner's turn waypoint (one at
    the previous waypoint's position) and the reference has arrived there (within TURN_REFERENCE_M): the true
    horizontal offsets from the corner (n, 2; m, K_E) and the arriving edge (2,; m)."""
    active = r["active_waypoint"]
    first = {w: int(np.argmax(active == w)) for w in np.unique(active[active >= 0])}
    at = {w: r["target_pos"][k] for w, k in first.items()}
    turns = []
    for w in at:
        if w < 2 or w - 1 not in at or w - 2 not in at or not np.array_equal(at[w], at[w - 1]):
            continue
        held = (active == w) & (np.linalg.norm(r["ref_pos"][:, :2] - at[w][:2], axis=1) < TURN_REFERENCE_M)
        if held.any():
            turns.append((r["true_pos"][held, :2] - at[w][:2], at[w][:2] - at[w - 2][:2]))
    return turns


def _yaw_turn_drift(r: dict) -> dict:
    """The yaw coupling: the true horizontal distance (m) from the corner while turning on the spot there
    (corner_turns), its maximum and RMS, and the direction (deg) of the largest drift from the heading of the edge
    arriving at the corner (+ to the left)."""
    drift, direction = [], []
    for offset, edge in corner_turns(r):
        distance = np.linalg.norm(offset, axis=1)
        worst = offset[np.argmax(distance)]
        turn = math.atan2(worst[1], worst[0]) - math.atan2(edge[1], edge[0])
        drift.append(distance)
        direction.append((distance.max(), math.degrees(math.remainder(turn, 2.0 * math.pi))))
    if not drift:
        return {"yaw_turn_drift_max_m": float("nan"), "yaw_turn_drift_rms_m": float("nan"),
                "yaw_turn_drift_dir_deg": float("nan")}
    every = np.concatenate(drift)
    return {"yaw_turn_drift_max_m": round(float(every.max()), 6),
            "yaw_turn_drift_rms_m": round(float(np.sqrt(np.mean(every * every))), 6),
            "yaw_turn_drift_dir_deg": round(max(direction)[1], 3)}


def _smoothness(r: dict) -> dict:
    """Over the steps the controller ran in the air (one stretch, take-off to touch-down): pos_jitter_rms_m, the
    RMS of the true position minus its JITTER_WINDOW_S centred moving average; torque_rate_rms_nmps, the RMS of
    the commanded torque's step difference over Ts (N m/s, the norm over the three axes)."""
    airborne = np.nonzero(np.isfinite(r["ref_yaw"]) & (r["true_pos"][:, 2] > AIRBORNE_HEIGHT))[0]
    window = round(JITTER_WINDOW_S * 1e9 / CONTROL_PERIOD_NS) | 1  # odd: centred
    if len(airborne) < window + 1:
        return {"pos_jitter_rms_m": float("nan"), "torque_rate_rms_nmps": float("nan")}
    span = slice(airborne[0], airborne[-1] + 1)
    pos, torque = r["true_pos"][span], r["torque"][span]
    kernel = np.ones(window) / window
    smooth = np.stack([np.convolve(pos[:, i], kernel, mode="valid") for i in range(3)], axis=1)
    jitter = pos[window // 2: window // 2 + len(smooth)] - smooth
    rate = np.diff(torque, axis=0) / (CONTROL_PERIOD_NS * 1e-9)
    return {"pos_jitter_rms_m": round(float(np.sqrt(np.mean(np.sum(jitter * jitter, axis=1)))), 6),
            "torque_rate_rms_nmps": round(float(np.sqrt(np.mean(np.sum(rate * rate, axis=1)))), 6)}


def _control_bounds(r: dict, hover_lift: float) -> dict:
    """The mu design's bounds (the thesis: tilt < 10 deg, |f - m g| < 2.5 N, |tau_z| < 0.1 N m) over the steps the
    controller ran in the air (true height above AIRBORNE_HEIGHT: on the floor before lift-off and after
    touch-down the lift is not the design's), and the steps of the whole flight in which the mu controllers
    clipped an output."""
    running = np.isfinite(r["ref_yaw"]) & (r["true_pos"][:, 2] > AIRBORNE_HEIGHT)
    tilt = np.arccos(np.clip(np.cos(r["true_att"][running, 0]) * np.cos(r["true_att"][running, 1]), -1.0, 1.0))
    lift_dev = r["lift"][running] - hover_lift
    return {
        "max_tilt_deg": round(math.degrees(float(tilt.max())), 6) if running.any() else float("nan"),
        "max_abs_lift_dev_n": round(float(np.abs(lift_dev).max()), 6) if running.any() else float("nan"),
        "lift_dev_rms_n": round(float(np.sqrt(np.mean(lift_dev * lift_dev))), 6) if running.any() else float("nan"),
        "max_abs_tau_z_nm": round(float(np.abs(r["torque"][running, 2]).max()), 6) if running.any() else float("nan"),
        "saturation_steps": int(np.count_nonzero(r["clips"] > 0)),
    }
