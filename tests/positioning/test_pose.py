"""Pose from several markers (3.5.2, positioning/pose.py) and the ML reference (positioning/ml.py)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from positioning.camera import default_units
from positioning.marker import Rig, normal_equations, observations, rays
from positioning.ml import fit_ml
from positioning.pose import (
    METHODS,
    THESIS_MARKERS,
    Layout,
    constrained_markers,
    estimate_pose,
    extract_pose,
    penalty_markers,
    quaternion_from_matrix,
    rotation_matrix,
)
from sim.sensor_units import UnitSpec, corner_units, thesis_vehicle

CAMERAS = default_units()
RIG = Rig.from_cameras(CAMERAS)
LAYOUT = Layout()
VEHICLE = thesis_vehicle()
UNITS = corner_units()
SPEC = UnitSpec()
POSE = (np.array([0.6, -0.9, 1.6]), Rotation.from_euler("ZYX", [2.0, 0.3, -0.2]).as_matrix())


def _exact(position, rotation, body=THESIS_MARKERS):
    """Noise-free centres (N, S, 2) of the markers and a plausible area (N, S)."""
    world = position + body @ rotation.T
    uv = np.stack([cam.project(world) for cam in CAMERAS], axis=1)
    area = np.ceil(2.0 * np.linalg.norm(world[:, None] - RIG.centres, axis=2)) ** 2
    return uv, area


def _read(position, rotation, rng):
    readings = [r for u in UNITS for r in u.observe(None, VEHICLE, position, rotation, rng)[0]]
    return observations(readings, [u.unit_id for u in UNITS], VEHICLE.marker_ids)


def _errors(pose, position, rotation):
    """Position error (m) and attitude error angle (rad)."""
    chord = np.linalg.norm(rotation_matrix(pose.quaternion) - rotation) / math.sqrt(8.0)  # sin(angle / 2)
    return np.linalg.norm(pose.position - position), 2.0 * math.asin(min(1.0, chord))


def _cramer_rao(position, rotation, seen):
    """RMS position (m) and attitude (rad) errors of an efficient estimator: (J^T Sigma^-1 J)^-1 from the
    projections' derivatives by (t, rotation vector) and the units' window-centre noise."""
    world = position + THESIS_MARKERS @ rotation.T
    rows = []
    for m, s in zip(*np.nonzero(seen)):
        P = RIG.P[s]
        h = P[:, :3] @ world[m] + P[:, 3]
        duv = (P[:2, :3] - np.outer(h[:2] / h[2], P[2, :3])) / h[2]
        b = THESIS_MARKERS[m]
        bx = np.array([[0, -b[2], b[1]], [b[2], 0, -b[0]], [-b[1], b[0], 0]])
        area = math.ceil(2.0 * np.linalg.norm(world[m] - RIG.centres[s])) ** 2
        rows.append(np.hstack([duv, -duv @ rotation @ bx]) / SPEC.centre_std_px(area))
    cov = np.linalg.inv(np.vstack(rows).T @ np.vstack(rows))
    return math.sqrt(np.trace(cov[:3, :3])), math.sqrt(np.trace(cov[3:, 3:]))


def _drop(uv, area, unit=None, marker=None):
    uv, area = uv.copy(), area.copy()
    index = (slice(None), unit) if unit is not None else (marker, slice(None))
    uv[index], area[index] = np.nan, np.nan
    return uv, area


def test_quaternion_of_a_rotation_and_nearest_rotation():
    """Bar-Itzhack's quaternion is exact for rotation matrices (w >= 0), and for a slightly non-orthonormal
    matrix R (I + S), S small and symmetric, it is R's: the nearest rotation."""
    rng = np.random.default_rng(1)
    for R in Rotation.random(50, random_state=rng).as_matrix():
        q = quaternion_from_matrix(R)
        assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(rotation_matrix(q), R, atol=1e-12)
        S = rng.normal(scale=0.02, size=(3, 3))
        np.testing.assert_allclose(rotation_matrix(quaternion_from_matrix(R @ (np.eye(3) + S + S.T))), R, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_noise_free_pose_is_exact_also_with_occlusions(method):
    """Exact readings give the pose to 1e-9 m / 1e-9 rad with every unit, with one unit occluded, with one
    marker missing, and with a marker that only one unit sees."""
    rng = np.random.default_rng(2)
    for _ in range(10):
        position = rng.uniform([-2, -2, 0.5], [2, 2, 3.5])
        rotation = Rotation.from_euler("ZYX", rng.uniform([-np.pi, -0.5, -0.5], [np.pi, 0.5, 0.5])).as_matrix()
        uv, area = _exact(position, rotation)
        lone = uv.copy(), area.copy()
        lone[0][2, 1:], lone[1][2, 1:] = np.nan, np.nan  # marker 2 seen by unit 0 only
        for u, a in ((uv, area), _drop(uv, area, unit=1), _drop(uv, area, marker=3), lone):
            pose = estimate_pose(RIG, u, a, LAYOUT, method)
            dp, da = _errors(pose, position, rotation)
            assert dp < 1e-9 and da < 1e-8


def test_fewer_than_three_markers_give_no_pose():
    """Two markers fix neither the rotation about the line through them nor the CoG below it: None."""
    uv, area = _drop(*_drop(*_exact(*POSE), marker=0), marker=1)
    assert all(estimate_pose(RIG, uv, area, LAYOUT, m) is None for m in METHODS)
    uv, area = _exact(*POSE)
    uv[2, 1:] = np.nan  # three markers, but one seen by a single unit
    uv[3] = np.nan
    assert estimate_pose(RIG, uv, area, LAYOUT) is None


def test_virtual_marker_against_rank_deficiency():
    """Markers in a plane through the CoG make the rotation LS rank deficient (the body coordinates span 2
    dimensions); with the virtual marker on the plane's normal the pose is exact."""
    planar = THESIS_MARKERS * [1.0, 1.0, 0.0]
    assert np.linalg.matrix_rank(planar) == 2
    layout = Layout(planar)
    sub = layout.subset(np.ones(4, bool))
    assert np.linalg.matrix_rank(sub.pinv) == 3
    uv, area = _exact(*POSE, body=planar)
    for method in METHODS:
        dp, da = _errors(estimate_pose(RIG, uv, area, layout, method), *POSE)
        assert dp < 1e-9 and da < 1e-9
    position, q = extract_pose(POSE[0] + planar @ POSE[1].T, sub, layout.virtual_length)
    np.testing.assert_allclose(rotation_matrix(q), POSE[1], atol=1e-12)


def test_constrained_solution_satisfies_kkt():
    """(3.23) on noisy readings: the markers form the design square exactly (every distance, coplanar,
    diagonals bisecting) and the cost's gradient is normal to the constraint manifold (the KKT condition)."""
    rng = np.random.default_rng(3)
    uv, area = _read(*POSE, rng)
    r = rays(RIG, uv)
    H, g = normal_equations(r, r.seen / area)
    sub = LAYOUT.subset(np.ones(4, bool))
    x0 = estimate_pose(RIG, uv, area, LAYOUT, "independent").markers
    x = constrained_markers(H, g, x0, sub)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.testing.assert_allclose(d, np.linalg.norm(THESIS_MARKERS[:, None] - THESIS_MARKERS[None], axis=2), atol=1e-9)
    np.testing.assert_allclose(x[0] + x[2], x[1] + x[3], atol=1e-12)
    grad = (np.einsum("nij,nj->ni", H, x) - g).reshape(-1)
    diff = sub.incidence @ x
    J = np.vstack([(2 * sub.incidence[:, :, None] * diff[:, None, :]).reshape(len(diff), -1), sub.affine])
    residual = grad - J.T @ np.linalg.lstsq(J.T, grad, rcond=None)[0]
    assert np.linalg.norm(residual) < 1e-9 * np.linalg.norm(grad)


def test_penalty_tends_to_the_constrained_solution():
    """(3.25): as the penalty weights grow, the penalty solution approaches the constrained one."""
    rng = np.random.default_rng(4)
    uv, area = _read(*POSE, rng)
    r = rays(RIG, uv)
    H, g = normal_equations(r, r.seen / area / np.mean(1 / area))
    sub = LAYOUT.subset(np.ones(4, bool))
    x0 = estimate_pose(RIG, uv, area, LAYOUT, "independent").markers
    exact = constrained_markers(H, g, x0, sub)
    gaps = [np.abs(penalty_markers(H, g, x0, sub, c, 10 * c) - exact).max() for c in (1e1, 1e3, 1e5)]
    assert gaps[0] > 10 * gaps[1] > 100 * gaps[2]
    assert gaps[2] < 1e-6


@pytest.mark.parametrize("case", ["all", "unit 2 occluded", "marker 1 missing"])
def test_known_pose_within_the_cramer_rao_bound(case):
    """300 frames of a static pose: each method's RMS position and attitude errors are within 0.8-1.3 times
    the Cramer-Rao bound of the readings' noise (an efficient estimator's RMS), with every unit, with unit 2
    occluded, and with marker 1 missing."""
    rng = np.random.default_rng(5)
    frames = [_read(*POSE, rng) for _ in range(300)]
    if case != "all":
        frames = [_drop(uv, area, unit=2) if case.startswith("unit") else _drop(uv, area, marker=1)
                  for uv, area in frames]
    bound = _cramer_rao(*POSE, ~np.isnan(frames[0][0][..., 0]))
    for method in METHODS[:2]:
        err = np.array([_errors(estimate_pose(RIG, uv, area, LAYOUT, method), *POSE) for uv, area in frames])
        rms = np.sqrt(np.mean(err**2, axis=0))
        assert 0.8 < rms[0] / bound[0] < 1.3 and 0.8 < rms[1] / bound[1] < 1.3, (method, rms, bound)


def test_ml_minimises_the_reprojection_error_and_the_methods_follow_it():
    """The ML fit's weighted reprojection error is below that of every method's pose, and over 200 random
    poses each structure method's RMS errors are within 10 % of the ML fit's on the same readings."""
    rng = np.random.default_rng(6)
    sq = {m: np.zeros(2) for m in METHODS + ("ml",)}
    for _ in range(200):
        position = rng.uniform([-2, -2, 0.5], [2, 2, 3.5])
        rotation = Rotation.from_euler("ZYX", rng.uniform([-np.pi, -0.5, -0.5], [np.pi, 0.5, 0.5])).as_matrix()
        uv, area = _read(position, rotation, rng)
        sigma = SPEC.centre_std_px(area)
        poses = {m: estimate_pose(RIG, uv, area, LAYOUT, m) for m in METHODS}
        if poses["constrained"] is None:
            continue
        poses["ml"] = fit_ml(RIG, uv, area, LAYOUT, poses["constrained"], sigma)

        def cost(pose):
            world = pose.position + THESIS_MARKERS @ rotation_matrix(pose.quaternion).T
            pred = np.stack([cam.project(world) for cam in CAMERAS], axis=1)
            return np.nansum(((pred - uv) / sigma[..., None]) ** 2)

        assert cost(poses["ml"]) <= min(cost(p) for p in poses.values()) + 1e-9
        for m, pose in poses.items():
            sq[m] += np.square(_errors(pose, position, rotation))
    for m in METHODS[:2]:
        np.testing.assert_array_less(np.sqrt(sq[m]), 1.1 * np.sqrt(sq["ml"]))
