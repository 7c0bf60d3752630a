"""The TFT sensor units of 3.3 (sim/sensor_units.py): projection, windows, visibility, tracking, noise."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from positioning.camera import default_units
from sim.sensor_units import UnitSpec, Vehicle, corner_units, thesis_vehicle

LONE = Vehicle(np.zeros((1, 3)), (1000,), None)  # one bare LED
EXACT = UnitSpec(jitter_px=0.0)


def _one(unit, point, rng, tracks=None, predicted=None, vehicle=LONE, rotation=np.eye(3)):
    readings, tracks = unit.observe(tracks, vehicle, point, rotation, rng, predicted)
    return (readings[0] if readings else None), tracks


def test_projection_matches_positioning_camera():
    """The world's own pinhole projection (3.4) is positioning.camera's for the same poses and intrinsics."""
    rng = np.random.default_rng(1)
    points = rng.uniform([-3, -3, 0], [3, 3, 4], size=(200, 3))
    for unit, cam in zip(corner_units(ceiling_unit=True), default_units(ceiling_unit=True), strict=True):
        np.testing.assert_allclose(unit.R, cam.R, atol=1e-15)
        np.testing.assert_allclose(unit.c, cam.c, atol=1e-15)
        np.testing.assert_allclose(unit.project(points), cam.project(points), rtol=1e-12, atol=1e-9)


def test_noise_free_window_is_whole_pixels_around_the_projection():
    """Without jitter the window is a square of ceil(2 px/m x d) whole pixels: its centre lies within half a
    pixel of the projection on half-pixel steps, its area is the side squared."""
    rng = np.random.default_rng(2)
    unit = corner_units(spec=EXACT)[0]
    for p in rng.uniform([-2, -2, 0.5], [2, 2, 3.5], size=(100, 3)):
        r, _ = _one(unit, p, rng)
        uv = unit.project(p[None])[0]
        side = math.ceil(2.0 * np.linalg.norm(p - unit.c))
        assert r.area == side**2
        assert abs(r.u - uv[0]) <= 0.5 and abs(r.v - uv[1]) <= 0.5
        assert (2 * r.u) % 1 == 0 and (2 * r.v) % 1 == 0


def test_field_of_view():
    """A marker is read only when its projection falls on the panel in front of the pinhole."""
    rng = np.random.default_rng(3)
    unit = corner_units()[0]
    axis = unit.R[2]
    assert _one(unit, unit.c + 3.0 * axis, rng)[0] is not None  # on the optical axis
    assert _one(unit, unit.c - 3.0 * axis, rng)[0] is None  # behind the pinhole
    right = unit.c + 3.0 * axis + 3.0 * 1.2 * unit.R[0]  # 50 deg off axis, beyond the half-width of 43 deg
    assert np.isnan(unit.project(right[None])).any() or not (0 <= unit.project(right[None])[0, 0] < 320)
    assert _one(unit, right, rng)[0] is None


def test_the_body_hides_markers_behind_it():
    """Nose up 20 deg toward unit 0, 6.9 m away and 3 deg above the CoG: the unit is below the vehicle's
    plane. It sees the front marker past the hub's edge and the side markers beside the hub, not the rear
    one, whose ray crosses the hub."""
    rng = np.random.default_rng(4)
    unit = corner_units()[0]
    vehicle = thesis_vehicle()
    position = np.array([-2.0, -2.0, 3.5])
    rotation = Rotation.from_euler("ZYX", [math.pi / 4, math.radians(-20.0), 0.0]).as_matrix()
    to_unit_body = rotation.T @ (unit.c - position)
    assert to_unit_body[2] < 0 and to_unit_body[0] > 0  # below the plane, ahead
    readings, _ = unit.observe(None, vehicle, position, rotation, rng)
    assert [r.marker_id for r in readings] == [vehicle.marker_ids[i] for i in (0, 1, 3)]
    bare = vehicle._replace(body_half_extents=None)
    assert len(unit.observe(None, bare, position, rotation, rng)[0]) == 4


def test_tracking_loss_above_the_speed_limit_and_the_scan():
    """Moving up to max_step_px per frame the window follows; a larger jump loses the marker for
    acquire_frames frames, then the window locks wide (search_side_px) and halves to its steady size."""
    rng = np.random.default_rng(5)
    spec = EXACT
    unit = corner_units(spec=spec)[0]
    p = np.array([0.0, 0.0, 2.0])
    r, tracks = _one(unit, p, rng, tracks={})
    assert r is None and tracks[1000].wait == spec.acquire_frames  # a marker coming into view is scanned for
    tracks = None
    path = p + np.outer(np.arange(20), [0.0, 0.0, 0.05])
    steps = np.linalg.norm(np.diff(unit.project(path), axis=0), axis=1)
    assert 1.0 < steps.min() and steps.max() < spec.max_step_px
    for point in path:
        r, tracks = _one(unit, point, rng, tracks)
        assert r is not None
    steady = r.area
    jump = path[-1] + [0.0, 0.0, 0.2]
    assert np.linalg.norm(unit.project(jump[None]) - unit.project(path[-1:])) > 1.5 * spec.max_step_px
    readings = []
    for _ in range(spec.acquire_frames + 4):
        r, tracks = _one(unit, jump, rng, tracks)
        readings.append(r)
    assert readings[:spec.acquire_frames] == [None] * spec.acquire_frames
    assert [r.area for r in readings[spec.acquire_frames:]] == [32**2, 16**2, steady, steady]


def test_predicted_window_reacquires_at_once():
    """The central unit's back-projection (3.5.1) within predict_tolerance_px of the projection locks the
    window in the frame of the jump, at its steady size; a prediction farther off does not help."""
    rng = np.random.default_rng(6)
    unit = corner_units(spec=EXACT)[0]
    p, jump = np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 2.3])
    _, tracks = _one(unit, p, rng)
    target = unit.project(jump[None])[0]
    good = {1000: tuple(target + [2.0, -2.0])}
    r, _ = _one(unit, jump, rng, tracks, good)
    assert r is not None and r.area == _one(unit, jump, rng)[0].area and abs(r.v - target[1]) <= 0.5
    bad = {1000: tuple(target + [6.0, 0.0])}
    assert _one(unit, jump, rng, tracks, bad)[0] is None


def test_window_centre_noise_statistics():
    """A static marker's window centre is unbiased, with the standard deviation of two rounded, jittered
    edges, sqrt((sigma_edge^2 + 1/12) / 2), sigma_edge proportional to the window's side."""
    rng = np.random.default_rng(7)
    spec = UnitSpec(jitter_px=2.0)
    unit = corner_units(spec=spec)[0]
    p = np.array([0.3, -0.4, 1.2])
    uv = unit.project(p[None])[0]
    samples = [unit.observe(None, LONE, p, np.eye(3), rng)[0][0] for _ in range(4000)]
    err = np.array([[r.u, r.v] for r in samples]) - uv
    area = math.ceil(2.0 * np.linalg.norm(p - unit.c)) ** 2
    sigma = spec.centre_std_px(area)
    assert sigma == pytest.approx(np.sqrt(((2.0 * math.sqrt(area) / 10) ** 2 + 1 / 12) / 2))
    np.testing.assert_array_less(np.abs(err.mean(axis=0)), 4 * sigma / np.sqrt(len(err)))
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.05)


def test_farther_markers_are_noisier():
    """Twice the distance: twice the window side and, once the jitter dominates the rounding, about twice
    the centre's noise."""
    rng = np.random.default_rng(8)
    unit = corner_units(spec=UnitSpec(jitter_px=1.0))[0]
    stds = []
    for d in (3.0, 6.0):
        p = unit.c + d * unit.R[2]
        err = [unit.observe(None, LONE, p, np.eye(3), rng)[0][0].u - unit.project(p[None])[0, 0] for _ in range(3000)]
        stds.append(np.std(err))
    assert 1.7 < stds[1] / stds[0] < 2.1


def test_reproducible_by_seed():
    """The readings are a function of the seed; every frame draws the same amount whatever is visible."""
    vehicle = thesis_vehicle()
    units = corner_units()
    rotation = Rotation.from_euler("ZYX", [0.5, 0.2, -0.1]).as_matrix()

    def run(seed):
        rng = np.random.default_rng(seed)
        return [units[k % 4].observe(None, vehicle, [0.1 * k, 0.0, 1.5], rotation, rng)[0] for k in range(20)]

    assert run(1) == run(1)
    assert run(1) != run(2)
