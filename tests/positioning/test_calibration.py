"""Sensor calibration (3.4): the object from its distances (3.1)-(3.3), P by normalised DLT, its RQ factors, and
the simulated procedure, whose errors stay within the first-order bounds of its own noise."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from positioning.calibration import (
    GAUGE,
    TABLE_3_1,
    average_readings,
    calibrate_unit,
    calibrate_units,
    dlt,
    estimate_projection,
    factor_projection,
    initial_guess,
    object_covariance,
    parameter_sigmas,
    reconstruct_object,
    table_3_1_distances,
    table_3_2,
    to_gauge,
)
from positioning.calibration_file import default_path, load_calibration, save_calibration
from positioning.camera import Camera, calibration_matrix, default_units
from quadstack.positioning_calibrate import (
    DISTANCE_NOISE_M,
    READINGS_PER_VERTEX,
    REFERENCE_PLACEMENT,
    draw_intrinsics,
    run_calibration,
    simulate_procedure,
)

#: The gaussian window-centre noise of the precision tests (px per axis), within the 0.2-0.5 px of the unit model.
GAUSSIAN_PX = 0.3

#: Tail probability of every "within the noise" check: 1e-4, so scalars are checked at 3.9 sigma (two-sided).
TAIL = 1e-4
Z = float(np.sqrt(chi2.ppf(1 - TAIL, 1)))


def _free(points):
    mask = np.ones((len(points), 3), bool)
    for vertex, axis in GAUGE:
        mask[vertex, axis] = False
    return mask.ravel()


def _units(seed=3):
    return draw_intrinsics(np.random.default_rng(seed), default_units())


def _error_vector(unit, true: Camera) -> np.ndarray:
    """Estimate minus truth in the order of `Calibration.covariances`."""
    K, Kt = unit.K, true.K
    return np.r_[K[0, 0] - Kt[0, 0], K[1, 1] - Kt[1, 1], K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2], K[0, 1] - Kt[0, 1],
                 Rotation.from_matrix(unit.R @ true.R.T).as_rotvec(), unit.c - true.c]


def _bounds(cov) -> dict:
    """Bounds holding with probability 1 - TAIL: Z sigma on a scalar, the chi-square(3) radius along the worst
    direction for |c| and the rotation angle."""
    sd = np.sqrt(np.diag(cov))
    r3 = math.sqrt(chi2.ppf(1 - TAIL, 3))
    return {"alpha_px": Z * sd[:2].max(), "centre_px": Z * sd[2:4].max(),
            "c_m": r3 * math.sqrt(np.linalg.eigvalsh(cov[8:, 8:]).max()),
            "R_rad": r3 * math.sqrt(np.linalg.eigvalsh(cov[5:8, 5:8]).max())}


# --- 3.4.1: the object from its distances ---------------------------------------------------------------------

def test_table_3_1_is_recovered_from_its_own_distances():
    """Noise-free, (3.3)'s minimum is Table 3.1 itself to 1e-12 m, and every distance is explained."""
    points, residuals = reconstruct_object(table_3_1_distances(), 8)
    np.testing.assert_allclose(points, TABLE_3_1, atol=1e-12)
    assert len(residuals) == 28 and max(abs(r) for r in residuals.values()) < 1e-12


def test_the_gauge_is_fixed_as_table_3_1_stars_it():
    """Vertex 1 at the origin, 2 on +x, 3 in z = 0 with y > 0 (exact zeros), and the object above the floor,
    whichever mirror image or rigid motion the start is in; vertex 4's z is estimated, not fixed."""
    turned = Rotation.from_euler("xyz", [0.3, -1.2, 2.0]).apply(TABLE_3_1) + [1.0, -2.0, 0.5]
    np.testing.assert_allclose(to_gauge(turned), TABLE_3_1, atol=1e-12)
    distances = table_3_1_distances()
    for mirror in ([1, 1, -1], [1, -1, 1], [-1, -1, -1]):
        shake = 0.01 * np.random.default_rng(0).normal(size=(8, 3)) * _free(TABLE_3_1).reshape(8, 3)
        start = TABLE_3_1 * mirror + shake
        points, _ = reconstruct_object(distances, 8, initial=start)
        assert all(points[v, a] == 0.0 for v, a in GAUGE)
        assert points[1, 0] > 0 and points[2, 1] > 0 and points[4:, 2].min() > 0.7
        np.testing.assert_allclose(points, TABLE_3_1, atol=1e-10)
    assert (3, 2) not in GAUGE


def test_reconstruction_converges_from_its_guess_with_distances_missing():
    """Five of the 28 distances unmeasured (23 for 18 unknowns): the shortest-path MDS guess is centimetres
    off, and (3.3) still converges to the object."""
    distances = {pair: d for pair, d in table_3_1_distances().items() if pair not in
                 {(0, 2), (1, 3), (4, 6), (5, 7), (0, 5)}}
    guess = initial_guess(distances, 8)
    assert np.abs(guess - TABLE_3_1).max() > 0.01
    points, _ = reconstruct_object(distances, 8)
    np.testing.assert_allclose(points, TABLE_3_1, atol=1e-9)


def test_noisy_distances_stay_within_the_first_order_covariance():
    """Distances with 2 mm errors: over 300 draws the errors of the 18 free coordinates follow the first-order
    covariance (mean squared Mahalanobis distance 18 within 4 of its standard errors, none past the 1e-4
    chi-square(18) quantile); that covariance puts every coordinate within 7 mm (1 sigma)."""
    sigma = 0.002
    truth = table_3_1_distances()
    cov = object_covariance(TABLE_3_1, list(truth), sigma)[np.ix_(_free(TABLE_3_1), _free(TABLE_3_1))]
    assert np.sqrt(np.diag(cov)).max() < 0.007
    rng = np.random.default_rng(5)
    m2 = []
    for _ in range(300):
        noisy = {pair: d + rng.normal(scale=sigma) for pair, d in truth.items()}
        points, _ = reconstruct_object(noisy, 8)
        e = (points - TABLE_3_1).ravel()[_free(TABLE_3_1)]
        m2.append(e @ np.linalg.solve(cov, e))
    assert max(m2) < chi2.ppf(1 - TAIL, 18)
    assert abs(np.mean(m2) - 18) < 4 * math.sqrt(2 * 18 / len(m2))


# --- P, K, R, c ---------------------------------------------------------------------------------------------

def test_dlt_recovers_the_projection_matrix_up_to_scale():
    """Noise-free, on one placement of the object, the normalised DLT gives P of (3.4) up to a scale factor
    (1e-9 relative), and `estimate_projection`, with or without refinement, P itself."""
    world = REFERENCE_PLACEMENT.apply(TABLE_3_1)
    for unit in _units():
        true = unit.P / np.linalg.norm(unit.P)
        P = dlt(world, unit.project(world))
        np.testing.assert_allclose(P * np.sign(P[2, 3] * true[2, 3]), true, atol=1e-9)
        for refine in (False, True):
            P = estimate_projection(world, unit.project(world), refine)
            np.testing.assert_allclose(P, unit.P, rtol=1e-9, atol=1e-6)


def test_factorisation_gives_upper_triangular_K_rotation_R_and_the_centre():
    """For random cameras and P scaled by any non-zero factor, also negative: K upper triangular with
    positive diagonal and K[2, 2] = 1, R orthonormal with det +1, c the pinhole, all equal to the truth."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        K = calibration_matrix(*rng.uniform([100, 100, 100, 80, -1], [300, 300, 220, 160, 1]))
        true = Camera(K, Rotation.random(random_state=rng).as_matrix(), rng.uniform(-3, 3, 3))
        k, r, c = factor_projection(true.P * rng.choice([-1, 1]) * rng.uniform(0.01, 100))
        assert np.all(np.tril(k, -1) == 0.0) and np.all(np.diag(k) > 0) and k[2, 2] == 1.0
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(k, K, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(r, true.R, atol=1e-12)
        np.testing.assert_allclose(c, true.c, atol=1e-9)


def test_calibrate_unit_is_exact_without_noise_and_reports_table_3_2():
    world = REFERENCE_PLACEMENT.apply(TABLE_3_1)
    for unit in _units():
        cal = calibrate_unit(world, unit.project(world))
        np.testing.assert_allclose(cal.K, unit.K, atol=1e-7)
        np.testing.assert_allclose(cal.c, unit.c, atol=1e-9)
        np.testing.assert_allclose(cal.R, unit.R, atol=1e-10)
        assert cal.rms_reprojection_px < 1e-9
        assert cal.table_3_2["alpha_x"] == cal.K[0, 0] and cal.table_3_2["s"] == cal.K[0, 1]


def test_f_is_the_mean_alpha_over_the_pixel_pitch_as_table_3_2_rounds_it():
    """Table 3.2's f range [6.11, 6.16] cm is its alpha ranges over 320 px / 11.52 cm, averaged over x and y."""
    low = table_3_2(calibration_matrix(169.38, 169.83, 160, 113))["f_cm"]
    high = table_3_2(calibration_matrix(170.58, 171.38, 160, 113))["f_cm"]
    assert (round(low, 2), round(high, 2)) == (6.11, 6.16)


def test_average_readings_leaves_out_lost_windows():
    readings = np.array([[[1.0, 2.0], [3.0, 4.0], [np.nan, np.nan]], [[5.0, 5.0], [np.nan, np.nan], [np.nan, 1.0]]])
    mean, error = average_readings(readings)
    np.testing.assert_allclose(mean[0], [2.0, 3.0])
    np.testing.assert_allclose(error[0], [1.0, 1.0])  # scatter sqrt(2) over sqrt(2)
    assert np.all(np.isnan(mean[1]))  # read once: no standard error, left out


# --- the procedure --------------------------------------------------------------------------------------------

def test_one_placement_of_the_object_leaves_the_units_loose():
    """The thesis's setup, one placement (16 equations for 11 unknowns per unit), with gaussian readings of
    0.3 px (300 averaged) and a 1 mm tape: alpha is uncertain by more than 0.8 px and c by more than 1.5 cm
    (1 sigma, every unit), since 5 m away the object covers some 60 x 60 px; its 1e-4 bounds miss alpha 1 px
    and c 2 cm by far. The procedure's nine placements are 10x tighter on alpha and 5x on c."""
    world = REFERENCE_PLACEMENT.apply(TABLE_3_1)
    pixels = np.array([[u.project(world)] for u in _units()])
    one = calibrate_units(TABLE_3_1, pixels, REFERENCE_PLACEMENT, GAUSSIAN_PX / math.sqrt(READINGS_PER_VERTEX),
                          table_3_1_distances(), DISTANCE_NOISE_M)
    nine, _, _ = simulate_procedure(seed=1, noise_px=GAUSSIAN_PX)
    for cov_one, cov_nine in zip(one.covariances, nine.covariances):
        s1, s9 = parameter_sigmas(cov_one), parameter_sigmas(cov_nine)
        assert min(s1["alpha_x"], s1["alpha_y"]) > 0.8 and min(s1["c_m"]) > 0.015
        assert _bounds(cov_one)["alpha_px"] > 3.0 and _bounds(cov_one)["c_m"] > 0.08
        assert max(s9["alpha_x"], s9["alpha_y"]) < min(s1["alpha_x"], s1["alpha_y"]) / 10
        assert max(s9["c_m"]) < min(s1["c_m"]) / 5


def _check_within_noise(calibration, true_units) -> list[np.ndarray]:
    """Every unit's 11 errors inside the 1e-4 chi-square(11) ellipsoid of its covariance and every scalar
    within Z sigma; returns the normalised errors."""
    z = []
    for unit, cov, true in zip(calibration.units, calibration.covariances, true_units):
        e = _error_vector(unit, true)
        assert e @ np.linalg.solve(cov, e) < chi2.ppf(1 - TAIL, 11)
        sd = np.sqrt(np.diag(cov))
        assert np.all(np.abs(e) < Z * sd)
        z.append(e / sd)
    return z


def test_simulated_calibration_recovers_the_units_within_its_noise():
    """The procedure with gaussian readings (0.3 px, 300 averaged per vertex), a 1 mm tape and nine placements,
    over 10 seeds: the errors stay within the first-order covariance (`_check_within_noise`), the normalised
    errors have RMS near 1 (the covariance is right, not merely loose), the placements are found to 1 cm, and
    the 1e-4 bounds are within alpha 1 px, image centre 2 px, c 2 cm and R 0.3 deg."""
    z, worst = [], {"alpha_px": 0.0, "centre_px": 0.0, "c_m": 0.0, "R_rad": 0.0}
    for seed in range(10):
        calibration, true_units, true_places = simulate_procedure(seed, noise_px=GAUSSIAN_PX)
        assert len(calibration.placements) == 9 and calibration.placements[0] is REFERENCE_PLACEMENT
        for placement, true in zip(calibration.placements, true_places):
            np.testing.assert_allclose(placement.t, true.t, atol=0.01)
        z += _check_within_noise(calibration, true_units)
        for cov in calibration.covariances:
            for name, value in _bounds(cov).items():
                worst[name] = max(worst[name], value)
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((rms > 0.6) & (rms < 1.5)), rms
    assert worst["alpha_px"] < 1.0 and worst["centre_px"] < 2.0
    assert worst["c_m"] < 0.02 and worst["R_rad"] < math.radians(0.3)


def test_noisier_procedure_stays_within_its_own_bounds():
    """With 0.5 px readings and a 2 mm tape the errors still stay within the first-order bounds, which widen
    but stay below alpha 0.7 px, centre 1.1 px, c 3 cm and R 0.4 deg."""
    calibration, true_units, _ = simulate_procedure(seed=7, noise_px=0.5, distance_noise_m=0.002)
    _check_within_noise(calibration, true_units)
    for unit, cov, true in zip(calibration.units, calibration.covariances, true_units):
        e, b = _error_vector(unit, true), _bounds(cov)
        assert np.abs(e[:2]).max() < b["alpha_px"] < 0.7 and np.abs(e[2:4]).max() < b["centre_px"] < 1.1
        assert np.linalg.norm(e[8:]) < b["c_m"] < 0.03 and np.linalg.norm(e[5:8]) < b["R_rad"] < math.radians(0.4)


def test_sensor_unit_readings_calibrate_within_their_own_bounds():
    """The default procedure reads `sim.sensor_units`' windows, whose whole-pixel edges leave the averaged
    readings a bias that averaging does not remove; the variance factor widens the covariance for it, and the
    errors stay within the widened bounds."""
    for seed in (1, 2):
        calibration, true_units, _ = simulate_procedure(seed)
        assert calibration.variance_factor >= 1.0
        _check_within_noise(calibration, true_units)


# --- the file and the command ---------------------------------------------------------------------------------

def test_calibration_file_round_trips(tmp_path):
    calibration, true_units, _ = simulate_procedure(seed=2, readings_per_vertex=50)
    path = save_calibration(tmp_path / "positioning" / "calibration.json", calibration, {"object": "Table 3.1"})
    cameras = load_calibration(path)
    assert len(cameras) == 4
    for cam, unit in zip(cameras, calibration.units):
        assert np.array_equal(cam.K, unit.K) and np.array_equal(cam.R, unit.R) and np.array_equal(cam.c, unit.c)
    data = json.loads(path.read_text())
    assert data["metadata"] == {"object": "Table 3.1"}
    assert set(data["sensor_units"][0]["table_3_2"]) == {"x0", "y0", "alpha_x", "alpha_y", "f_cm", "s"}
    assert default_path("somewhere").as_posix() == "somewhere/positioning/calibration.json"
    data["version"] = 99
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(ValueError):
        load_calibration(tmp_path / "bad.json")


def test_run_calibration_prints_table_3_2_and_writes_the_file(tmp_path, capsys):
    out = tmp_path / "cal.json"
    result = run_calibration(out, seed=4, readings_per_vertex=200)
    text = capsys.readouterr().out
    assert "alpha_x" in text and "range" in text and str(out) in text
    assert len(result["units"]) == 4 and result["path"] == str(out)
    meta = json.loads(out.read_text())["metadata"]
    assert meta["object"] == "Table 3.1" and meta["seed"] == 4 and meta["readings"] == "sim.sensor_units"
    assert meta["distance_noise_m"] == DISTANCE_NOISE_M and "created" in meta
    for unit in result["units"]:
        for name in ("x0", "y0", "alpha_x", "alpha_y", "f_cm", "s"):
            assert abs(unit["estimated"][name] - unit["true"][name]) < Z * unit["sigma"][name]
