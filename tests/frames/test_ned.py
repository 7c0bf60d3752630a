"""The ENU/FLU <-> NED/FRD conversions round-trip and agree with the frame-swap matrices."""

import math

import numpy as np
import pytest

from frames.ned import (
    ENU_TO_NED,
    GeoOrigin,
    enu_to_ned,
    euler_enu_to_ned,
    euler_ned_to_enu,
    flu_to_frd,
    ned_to_enu,
    pose_covariance_enu_to_ned,
    quat_enu_to_ned,
    quat_ned_to_enu,
    rotation_ned_frd,
)
from frames.rotations import euler_from_quat, quat_from_euler, rot_body_to_world, rot_from_quat

rng = np.random.default_rng(3)


def test_world_axes():
    """K_E +y is north, +x east, +z up: in NED that is (1, 0, 0), (0, 1, 0), (0, 0, -1)."""
    np.testing.assert_array_equal(enu_to_ned([0, 1, 0]), [1, 0, 0])
    np.testing.assert_array_equal(enu_to_ned([1, 0, 0]), [0, 1, 0])
    np.testing.assert_array_equal(enu_to_ned([0, 0, 1]), [0, 0, -1])
    v = rng.normal(size=3)
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(ENU_TO_NED @ v, enu_to_ned(v))


def test_heading_conventions():
    """Facing east (ENU yaw 0) is NED yaw 90 deg; facing north (ENU yaw 90 deg) is NED yaw 0."""
    assert euler_enu_to_ned(0.0, 0.0, 0.0)[2] == pytest.approx(math.pi / 2)
    assert euler_enu_to_ned(0.0, 0.0, math.pi / 2)[2] == pytest.approx(0.0)
    # nose up is positive pitch in FRD/NED and negative in FLU/ENU ((2.1) rotates +x towards -z for theta > 0)
    nose = rot_body_to_world(0.0, 0.2, 0.0) @ [1, 0, 0]
    assert nose[2] < 0 and euler_enu_to_ned(0.0, 0.2, 0.0)[1] == -0.2


@pytest.mark.parametrize("k", range(30))
def test_euler_and_quaternion_conversions_agree_with_the_matrices(k):
    roll, pitch, yaw = rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
    r_ned = rotation_ned_frd(roll, pitch, yaw)
    np.testing.assert_allclose(rot_body_to_world(*euler_enu_to_ned(roll, pitch, yaw)), r_ned, atol=1e-12)
    q = quat_enu_to_ned(quat_from_euler(roll, pitch, yaw))
    np.testing.assert_allclose(rot_from_quat(q), r_ned, atol=1e-12)
    back = euler_from_quat(quat_ned_to_enu(q))
    np.testing.assert_allclose(rot_body_to_world(*back), rot_body_to_world(roll, pitch, yaw), atol=1e-12)
    np.testing.assert_allclose(euler_ned_to_enu(*euler_enu_to_ned(roll, pitch, yaw))[:2], (roll, pitch), atol=1e-12)
    # body rates: omega_frd = FLU_TO_FRD omega_flu, consistent with the rotation
    w = rng.normal(size=3)
    np.testing.assert_allclose(r_ned @ flu_to_frd(w), ENU_TO_NED @ rot_body_to_world(roll, pitch, yaw) @ w,
                               atol=1e-12)


def test_geo_origin_round_trip_and_scale():
    """1 m north is 1 / 111.2 km of latitude at 47.5 deg; the round trip is exact to 1e-9 m."""
    o = GeoOrigin()
    lat, lon, alt = o.to_global([0.0, 1.0, 0.0])
    assert (lat - o.lat_deg) * 111_200 == pytest.approx(1.0, rel=2e-3) and lon == o.lon_deg and alt == o.alt_m
    for _ in range(20):
        p = rng.uniform(-3, 3, size=3)
        np.testing.assert_allclose(o.to_local(*o.to_global(p)), p, atol=1e-9)


def test_pose_covariance_follows_the_samples():
    """Poses drawn around an ENU pose with a known covariance, each converted by enu_to_ned and
    euler_enu_to_ned, scatter with the covariance pose_covariance_enu_to_ned gives (and it is its own
    inverse)."""
    a = rng.normal(size=(6, 6)) * [0.01, 0.01, 0.01, 0.02, 0.02, 0.02]
    cov = a @ a.T
    mean = np.array([1.0, -2.0, 1.5, 0.1, -0.2, 2.0])
    samples = rng.multivariate_normal(mean, cov, size=20000)
    converted = np.array([np.concatenate([enu_to_ned(s[:3]), euler_enu_to_ned(*s[3:])]) for s in samples])
    np.testing.assert_allclose(np.cov(converted.T), pose_covariance_enu_to_ned(cov), atol=0.03 * np.abs(cov).max())
    np.testing.assert_allclose(pose_covariance_enu_to_ned(pose_covariance_enu_to_ned(cov)), cov, atol=1e-15)
