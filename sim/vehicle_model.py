"""Physical constants of the simulated quadrotor: Table 2.6 of the thesis, with the b/d correction.

The b and d of Table 2.6 read 3.05e-1 and 3.05e-2 as extracted. With m = 1.4 kg that hovers at
3.4 rad/s, which contradicts the motor model: with k_Omega,0 = 94.37, k_Omega,1 = 3.02, k_Omega,2 = 0.005
and k_u = 139.44, 3.4 rad/s needs 0.75 V. b = 3.05e-5 N s^2 hovers at 335 rad/s, which takes 11.98 V:
a 3S-4S battery quadrotor, as built. d = 3.05e-7 N m s^2 agrees with the rotor drag torque of (2.16),
k_Omega,2 * I_r = 2.8e-7. We therefore use b = 3.05e-5 and d = 3.05e-7 (tests/sim/test_hover.py checks
the hover point).
"""

from typing import NamedTuple

from frames.constants import GRAVITY

#: Spin direction of each rotor about body +z: motors 1 and 3 turn counter-clockwise seen from above,
#: 2 and 4 clockwise. This is the direction for which tau_z of (2.8) is the rotors' drag reaction.
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)


class QuadrotorParams(NamedTuple):
    """Rigid body, aerodynamic and BLDC rotor constants (SI). Fields are plain floats so numba takes them."""

    mass: float = 1.4  # m, kg
    arm: float = 0.23  # l, m
    lift: float = 3.05e-5  # b, N s^2 (corrected, see module docstring)
    drag_torque: float = 3.05e-7  # d, N m s^2 (corrected)
    ixx: float = 1.32e-2  # kg m^2
    iyy: float = 1.32e-2
    izz: float = 2.33e-2
    rotor_inertia: float = 5.63e-5  # I_r, kg m^2
    kt_x: float = 0.1  # K_t, N s/m
    kt_y: float = 0.1
    kt_z: float = 0.15
    kr_x: float = 0.1  # K_r, N m s
    kr_y: float = 0.1
    kr_z: float = 0.15
    k_omega0: float = 94.37  # rad/s^2, friction
    k_omega1: float = 3.02  # 1/s, back EMF
    k_omega2: float = 0.005  # 1/rad, rotor drag
    k_u: float = 139.44  # rad/(V s^2)
    battery_volts: float = 16.8  # motor voltage saturation: a fully charged 4S LiPo
    rest_height: float = 0.08  # m, height of the CoG above the floor when standing on the landing gear
    rotor_reaction: float = 1.0  # 1: include the yaw reaction -I_r * dOmega/dt of accelerating rotors
    # External disturbance (indoor airflow), held by the world over each advance (sim/gusts.py); zero: none.
    gust_force_x: float = 0.0  # N, in K_E
    gust_force_y: float = 0.0
    gust_force_z: float = 0.0
    gust_torque_x: float = 0.0  # N m, in K_h
    gust_torque_y: float = 0.0
    gust_torque_z: float = 0.0


def hover_rotor_speed(p: QuadrotorParams) -> float:
    """Rotor speed (rad/s) at which the four rotors carry the weight."""
    return (p.mass * GRAVITY / (4.0 * p.lift)) ** 0.5


def steady_rotor_voltage(p: QuadrotorParams, omega: float) -> float:
    """Motor voltage (V) that holds a rotor at omega (rad/s) by (2.15) with dOmega/dt = 0."""
    return (p.k_omega0 + p.k_omega1 * omega + p.k_omega2 * omega * omega) / p.k_u
