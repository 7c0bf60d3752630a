"""`quadstack positioning calibrate`: the calibration procedure of 3.4, simulated in the default room.

What a user does, and what is simulated here:
1. Set out the calibration object (Table 3.1's eight points) and measure the distances between its vertices
   (all 28 pairs, with a tape: `distance_noise_m`). Its geometry is reconstructed from them (3.1)-(3.3).
2. Stand it at the reference placement, whose pose in K_E the user knows (vertex 1 on a floor mark, edge 1-2
   along +x); it fixes K_E, as in the thesis. Then at the eight spots of `PLACEMENT_PLAN`, 1.8 m from the
   room's centre towards each wall and each corner, roughly turned as listed: those poses are estimated.
3. At each placement, put the marker (LED pointing up) on each vertex in turn while every unit records
   `readings_per_vertex` window centres; they are averaged. The readings are `sim.sensor_units`' (or gaussian
   ones, `noise_px`).
4. Calibrate every unit (`positioning.calibration.calibrate_units`) and write the calibration file.

Why several placements: one placement of Table 3.1 gives each unit 16 equations for P's 11 unknowns, which
determines P (six points not on one plane would do, as the thesis says), but seen from 5 m the object spans
about 60 x 60 px, where focal length trades against distance and the image centre against the viewing
direction. With gaussian readings of 0.3 px (300 averaged) and a 1 mm tape, one placement leaves first-order
standard deviations of about 1.2 px on alpha and 2.5 cm on c; nine placements spread the points over the
panel and in depth, their readings refine the object's shape too, and bring those to 0.08 px and 0.3 cm
(`tests/positioning/test_calibration.py`). With `sim.sensor_units` the windows have whole-pixel edges, so an
averaged reading keeps a bias that depends on where the projection falls within a pixel and that averaging
does not remove: about 0.005 px RMS with its edge jitter of 0.4 px (per 10 px window), 0.04 px with 0.3 px.
`calibrate_units`' variance factor widens the covariance for it.

The true units are `default_units()` with intrinsics drawn uniformly within Table 3.2's ranges.
"""

import math
from datetime import datetime, timezone

import numpy as np
from scipy.spatial.transform import Rotation

from positioning.calibration import (
    TABLE_3_1,
    Calibration,
    Placement,
    average_readings,
    calibrate_units,
    pairwise_distances,
    parameter_sigmas,
    reconstruct_object,
    rotation_error,
    table_3_2,
    to_gauge,
)
from positioning.calibration_file import save_calibration
from positioning.camera import Camera, calibration_matrix, default_units

#: The simulated procedure's defaults: readings averaged per vertex (6 s at 50 Hz) and the tape's error on
#: each distance (m).
READINGS_PER_VERTEX = 300
DISTANCE_NOISE_M = 0.001

#: Table 3.2's value ranges (px): the true intrinsics are drawn uniformly within them.
TABLE_3_2_RANGES = {"alpha_x": (169.38, 170.58), "alpha_y": (169.83, 171.38), "x0": (158.76, 161.39),
                    "y0": (111.07, 115.48), "s": (0.02, 0.63)}

#: The reference placement: vertex 1 on the floor at (-0.40, -0.75) m, edge 1-2 along +x of K_E.
REFERENCE_PLACEMENT = Placement(np.eye(3), np.array([-0.40, -0.75, 0.0]))

#: The other placements: the object's centroid over the floor at (x, y) m, turned by yaw (rad) about z; 1.8 m
#: from the room's centre towards each wall, then towards each corner.
PLACEMENT_PLAN = ((1.8, 0.0, math.pi / 2), (0.0, 1.8, math.pi), (-1.8, 0.0, -math.pi / 2), (0.0, -1.8, 0.0),
                  (1.8, 1.8, math.pi / 4), (-1.8, 1.8, 3 * math.pi / 4), (-1.8, -1.8, -3 * math.pi / 4),
                  (1.8, -1.8, -math.pi / 4))


def placement_at(points, x: float, y: float, yaw: float) -> Placement:
    """The object (n, 3, object frame, m) standing on the floor with its centroid over (x, y) in K_E, turned
    by yaw (rad)."""
    R = Rotation.from_euler("z", yaw).as_matrix()
    centroid = R @ np.asarray(points, float).mean(axis=0)
    return Placement(R, np.array([x - centroid[0], y - centroid[1], 0.0]))


def draw_intrinsics(rng: np.random.Generator, units: list[Camera]) -> list[Camera]:
    """The units with K drawn uniformly within Table 3.2's ranges."""
    out = []
    for unit in units:
        k = {name: rng.uniform(*bounds) for name, bounds in TABLE_3_2_RANGES.items()}
        out.append(Camera(calibration_matrix(k["alpha_x"], k["alpha_y"], k["x0"], k["y0"], k["s"]), unit.R, unit.c))
    return out


#: The simulated room's seed: the SITL's sensor units (quadstack/unit_emitter.py) are room_units(ROOM_SEED),
#: and the positioning service calibrates with it when it finds no calibration file.
ROOM_SEED = 1


def room_units(seed: int = ROOM_SEED) -> list[Camera]:
    """The true units of the room simulate_procedure(seed) calibrates: default_units() with the intrinsics it
    draws (its first stream)."""
    return draw_intrinsics(np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[0]), default_units())


def gaussian_readings(rng: np.random.Generator, units: list[Camera], world_points, noise_px: float,
                      count: int) -> np.ndarray:
    """Window centres (units, placements, n, count, 2) px of the marker at world_points (placements, n, 3)
    in K_E: projection plus gaussian noise noise_px per axis; NaN where the point is off a unit's panel."""
    out = []
    for unit in units:
        uv = unit.project(world_points)
        uv = np.where(unit.in_image(uv)[..., None], uv, np.nan)
        out.append(uv[..., None, :] + rng.normal(scale=noise_px, size=uv.shape[:-1] + (count, 2)))
    return np.array(out)


def sensor_unit_readings(rng: np.random.Generator, units: list[Camera], world_points, count: int) -> np.ndarray:
    """The same from `sim.sensor_units`: each unit's window centres (half pixels, edge jitter growing with the
    window) of an LED pointing up at each point, over `count` frames of steady tracking. The n vertices are
    read as n markers at once (distinct PWM ids): the same statistics as one marker put on each in turn."""
    from sim.sensor_units import SensorUnit, Vehicle

    sensors = [SensorUnit(k, unit.K, unit.R, unit.c) for k, unit in enumerate(units)]
    places, n = np.shape(world_points)[:2]
    ids = {1000 + 10 * i: i for i in range(n)}
    out = np.full((len(units), places, n, count, 2), np.nan)
    for place, points in enumerate(np.asarray(world_points, float)):
        leds = Vehicle(points, tuple(ids), None)  # body frame = K_E (the object stands still)
        for frame in range(count):
            for k, sensor in enumerate(sensors):
                for reading in sensor.observe(None, leds, np.zeros(3), np.eye(3), rng)[0]:
                    out[k, place, ids[reading.marker_id], frame] = reading.u, reading.v
    return out


def simulate_procedure(seed: int = 1, noise_px: float | None = None, units: list[Camera] | None = None,
                       calibration_object=TABLE_3_1, readings_per_vertex: int = READINGS_PER_VERTEX,
                       distance_noise_m: float = DISTANCE_NOISE_M, plan=PLACEMENT_PLAN,
                       placement_noise=(0.05, math.radians(5.0))) -> tuple[Calibration, list[Camera], list[Placement]]:
    """The procedure of the module docstring, as a pure function of its seed: the calibration, the true units
    and the true placements. Readings come from `sim.sensor_units` if noise_px is None, else they are gaussian
    with noise_px (px per axis). The true placements after the reference are `plan`'s poses off by gaussian
    placement_noise (m in x and y, rad in yaw)."""
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
    true_units = draw_intrinsics(streams[0], default_units() if units is None else units)
    truth = np.asarray(calibration_object, float)
    measured = {pair: d + streams[1].normal(scale=distance_noise_m) for pair, d in pairwise_distances(truth).items()}
    shifts = streams[2].normal(size=(len(plan), 3)) * [placement_noise[0], placement_noise[0], placement_noise[1]]
    true_places = [REFERENCE_PLACEMENT] + [placement_at(truth, x + dx, y + dy, yaw + dyaw)
                                           for (x, y, yaw), (dx, dy, dyaw) in zip(plan, shifts)]
    world = np.array([place.apply(truth) for place in true_places])
    readings = (sensor_unit_readings(streams[3], true_units, world, readings_per_vertex) if noise_px is None else
                gaussian_readings(streams[3], true_units, world, noise_px, readings_per_vertex))
    pixels, errors = average_readings(readings)
    reconstructed, _ = reconstruct_object(measured, len(truth))
    sigma = np.nanmean(errors)  # the readings' standard error, pooled over vertices and axes
    calibration = calibrate_units(reconstructed, pixels, REFERENCE_PLACEMENT, sigma, measured, distance_noise_m)
    return calibration, true_units, true_places


def report(calibration: Calibration, true_units: list[Camera], true_places: list[Placement], truth_object) -> dict:
    """Per unit: Table 3.2's quantities estimated and true, their standard deviations, the errors of c (cm)
    and R (deg) against the truth and the reprojection RMS (px); and the object and placement errors."""
    units = []
    for k, (unit, cov, true) in enumerate(zip(calibration.units, calibration.covariances, true_units)):
        units.append({"unit": k + 1, "estimated": unit.table_3_2, "true": table_3_2(true.K),
                      "sigma": parameter_sigmas(cov), "c_error_cm": 100.0 * float(np.linalg.norm(unit.c - true.c)),
                      "R_error_deg": math.degrees(rotation_error(unit.R, true.R)),
                      "rms_reprojection_px": unit.rms_reprojection_px})
    object_error = np.linalg.norm(calibration.object_points - to_gauge(truth_object), axis=1)
    place_error = [float(np.linalg.norm(est.t - true.t)) for est, true in zip(calibration.placements, true_places)]
    return {"units": units, "rms_reprojection_px": calibration.rms_reprojection_px,
            "variance_factor": calibration.variance_factor,
            "object_max_vertex_error_mm": 1000.0 * float(object_error.max()),
            "placement_max_error_cm": 100.0 * max(place_error), "placements": len(calibration.placements)}


def format_report(result: dict) -> str:
    """Table 3.2 per unit, estimated (true in brackets), with the pose errors; then Table 3.2's ranges."""
    names = ("x0", "y0", "alpha_x", "alpha_y", "f_cm", "s")
    digits = {"f_cm": 4}
    lines = [f"{'unit':>5} " + " ".join(f"{n:>18}" for n in names) + f" {'|dc| cm':>8} {'dR deg':>7} {'rms px':>7}"]
    for u in result["units"]:
        cells = " ".join(f"{u['estimated'][n]:8.{digits.get(n, 3)}f} ({u['true'][n]:7.{digits.get(n, 2)}f})"
                         for n in names)
        lines.append(f"{u['unit']:>5} {cells} {u['c_error_cm']:8.2f} {u['R_error_deg']:7.3f} "
                     f"{u['rms_reprojection_px']:7.3f}")
    ranges = [[u["estimated"][n] for u in result["units"]] for n in names]
    lines.append(f"{'range':>5} " + " ".join(f"[{min(v):7.{digits.get(n, 2)}f}, {max(v):7.{digits.get(n, 2)}f}]"
                                            for n, v in zip(names, ranges)))
    sigma = [u["sigma"] for u in result["units"]]
    worst = {"alpha": max(max(s["alpha_x"], s["alpha_y"]) for s in sigma),
             "centre": max(max(s["x0"], s["y0"]) for s in sigma), "f": max(s["f_cm"] for s in sigma),
             "c": 100.0 * max(max(s["c_m"]) for s in sigma),
             "R": math.degrees(max(max(s["rotation_rad"]) for s in sigma))}
    lines.append("1 sigma, worst unit: alpha {alpha:.3f} px, centre {centre:.3f} px, f {f:.4f} cm, c {c:.2f} cm, "
                 "R {R:.3f} deg".format(**worst))
    lines.append(f"{result['placements']} placements; object vertices within {result['object_max_vertex_error_mm']:.2f}"
                 f" mm, placements within {result['placement_max_error_cm']:.2f} cm; reprojection RMS "
                 f"{result['rms_reprojection_px']:.3f} px, variance factor {result['variance_factor']:.2f}")
    return "\n".join(lines)


def run_calibration(out_path, seed: int = 1, noise_px: float | None = None, units: list[Camera] | None = None,
                    calibration_object=TABLE_3_1, readings_per_vertex: int = READINGS_PER_VERTEX,
                    distance_noise_m: float = DISTANCE_NOISE_M) -> dict:
    """Simulate the procedure, print the report, write the calibration file to out_path; returns the report
    with the file's path."""
    calibration, true_units, true_places = simulate_procedure(seed, noise_px, units, calibration_object,
                                                              readings_per_vertex, distance_noise_m)
    result = report(calibration, true_units, true_places, calibration_object)
    metadata = {"object": "Table 3.1" if np.array_equal(calibration_object, TABLE_3_1) else "custom",
                "created": datetime.now(timezone.utc).isoformat(timespec="seconds"), "simulated": True,
                "readings": "sim.sensor_units" if noise_px is None else "gaussian", "seed": seed, "noise_px": noise_px,
                "readings_per_vertex": readings_per_vertex, "placements": len(calibration.placements),
                "distance_noise_m": distance_noise_m, "rms_reprojection_px": calibration.rms_reprojection_px,
                "variance_factor": calibration.variance_factor}
    path = save_calibration(out_path, calibration, metadata)
    print(format_report(result))
    print(f"calibration written to {path}")
    return result | {"path": str(path)}
