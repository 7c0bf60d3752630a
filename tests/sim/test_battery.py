"""The battery drains by the motors' electrical power and sags under load."""

import numpy as np
import pytest

from sim.battery import BatterySpec, discharge, full, motor_currents, motor_power, open_circuit_voltage
from sim.vehicle_model import QuadrotorParams, hover_rotor_speed, steady_rotor_voltage


def test_hover_power_from_the_motor_constants():
    """At hover each motor draws (11.98 V - k_e 335.5 rad/s) / 2.76 Ohm = 1.71 A: 82 W for four."""
    p = QuadrotorParams()
    w = hover_rotor_speed(p)
    u = steady_rotor_voltage(p, w)
    i = motor_currents(np.full(4, u), np.full(4, w), p.k_omega1, p.k_u, p.rotor_inertia)
    assert i[0] == pytest.approx(1.709, abs=0.002)
    assert motor_power(np.full(4, u), np.full(4, w), p.k_omega1, p.k_u, p.rotor_inertia) == pytest.approx(81.9, abs=0.2)
    assert open_circuit_voltage(BatterySpec(), 0.5) == pytest.approx(4 * 3.80)


def test_energy_balance_and_sag():
    """Drawing 82 W for 60 s from a full 3 Ah 4S pack removes 60 s x I of charge; the terminal voltage
    sits I R below the open-circuit voltage; a pack that is never loaded keeps its charge."""
    spec = BatterySpec()
    s = full(spec)
    assert s.voltage == pytest.approx(16.8)
    for _ in range(6000):
        s = discharge(spec, s, 81.9, 0.01)
    assert s.current == pytest.approx(81.9 / s.voltage)
    used_ah = (1.0 - s.charge) * spec.capacity_ah
    assert used_ah == pytest.approx(60 * 81.9 / 16.5 / 3600, rel=0.02)
    # (the state's voltage belongs to the charge at the start of its 10 ms interval, hence 1e-3)
    assert open_circuit_voltage(spec, s.charge) - s.voltage == pytest.approx(s.current * 0.06, rel=1e-3)
    idle = discharge(spec, full(spec), 0.0, 100.0)
    assert idle.charge == 1.0 and idle.voltage == pytest.approx(16.8)
