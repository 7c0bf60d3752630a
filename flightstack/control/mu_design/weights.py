"""The design's weights and uncertainty levels: (2.83)-(2.91) for x and y, Table 2.5 for z and Psi, Table 2.4.

Every weight is a SISO `control.TransferFunction` in s (rad/s). Inputs and outputs are SI: N, N m, m, rad.
"""

import math
from dataclasses import dataclass

import control as ct

DEG = math.pi / 180.0

#: Table 2.4 (seed lines 2462-2505): relative uncertainty p of the inertias and the drag coefficients.
P_INERTIA = 0.10
P_DRAG = 0.25
#: (2.88) reads diag(0.25 N m, 0.4 N). With W_u(0) = 4 (2.90) a constant 0.25 N m torque, which any stabilising
#: controller must cancel exactly, puts |e_u| = 4 x 0.25 = 1 at DC: mu >= 1 for every controller, against the
#: thesis's 0.768. Table 2.5 sets W_d to 10 % of the control limit (z 0.25 of 2.5 N, Psi 0.01 of 0.1 N m), and
#: (2.88)'s text says "attenuate 10 % of disturbance": the torque level here is 10 % of 0.25 N m.
PLANAR_TORQUE_DISTURBANCE = 0.025
#: (2.85), seed lines 2778-2791: the actuator (allocation, motor loop and rotors) time constant, s.
ACTUATOR_TAU_S = 0.2


def lead_lag(dc_gain: float, zero_tau: float, pole_tau: float) -> ct.TransferFunction:
    """dc_gain (zero_tau s + 1) / (pole_tau s + 1)."""
    return ct.tf([dc_gain * zero_tau, dc_gain], [pole_tau, 1.0])


def lag_chain(tau: float, order: int) -> ct.TransferFunction:
    """1 / (tau s + 1)^order: a reference model without overshoot."""
    den = ct.tf([1.0], [1.0])
    for _ in range(order):
        den = den * ct.tf([1.0], [tau, 1.0])
    return den


def neglected_dynamics(corner_rad_s: float) -> ct.TransferFunction:
    """(2.83), read as a high-pass: 1 % of the force or torque at DC, 10 % above corner_rad_s."""
    return lead_lag(1e-2, 1.0 / corner_rad_s, 0.1 / corner_rad_s)


def noise_shape() -> ct.TransferFunction:
    """(2.87) and Table 2.5: (s + 1) / (s + 10), 0.1 at DC and 1 at high frequency (w_n = 1 rad/s)."""
    return ct.tf([1.0, 1.0], [1.0, 10.0])


@dataclass(frozen=True)
class ChannelWeights:
    """The weights of one channel; noise_levels are on the measurements after r, in their order."""

    reference_model: ct.TransferFunction  # M_ref(s)
    reference_error: ct.TransferFunction  # W_ref(s), on (position - M_ref r)
    control: ct.TransferFunction  # W_u(s), on the controller output u_c
    disturbance: tuple[ct.TransferFunction, ...]  # W_d(s) per disturbance input, N m or N
    noise_levels: tuple[float, ...]  # W_n high-frequency levels, times noise_shape()
    angle: float | None  # W_Theta (2.89), 1/rad; None: no angle row (z, Psi)
    force_neglected: ct.TransferFunction | None  # W_{x,n} of (2.83) on the translational force
    torque_neglected: ct.TransferFunction | None  # W_{tau,n} of (2.83) on the torque
    actuator: ct.TransferFunction = ct.tf([1.0], [ACTUATOR_TAU_S, 1.0])  # W_a (2.85)


def planar_weights() -> ChannelWeights:
    """x and y, (2.85)-(2.91); measurements (x, a_x, Theta, Theta'), disturbances (d_tau [N m], d_F [N])."""
    return ChannelWeights(
        reference_model=lag_chain(0.4, 5),  # (2.86): actuator + plant order
        reference_error=lead_lag(50.0, 0.01, 1.0),  # (2.91): 1 m step -> 2 cm error
        control=lead_lag(4.0, 0.005, 0.5),  # (2.90): |tau_y| < 0.25 N m at low frequency
        disturbance=(lead_lag(PLANAR_TORQUE_DISTURBANCE, 0.05, 0.5), lead_lag(0.4, 0.05, 0.5)),  # (2.88), 2 rad/s
        noise_levels=(0.02, 1.0, 2.0 * DEG, 0.1),  # (2.87)
        angle=1.0 / (10.0 * DEG),  # (2.89)
        force_neglected=neglected_dynamics(1.0),
        torque_neglected=neglected_dynamics(10.0),
    )


def vertical_weights() -> ChannelWeights:
    """z, Table 2.5 (seed lines 3044-3117); measurements (z, a_z), disturbance d_F [N]."""
    return ChannelWeights(
        reference_model=lag_chain(0.4, 3),
        reference_error=lead_lag(50.0, 0.1, 1.0),
        control=lead_lag(0.4, 0.05, 0.5),  # u'_max = 2.5 N
        disturbance=(lead_lag(0.25, 0.05, 0.5),),
        noise_levels=(0.02, 0.2),
        angle=None,
        force_neglected=neglected_dynamics(1.0),  # "similar model uncertainties", line 3030: W_{x,n}
        torque_neglected=None,
    )


def yaw_weights() -> ChannelWeights:
    """Psi, Table 2.5; measurements (Psi, Psi'), disturbance d_tau [N m]."""
    return ChannelWeights(
        reference_model=lag_chain(0.8, 3),  # deliberately slow, line 3043
        reference_error=lead_lag(1.0 / (5.0 * DEG), 0.1, 1.0),
        control=lead_lag(10.0, 0.05, 0.5),  # tau_z,max = 0.1 N m
        disturbance=(lead_lag(0.01, 0.05, 0.5),),
        noise_levels=(2.0 * DEG, 0.1),
        angle=None,
        force_neglected=None,
        torque_neglected=neglected_dynamics(10.0),  # W_{tau,n}, line 3030
    )
