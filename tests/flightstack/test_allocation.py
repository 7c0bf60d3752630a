"""Allocation (2.48) inverts (2.8), and each torque sign matches the motor layout."""

import numpy as np

from flightstack.config import control_config
from flightstack.control.backstepping import allocate, allocation_matrix, rotor_speed_reference
from flightstack.params import ParamRegistry

C = control_config(ParamRegistry())


def test_allocation_then_inverse_is_identity():
    """M^-1 of (2.48) with the (4b)^-1 column, times M of (2.8), is I_4 (to 1e-12)."""
    m = allocation_matrix(C)
    inv = np.column_stack([allocate(e[:3], e[3], C) for e in np.eye(4)])
    np.testing.assert_allclose(inv @ m, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(m @ inv, np.eye(4), atol=1e-9 * np.abs(m).max() * np.abs(inv).max())


def test_last_column_is_one_over_4b():
    """A pure lift f gives each rotor Omega^2 = f / (4 b): the printed (4d)^-1 would be 100x off."""
    sq = allocate(np.zeros(3), 13.734, C)
    np.testing.assert_allclose(sq, 13.734 / (4 * C.lift_b))


def test_torque_signs_match_the_motor_layout():
    """Motor 1 at +x, 2 at -y, 3 at -x, 4 at +y; 1 and 3 counter-clockwise, 2 and 4 clockwise.
    +tau_x (roll right) speeds up motor 4 (+y) over 2; +tau_y speeds up 3 (-x) over 1, since a lift at
    -x gives r x F = (-l, 0, 0) x (0, 0, F) = (0, +lF, 0); +tau_z speeds up the clockwise pair 2, 4."""
    hover = allocate(np.zeros(3), 13.734, C)
    d = allocate(np.array([0.01, 0.0, 0.0]), 13.734, C) - hover
    assert d[3] > 0 > d[1] and d[0] == d[2] == 0
    d = allocate(np.array([0.0, 0.01, 0.0]), 13.734, C) - hover
    assert d[2] > 0 > d[0] and d[1] == d[3] == 0
    d = allocate(np.array([0.0, 0.0, 0.01]), 13.734, C) - hover
    assert d[1] > 0 and d[3] > 0 and d[0] < 0 and d[2] < 0
    # cross-check the lever arms directly: motor positions x lift
    arms = C.arm * np.array([[1, 0, 0], [0, -1, 0], [-1, 0, 0], [0, 1, 0]])
    m = allocation_matrix(C)
    for k in range(4):
        torque = np.cross(arms[k], [0.0, 0.0, C.lift_b])
        np.testing.assert_allclose(m[0:2, k], torque[0:2], atol=1e-15)


def test_rotor_speed_reference_is_clipped_to_what_the_motors_can_do():
    """Negative Omega^2 demands become 0 and speeds stop at the battery-limited maximum."""
    speeds = rotor_speed_reference(np.array([0.0, 0.0, 5.0]), 1.0, C)
    assert speeds.min() == 0.0
    speeds = rotor_speed_reference(np.zeros(3), 1e4, C)
    steady = C.k_omega0 + C.k_omega1 * speeds + C.k_omega2 * speeds**2
    np.testing.assert_allclose(steady / C.k_u, C.volts_max)
