"""`quadstack bench positioning`: Table 3.3 reproduced, the pose methods of 3.5.2 against the ML fit.

Random poses of the thesis's quadrotor (sim.sensor_units.thesis_vehicle) in the default room
(ARCHITECTURE.md): the CoG uniform in x, y in [-2, 2] m (the pentagon's circle, 1 m from the walls), z in [0.5, 3.5] m; roll and pitch uniform
in +-30 deg, any yaw. The four corner units read every pose once, steadily tracking (no losses). For each
method of positioning.pose: the mean time per pose (ms, Table 3.3's Delta t_tot; `time_markers_ms` up to
the markers' positions, Delta t_mar), the RMS of the 3D position error (cm) and of the attitude error angle
(deg) over the poses every method resolves. The ML fit (positioning.ml, started from the constrained
method, weighted by the units' true window-centre noise, UnitSpec.centre_std_px) is the reference;
`ratio_to_ml` is each method's RMS over the ML fit's on the same readings. `independent` is the thesis's
starting point (markers triangulated alone, then the extraction), outside Table 3.3.

`single_marker`: the simulation of section 3.6, 200 positions of a lone marker in the same region,
reconstructed by (3.13), (3.15) and (3.19); `single_marker_rms_cm` is the plain method's. `noise_sweep`: the
same figures per window-edge jitter (UnitSpec.jitter_px, px for a 10 px window), with the window centres'
measured RMS error per axis (whole-pixel rounding included: it floors at about 0.26 px).
"""

import json
import time

import numpy as np
from scipy.spatial.transform import Rotation

from positioning.camera import default_units
from positioning.marker import WEIGHTINGS, Rig, observations, triangulate
from positioning.ml import fit_ml
from positioning.pose import Layout, estimate_pose, reconstruct_markers, rotation_matrix
from sim.sensor_units import UnitSpec, Vehicle, corner_units, thesis_vehicle

METHODS = ("constrained", "penalty")
REGION = (np.array([-2.0, -2.0, 0.5]), np.array([2.0, 2.0, 3.5]))  # m, K_E
TILT = np.radians(30.0)
SWEEP_PX = (0.05, 0.1, 0.2, 0.5, 1.0)
SINGLE_MARKER_POSITIONS = 200
TIME_LIMIT_MS = 1.0
RATIO_LIMIT = 1.1


def random_poses(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """CoG positions (n, 3), m, and body -> K_E rotations (n, 3, 3) in the benchmark's region."""
    positions = rng.uniform(*REGION, size=(n, 3))
    rpy = np.column_stack([rng.uniform(-TILT, TILT, n), rng.uniform(-TILT, TILT, n), rng.uniform(-np.pi, np.pi, n)])
    return positions, Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()


def _read(units, vehicle, position, rotation, rng):
    """uv (N, S, 2) px and area (N, S) px^2 of one steady frame."""
    return observations([r for u in units for r in u.observe(None, vehicle, position, rotation, rng)[0]],
                        [u.unit_id for u in units], vehicle.marker_ids)


def _errors(poses, positions, rotations):
    """Position (cm) and attitude (deg) errors per pose, NaN where there is no pose."""
    pos = np.full(len(poses), np.nan)
    att = np.full(len(poses), np.nan)
    for i, p in enumerate(poses):
        if p is not None:
            pos[i] = 100.0 * np.linalg.norm(p.position - positions[i])
            chord = np.linalg.norm(rotation_matrix(p.quaternion) - rotations[i]) / np.sqrt(8.0)  # sin(angle / 2)
            att[i] = np.degrees(2.0 * np.arcsin(min(chord, 1.0)))
    return pos, att


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def _timed(solve, items, repeats: int) -> tuple[list, float]:
    """solve(*item) for every item: the results and the mean time per item (ms), the best of `repeats`
    passes (other processes share the machine)."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        results = [solve(*item) for item in items]
        best = min(best, time.perf_counter() - start)
    return results, 1e3 * best / len(items)


def _evaluate(rig, layout, readings, positions, rotations, spec: UnitSpec, repeats: int = 0) -> dict:
    """Every method and the ML fit (with the units' true noise, spec) on the same readings; timed (the best
    of `repeats` passes) unless repeats is 0."""
    results, errors = {}, {}
    for method in METHODS + ("independent",):
        poses, ms = _timed(lambda uv, area: estimate_pose(rig, uv, area, layout, method), readings, max(repeats, 1))
        errors[method] = (poses, _errors(poses, positions, rotations))
        results[method] = {"time_ms": ms} if repeats else {}
        if repeats:
            results[method]["time_markers_ms"] = _timed(
                lambda uv, area: reconstruct_markers(rig, uv, area, layout, method), readings, repeats)[1]
    ml, ms = _timed(lambda uv, area, p: None if p is None else fit_ml(rig, uv, area, layout, p,
                                                                      spec.centre_std_px(area)),
                    [(uv, area, p) for (uv, area), p in zip(readings, errors["constrained"][0])], 1)
    errors["ml"] = (ml, _errors(ml, positions, rotations))
    results["ml"] = {"time_ms": ms} if repeats else {}
    ok = np.all([np.isfinite(e[1][0]) for e in errors.values()], axis=0)
    for name, (_, (pos, att)) in errors.items():
        results[name].update(pos_rms_cm=_rms(pos[ok]), att_rms_deg=_rms(att[ok]))
    for name in METHODS + ("independent",):
        results[name]["ratio_to_ml"] = {"pos": results[name]["pos_rms_cm"] / results["ml"]["pos_rms_cm"],
                                        "att": results[name]["att_rms_deg"] / results["ml"]["att_rms_deg"]}
    results["poses_resolved"] = int(ok.sum())
    return results


def _single_marker(rig, units, rng) -> dict:
    """RMS error (cm) of a lone marker at random positions, per weighting."""
    lone = Vehicle(np.zeros((1, 3)), (1000,), None)
    points = rng.uniform(*REGION, size=(SINGLE_MARKER_POSITIONS, 3))
    errors = {w: [] for w in WEIGHTINGS}
    for p in points:
        uv, area = _read(units, lone, p, np.eye(3), rng)
        for w in WEIGHTINGS:
            errors[w].append(np.linalg.norm(triangulate(rig, uv, area, w)[0] - p))
    return {w: 100.0 * _rms(np.array(e)[np.isfinite(e)]) for w, e in errors.items()}


def _centre_rms_px(units, vehicle, positions, rotations, rng) -> float:
    """Measured RMS error (px, per axis) of the window centres against the true projections."""
    err = []
    for p, R in zip(positions, rotations):
        for u in units:
            truth = u.project(p + vehicle.markers_body @ R.T)
            for r in u.observe(None, vehicle, p, R, rng)[0]:
                err.append(np.array([r.u, r.v]) - truth[vehicle.marker_ids.index(r.marker_id)])
    return _rms(np.array(err))


def measure(poses: int = 2000, seed: int = 1, noise_px: float | None = None) -> dict:
    """Table 3.3 on `poses` random poses (seeded), the single-marker test and the noise sweep."""
    rng = np.random.default_rng(seed)
    spec = UnitSpec() if noise_px is None else UnitSpec(jitter_px=noise_px)
    rig = Rig.from_cameras(default_units())
    layout = Layout()
    vehicle = thesis_vehicle()
    positions, rotations = random_poses(poses, rng)
    units = corner_units(spec=spec)
    readings = [_read(units, vehicle, p, R, rng) for p, R in zip(positions, rotations)]
    main = _evaluate(rig, layout, readings, positions, rotations, spec, repeats=3)
    single = _single_marker(rig, units, rng)
    sweep = []
    for level in SWEEP_PX:
        level_spec = spec._replace(jitter_px=level)
        level_units = corner_units(spec=level_spec)
        level_readings = [_read(level_units, vehicle, p, R, rng) for p, R in zip(positions, rotations)]
        figures = _evaluate(rig, layout, level_readings, positions, rotations, level_spec)
        sweep.append({"jitter_px": level,
                      "centre_rms_px": _centre_rms_px(level_units, vehicle, positions[:200], rotations[:200], rng),
                      "single_marker_rms_cm": _single_marker(rig, level_units, rng)["plain"],
                      "methods": {m: figures[m] for m in METHODS}, "independent": figures["independent"],
                      "ml": figures["ml"]})
    met = {m: main[m]["time_ms"] <= TIME_LIMIT_MS and max(main[m]["ratio_to_ml"].values()) <= RATIO_LIMIT
           for m in METHODS}
    rays_per_marker = np.bincount(np.concatenate([(~np.isnan(uv[..., 0])).sum(axis=1) for uv, _ in readings]),
                                  minlength=len(units) + 1)
    return {"poses": poses, "seed": seed, "jitter_px": spec.jitter_px,
            "centre_rms_px": _centre_rms_px(units, vehicle, positions[:200], rotations[:200], rng),
            "markers_seen_by_k_units": rays_per_marker.tolist(),
            "poses_resolved": main["poses_resolved"], "methods": {m: main[m] for m in METHODS},
            "independent": main["independent"], "ml": main["ml"], "single_marker_rms_cm": single["plain"],
            "single_marker": single, "noise_sweep": sweep,
            "targets": {"time_ms_max": TIME_LIMIT_MS, "rms_ratio_to_ml_max": RATIO_LIMIT, "met": met}}


def add_arguments(parser) -> None:
    parser.add_argument("--poses", type=int, default=2000, help="random poses (default 2000)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the poses and the noise (default 1)")
    parser.add_argument("--noise-px", type=float, default=None,
                        help="window-edge jitter, px for a 10 px window (default: the units' 0.4)")


def run(args) -> int:
    print(json.dumps(measure(args.poses, args.seed, args.noise_px)))
    return 0
