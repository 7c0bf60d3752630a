"""A LiPo battery fed by the motors' electrical power.

The motor current follows from (2.14)-(2.16) with k_m = k_e (SI units, an ideal DC motor):
k_e = k_Omega,1 / k_u = 0.0217 V s/rad and the winding resistance R = k_e / (k_u I_r) = 2.76 Ohm, so
i_k = (u_k - k_e Omega_k) / R (no regeneration: i_k >= 0). The ESCs are ideal step-down converters: the
battery delivers sum(u_k i_k) / V_terminal. The terminal voltage is the open-circuit voltage of the state of
charge minus the internal resistance's drop; it is also the motors' voltage limit. At hover (11.98 V,
335 rad/s) the motors draw 82 W, so the default 3 Ah 4S pack lasts about 30 minutes.
"""

import bisect
from typing import NamedTuple

import numpy as np
from numba import njit

# Open-circuit voltage of one LiPo cell against state of charge (typical discharge curve).
_SOC = (0.0, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 1.00)
_CELL_OCV = (3.00, 3.30, 3.50, 3.65, 3.75, 3.85, 4.00, 4.20)


class BatterySpec(NamedTuple):
    cells: int = 4  # in series
    capacity_ah: float = 3.0
    internal_resistance: float = 0.06  # Ohm, whole pack
    initial_charge: float = 1.0  # state of charge at start, 0..1


class BatteryState(NamedTuple):
    charge: float  # state of charge, 0..1
    current: float  # A drawn from the pack
    voltage: float  # V at the terminals


def open_circuit_voltage(spec: BatterySpec, charge: float) -> float:
    """Pack voltage (V) at rest at a state of charge (piecewise linear per cell)."""
    k = min(max(bisect.bisect_right(_SOC, charge) - 1, 0), len(_SOC) - 2)
    t = min(max((charge - _SOC[k]) / (_SOC[k + 1] - _SOC[k]), 0.0), 1.0)
    return spec.cells * (_CELL_OCV[k] + t * (_CELL_OCV[k + 1] - _CELL_OCV[k]))


@njit(cache=True)
def motor_currents(volts, rotor_speeds, k_omega1, k_u, rotor_inertia):
    """Winding currents (A) of the motors at applied voltages volts (V) and speeds (rad/s), as an array."""
    k_e = k_omega1 / k_u
    resistance = k_e / (k_u * rotor_inertia)
    return np.maximum((volts - k_e * rotor_speeds) / resistance, 0.0)


@njit(cache=True)
def motor_power(volts, rotor_speeds, k_omega1, k_u, rotor_inertia):
    """Electrical power (W) the four motors take: sum of u_k i_k."""
    return float(np.sum(volts * motor_currents(volts, rotor_speeds, k_omega1, k_u, rotor_inertia)))


def discharge(spec: BatterySpec, state: BatteryState, power_w: float, dt: float) -> BatteryState:
    """New state after drawing power_w (W) for dt (s)."""
    ocv = open_circuit_voltage(spec, state.charge)
    # solve V = ocv - I R, I = P / V for the terminal current (the larger root of R I^2 - ocv I + P = 0's V)
    disc = max(ocv * ocv - 4.0 * spec.internal_resistance * power_w, 0.0)
    voltage = 0.5 * (ocv + disc**0.5)
    current = power_w / voltage if voltage > 0.0 else 0.0
    charge = max(state.charge - current * dt / (3600.0 * spec.capacity_ah), 0.0)
    return BatteryState(charge, current, voltage)


def full(spec: BatterySpec) -> BatteryState:
    v = open_circuit_voltage(spec, spec.initial_charge)
    return BatteryState(spec.initial_charge, 0.0, v)
