"""Single-marker reconstruction (3.5.1, positioning/marker.py) on the corner units of the default room
(ARCHITECTURE.md)."""

import numpy as np
import pytest

from positioning.camera import default_units
from positioning.marker import WEIGHTINGS, Rig, back_project, observations, triangulate
from sim.sensor_units import Vehicle, corner_units

CAMERAS = default_units()
RIG = Rig.from_cameras(CAMERAS)
LONE = Vehicle(np.zeros((1, 3)), (1000,), None)
REGION = ([-2.0, -2.0, 0.5], [2.0, 2.0, 3.5])


def _exact(points):
    """Noise-free window centres (N, S, 2) of K_E points (N, 3)."""
    return np.stack([cam.project(points) for cam in CAMERAS], axis=1)


def _sim_readings(units, point, rng):
    readings = [r for u in units for r in u.observe(None, LONE, point, np.eye(3), rng)[0]]
    uv, area = observations(readings, [u.unit_id for u in units], LONE.marker_ids)
    return uv[0], area[0]


def test_noise_free_rays_intersect_at_the_marker():
    """Exact projections: (3.13), (3.15) and (3.19) all return the marker, to 1e-9 m, in one vectorised call."""
    rng = np.random.default_rng(1)
    points = rng.uniform(*REGION, size=(50, 3))
    uv = _exact(points)
    area = rng.uniform(20, 200, size=uv.shape[:2])
    for weighting in WEIGHTINGS:
        np.testing.assert_allclose(triangulate(RIG, uv, area, weighting), points, atol=1e-9)
    np.testing.assert_allclose(triangulate(RIG, uv[7], area[7], "distance"), points[7], atol=1e-9)


def test_noisy_error_matches_linear_propagation():
    """Gaussian centre noise sigma: the plain estimate's RMS error is sqrt(trace(J J^T)) sigma, J the
    derivative of (3.13) by the 8 centre coordinates (within 8 % over 3000 trials)."""
    rng = np.random.default_rng(2)
    p = np.array([0.7, -1.1, 1.4])
    uv = _exact(p[None])[0]
    sigma, h = 0.3, 1e-4
    J = np.column_stack([(triangulate(RIG, uv + h * e.reshape(4, 2)) - triangulate(RIG, uv - h * e.reshape(4, 2)))
                         / (2 * h) for e in np.eye(8)])
    predicted = sigma * np.sqrt(np.trace(J @ J.T))
    noisy = uv + sigma * rng.standard_normal((3000, 4, 2))
    rms = np.sqrt(np.mean(np.sum((triangulate(RIG, noisy) - p) ** 2, axis=1)))
    assert rms == pytest.approx(predicted, rel=0.08)
    assert 0.004 < predicted < 0.02  # m: 0.3 px at 4-5 m is 7-9 mm per ray


def test_static_marker_accuracy_is_the_thesis_one_centimetre():
    """The default units' noise: a static marker anywhere in the region reconstructs by (3.13) to about 1 cm
    RMS (the thesis: about 1 cm static, 1-2 cm in its 200-position simulation)."""
    rng = np.random.default_rng(3)
    units = corner_units()
    errors = []
    for p in rng.uniform(*REGION, size=(200, 3)):
        uv, area = _sim_readings(units, p, rng)
        errors.append(np.linalg.norm(triangulate(RIG, uv, area) - p))
    assert 0.008 < np.sqrt(np.mean(np.square(errors))) < 0.013


def test_weighted_methods_beat_the_plain_one():
    """On the same simulated readings (1000 positions): the area weighting (3.15) beats the plain LS by more
    than 5 %, and the distance-aware weighting (3.19), whose weights are the inverse ray-distance variances
    of the units' noise (variance ~ area x distance^2), beats (3.15)."""
    rng = np.random.default_rng(4)
    units = corner_units()
    sq = {w: 0.0 for w in WEIGHTINGS}
    for p in rng.uniform(*REGION, size=(1000, 3)):
        uv, area = _sim_readings(units, p, rng)
        for w in WEIGHTINGS:
            sq[w] += np.sum((triangulate(RIG, uv, area, w) - p) ** 2)
    assert sq["area"] < 0.95**2 * sq["plain"]
    assert sq["distance"] < sq["area"]


def test_one_unit_occluded_and_too_few_rays():
    """With one unit's ray missing the marker is still found exactly from the other three; seen by one unit
    it has no position (NaN)."""
    p = np.array([-0.5, 0.8, 2.2])
    uv = _exact(p[None])[0]
    area = np.full(4, 64.0)
    for k in range(4):
        occluded = uv.copy()
        occluded[k] = np.nan
        for w in WEIGHTINGS:
            np.testing.assert_allclose(triangulate(RIG, occluded, area, w), p, atol=1e-9)
    alone = np.full_like(uv, np.nan)
    alone[2] = uv[2]
    assert np.isnan(triangulate(RIG, alone, area, "distance")).all()


def test_back_projection_predicts_the_windows():
    """back_project gives each unit's projection of a point (the windows the central unit sends), NaN where
    the point is behind a unit or off its panel."""
    p = np.array([0.2, 0.3, 1.0])
    np.testing.assert_allclose(back_project(CAMERAS, p), _exact(p[None])[0], atol=1e-9)
    np.testing.assert_allclose(back_project(RIG, np.stack([p, p])), _exact(np.stack([p, p])), atol=1e-9)
    corner = CAMERAS[0].c + 0.3 * CAMERAS[0].R[2] + 0.3 * CAMERAS[0].R[0]  # 45 deg off axis: off the panel
    behind = CAMERAS[0].c - CAMERAS[0].R[2]
    assert np.isnan(back_project(CAMERAS, corner)[0]).all()
    assert np.isnan(back_project(CAMERAS, behind)[0]).all()
