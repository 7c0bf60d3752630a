"""The whole on-board stack, closed around the simulated vehicle: hover and the position loop's response."""

import numpy as np
import pytest
from scipy import signal

from flight_helpers import fly_to_hover, ideal_world
from flightstack.params import ParamRegistry
from quadstack.lockstep import LockstepVehicle


def test_noise_free_hover_holds_position_within_1_cm_for_30_s():
    """Ideal sensors: after take-off to 1.5 m and 15 s to settle, 30 s of hover stay within 1 cm of the
    take-off waypoint and the attitude within 0.1 deg of level; and, the run being deterministic, within 10 %
    of today's figures: 0.30 mm and 6.7e-6 deg."""
    v = LockstepVehicle(world=ideal_world())
    fly_to_hover(v, height=1.42, settle_s=15.0)
    target = v.stack.navigator.target.copy()
    worst, worst_tilt = 0.0, 0.0
    for _ in range(3000):
        v.step()
        worst = max(worst, float(np.linalg.norm(v.world.state[0:3] - target)))
        q = v.world.state[6:10]
        worst_tilt = max(worst_tilt, float(np.degrees(np.arccos(min(1.0, 1 - 2 * (q[1] ** 2 + q[2] ** 2))))))
    assert target[2] == np.float64(1.5)
    assert worst < 0.01
    assert worst_tilt < 0.1
    assert worst == pytest.approx(3.014e-4, rel=0.1) and worst_tilt == pytest.approx(6.72e-6, rel=0.1)


def _step_response(registry: ParamRegistry, step: float = 0.2):
    v = LockstepVehicle(world=ideal_world(), registry=registry)
    fly_to_hover(v, height=1.42, settle_s=20.0)
    x0 = v.world.state[0]
    v.stack.navigator.target = np.array([step, 0.0, 1.5])
    ref, x = [], []
    for _ in range(1500):
        v.step()
        ref.append(v.stack.prefilter.state[0, 0])
        x.append(v.world.state[0])
    return x0, np.array(ref), np.array(x), np.arange(1500) * 0.01


def _closed_loop_2_36(a1: float, a2: float, ref: np.ndarray, t: np.ndarray, x0: float) -> np.ndarray:
    """(2.36): X / X_d = ((a2 + a1) s + 1 + a2 a1) / (s^2 + (a2 + a1) s + 1 + a2 a1)."""
    k1, k2 = 1 + a1 * a2, a1 + a2
    _, y, _ = signal.lsim(signal.lti([k2, k1], [1, k2, k1]), ref - x0, t)
    return y + x0


def test_small_position_step_matches_the_closed_loop_2_36():
    """A 0.2 m step in x through the prefilter, without the reference's acceleration fed forward (the
    assumption of (2.36)), with Table 2.8's position gains: the true x follows (2.36) driven by the same
    filtered reference within 12 % of the step. Measured: 9.1 % (kept within 10 % of that), from the attitude
    loop's lag under the 1.17 rad/s position loop (overshoot 4.4 cm against (2.36)'s 3.0 cm). Gains 50 % off
    would not match."""
    r = ParamRegistry()
    r.set("BS_REF_ACC_FF", 0)
    x0, ref, x, t = _step_response(r)
    a1, a2 = r["BS_POS_A1"], r["BS_POS_A2"]
    error = np.abs(x - _closed_loop_2_36(a1, a2, ref, t, x0)).max()
    assert error < 0.12 * 0.2
    assert error / 0.2 == pytest.approx(0.0915, rel=0.1)
    assert abs(x[-1] - 0.2) < 0.002  # and it settles on the new position
    wrong = np.abs(x - _closed_loop_2_36(1.5 * a1, 1.5 * a2, ref, t, x0)).max()
    assert wrong > 0.12 * 0.2
