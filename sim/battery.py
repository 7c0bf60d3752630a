"""A LiPo battery fed by the motors' electrical power.

The motor current follows from (2.14)-(2.16) with k_m = k_e (SI units, an ideal DC motor):
k_e = k_Omega,1 / k_u = 0.0217 V s/rad and the winding resistance R = k_e / (k_u I_r) = 2.76 Ohm, so
i_k = (u_k - k_e Omega_k) / R (no regeneration: i_k >= 0). The ESCs are ideal step-down converters: the
battery delivers sum(u_k i_k) / V_terminal. The terminal voltage is the open-circuit voltage of the state of
charge minus the internal resistance's drop; it is also the motors' voltage limit. At hover (11.98 V,
335 rad/s) the motors draw 82 W, so the default 3 Ah 4S pack lasts about 30 minutes.

The discharge is compiled (the fleet's world kernel runs it per row, sim/fleet.py); the functions on
BatterySpec and BatteryState below call the same compiled code.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from packing.layout import Layout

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


#: BatterySpec as the compiled discharge takes it. root_exponent is 0.5, passed at run time: LLVM folds a
#: constant pow(x, 0.5) into sqrt(x), which differs from the C library's pow (what Python's ** calls, and the
#: discharge was first written with) in the last bit about once in a thousand.
PACKED_SPEC = Layout([("cells", 1), ("capacity_ah", 1), ("internal_resistance", 1), ("root_exponent", 1)], size=4)
#: BatteryState as the compiled discharge updates it in place.
PACKED_STATE = Layout([("charge", 1), ("current", 1), ("voltage", 1)], size=3)
_CELLS, _CAPACITY, _RESISTANCE, _ROOT = (PACKED_SPEC.start(name) for name in PACKED_SPEC)
_CHARGE, _CURRENT, _VOLTAGE = (PACKED_STATE.start(name) for name in PACKED_STATE)


@njit(cache=True)
def pack_ocv(cells, charge):
    """Pack voltage (V) at rest at a state of charge, `cells` LiPo cells in series (piecewise linear per cell)."""
    k = -1  # bisect_right(_SOC, charge) - 1
    for soc in _SOC:
        if soc <= charge:
            k += 1
    k = min(max(k, 0), len(_SOC) - 2)
    t = min(max((charge - _SOC[k]) / (_SOC[k + 1] - _SOC[k]), 0.0), 1.0)
    return cells * (_CELL_OCV[k] + t * (_CELL_OCV[k + 1] - _CELL_OCV[k]))


def open_circuit_voltage(spec: BatterySpec, charge: float) -> float:
    """Pack voltage (V) at rest at a state of charge (piecewise linear per cell)."""
    return pack_ocv(float(spec.cells), float(charge))


@njit(cache=True)
def motor_currents(volts, rotor_speeds, k_omega1, k_u, rotor_inertia):
    """Winding currents (A) of the motors at applied voltages volts (V) and speeds (rad/s), as an array."""
    k_e = k_omega1 / k_u
    resistance = k_e / (k_u * rotor_inertia)
    return np.maximum((volts - k_e * rotor_speeds) / resistance, 0.0)


@njit(cache=True)
def motor_power(volts, rotor_speeds, k_omega1, k_u, rotor_inertia):
    """Electrical power (W) the four motors take: sum of u_k i_k, with motor_currents' currents (no temporaries)."""
    k_e = k_omega1 / k_u
    resistance = k_e / (k_u * rotor_inertia)
    power = 0.0
    for k in range(4):
        power += volts[k] * max((volts[k] - k_e * rotor_speeds[k]) / resistance, 0.0)
    return power


@njit(cache=True)
def discharge_packed(spec, state, power_w, dt):
    """state (PACKED_STATE) <- the state after drawing power_w (W) for dt (s); spec: PACKED_SPEC."""
    ocv = pack_ocv(spec[_CELLS], state[_CHARGE])
    # solve V = ocv - I R, I = P / V for the terminal current (the larger root of R I^2 - ocv I + P = 0's V)
    disc = max(ocv * ocv - 4.0 * spec[_RESISTANCE] * power_w, 0.0)
    voltage = 0.5 * (ocv + disc ** spec[_ROOT])
    current = power_w / voltage if voltage > 0.0 else 0.0
    state[_CHARGE] = max(state[_CHARGE] - current * dt / (3600.0 * spec[_CAPACITY]), 0.0)
    state[_CURRENT] = current
    state[_VOLTAGE] = voltage


def pack_spec(spec: BatterySpec) -> np.ndarray:
    """The spec as discharge_packed takes it."""
    return PACKED_SPEC.pack(cells=spec.cells, capacity_ah=spec.capacity_ah,
                            internal_resistance=spec.internal_resistance, root_exponent=0.5)


def discharge(spec: BatterySpec, state: BatteryState, power_w: float, dt: float) -> BatteryState:
    """New state after drawing power_w (W) for dt (s)."""
    packed = np.array(state, dtype=float)
    discharge_packed(pack_spec(spec), packed, float(power_w), float(dt))
    return BatteryState(*map(float, packed))


def full(spec: BatterySpec) -> BatteryState:
    v = open_circuit_voltage(spec, spec.initial_charge)
    return BatteryState(spec.initial_charge, 0.0, v)
