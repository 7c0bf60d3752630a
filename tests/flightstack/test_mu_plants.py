"""The mu design's linear plants and weights (robust-control acceptance tests E1, E2)."""

import math

import numpy as np
import pytest

ct = pytest.importorskip("control")
pytest.importorskip("slycot")

from flightstack.control.mu_design import weights as w  # noqa: E402
from flightstack.control.mu_design.lti import frequency_response  # noqa: E402
from flightstack.control.mu_design.plants import (  # noqa: E402
    CHANNELS,
    channel_plant,
    model_constants,
    nominal_model,
    state_count,
)
from frames.rotations import euler_from_quat, quat_from_euler  # noqa: E402
from sim import dynamics  # noqa: E402
from sim.vehicle_model import GRAVITY, QuadrotorParams  # noqa: E402


def _sim_params() -> QuadrotorParams:
    """The simulated vehicle with the registry's model, rotors' inertia removed (inputs are lift and torques)."""
    k = model_constants()
    return dynamics.as_params(QuadrotorParams(
        mass=k["MDL_MASS"], arm=k["MDL_ARM"], lift=k["MDL_LIFT_B"], drag_torque=k["MDL_DRAG_D"], ixx=k["MDL_IXX"],
        iyy=k["MDL_IYY"], izz=k["MDL_IZZ"], rotor_inertia=0.0, kt_x=k["MDL_KT_XY"], kt_y=k["MDL_KT_XY"],
        kt_z=k["MDL_KT_Z"], kr_x=k["MDL_KR_XY"], kr_y=k["MDL_KR_XY"], kr_z=k["MDL_KR_Z"], rotor_reaction=0.0))


def _rigid_body_rates(state12: np.ndarray, inputs: np.ndarray, p: QuadrotorParams) -> np.ndarray:
    """d/dt of (xi, xi', eta, omega) from sim/dynamics for lift and torques (f, tau_x, tau_y, tau_z)."""
    # allocation from (2.8): rotor speeds squared that give (f, tau)
    b, l, d = p.lift, p.arm, p.drag_torque
    alloc = np.array([[b, b, b, b], [0, -l * b, 0, l * b], [-l * b, 0, l * b, 0], [-d, d, -d, d]])
    speeds = np.sqrt(np.linalg.solve(alloc, inputs))
    x = np.zeros(dynamics.STATE_SIZE)
    x[0:6] = state12[0:6]
    x[dynamics.QUAT] = quat_from_euler(*state12[6:9])
    x[dynamics.OMEGA] = state12[9:12]
    x[dynamics.ROTORS] = speeds
    x[2] += 2.0  # in the air
    dx = dynamics.derivative(x, np.zeros(4), p, False)
    # Euler rates from the quaternion's derivative: finite step of the kinematics
    h = 1e-7
    q_ahead = x[dynamics.QUAT] + h * dx[dynamics.QUAT]
    q_back = x[dynamics.QUAT] - h * dx[dynamics.QUAT]
    eta_dot = (euler_from_quat(q_ahead / np.linalg.norm(q_ahead)) - euler_from_quat(q_back / np.linalg.norm(q_back)))
    return np.concatenate([dx[0:6], eta_dot / (2 * h), dx[dynamics.OMEGA]])


def test_linear_plants_equal_the_simulator_linearised_about_hover():
    """E1: (2.73)-(2.76) from the registry = sim/dynamics linearised about hover (Psi = 0), to 1e-6 relative."""
    p = _sim_params()
    hover = np.array([p.mass * GRAVITY, 0.0, 0.0, 0.0])
    x0 = np.zeros(12)
    a, b = np.zeros((12, 12)), np.zeros((12, 4))
    for i in range(12):
        step = np.zeros(12)
        step[i] = 1e-5
        a[:, i] = (_rigid_body_rates(x0 + step, hover, p) - _rigid_body_rates(x0 - step, hover, p)) / 2e-5
    for j in range(4):
        step = np.zeros(4)
        step[j] = 1e-5 * max(1.0, hover[j])
        b[:, j] = (_rigid_body_rates(x0, hover + step, p) - _rigid_body_rates(x0, hover - step, p)) / (2 * step[j])
    linear = ct.ss(a, b, np.eye(12), np.zeros((12, 4)))
    omega = np.array([0.03, 0.3, 3.0, 30.0])
    response = frequency_response(linear, omega)
    # (output index: x 0, y 1, z 2, Psi 8; input index: f 0, tau_x 1, tau_y 2, tau_z 3)
    for channel, out, inp in (("x", 0, 2), ("y", 1, 1), ("z", 2, 0), ("psi", 8, 3)):
        model = np.array([complex(nominal_model(channel)(1j * om)) for om in omega])
        np.testing.assert_allclose(response[:, out, inp], model, rtol=1e-6, err_msg=channel)
    assert nominal_model("y")(1j).real * nominal_model("x")(1j).real < 0  # the y channel has the minus sign


def _gains(tf) -> tuple[float, float]:
    return abs(complex(tf(0.0))), abs(complex(tf(1e7j)))


@pytest.mark.parametrize("weight, dc, hf", [
    (w.planar_weights().reference_error, 50.0, 0.5),  # (2.91)
    (w.planar_weights().control, 4.0, 0.04),  # (2.90)
    (w.planar_weights().disturbance[0], w.PLANAR_TORQUE_DISTURBANCE, 0.1 * w.PLANAR_TORQUE_DISTURBANCE),
    (w.planar_weights().disturbance[1], 0.4, 0.04),  # (2.88)
    (w.planar_weights().force_neglected, 0.01, 0.1),  # (2.83) W_{x,n}
    (w.planar_weights().torque_neglected, 0.01, 0.1),  # (2.83) W_{tau,n}
    (w.planar_weights().reference_model, 1.0, 0.0),  # (2.86)
    (w.planar_weights().actuator, 1.0, 0.0),  # (2.85)
    (w.noise_shape(), 0.1, 1.0),  # (2.87)
    (w.vertical_weights().reference_error, 50.0, 5.0),  # Table 2.5
    (w.vertical_weights().control, 0.4, 0.04),
    (w.vertical_weights().disturbance[0], 0.25, 0.025),
    (w.yaw_weights().reference_error, 1.0 / (5.0 * w.DEG), 0.1 / (5.0 * w.DEG)),
    (w.yaw_weights().control, 10.0, 1.0),
    (w.yaw_weights().disturbance[0], 0.01, 0.001),
])
def test_weights_have_their_stated_dc_and_high_frequency_gains(weight, dc, hf):
    """E2: each weight's |W(0)| and |W(j inf)|."""
    got_dc, got_hf = _gains(weight)
    assert got_dc == pytest.approx(dc, rel=1e-9)
    assert got_hf == pytest.approx(hf, rel=1e-5, abs=1e-6)


def test_noise_levels_and_reference_model_poles():
    """(2.87) and Table 2.5's noise levels; M_ref's repeated pole at -1/T_m."""
    assert w.planar_weights().noise_levels == (0.02, 1.0, 2.0 * math.pi / 180.0, 0.1)
    assert w.vertical_weights().noise_levels == (0.02, 0.2)
    assert w.yaw_weights().noise_levels == (2.0 * math.pi / 180.0, 0.1)
    np.testing.assert_allclose(np.sort(w.planar_weights().reference_model.poles().real), [-2.5] * 5, rtol=1e-3)
    np.testing.assert_allclose(np.sort(w.yaw_weights().reference_model.poles().real), [-1.25] * 3, rtol=1e-3)


@pytest.mark.parametrize("channel, states, blocks", [("x", 20, 5), ("y", 20, 5), ("z", 12, 2), ("psi", 12, 3)])
def test_generalised_plants_have_the_state_counts_and_partitions(channel, states, blocks):
    """E2: the state counts of the design note's A.5 and the partition (w_Delta, w, u_c; z_Delta, e, y_K)."""
    plant = channel_plant(channel)
    assert state_count(plant) == states
    assert plant.n_delta == blocks
    assert plant.system.ninputs == blocks + plant.n_w + plant.n_u
    assert plant.system.noutputs == blocks + plant.n_e + plant.n_y
    assert (plant.n_w, plant.n_e, plant.n_y) == ((7, 3, 5) if channel in ("x", "y") else (4, 2, 3))


@pytest.mark.parametrize("channel", CHANNELS)
def test_plant_with_uncertainty_at_a_corner_is_the_perturbed_physical_plant(channel):
    """With the real blocks at delta = +1 (and the neglected dynamics at 0), u_c -> position is W_a times the
    nominal model of the perturbed parameters: the LFTs (2.78)-(2.80) are wired the right way round."""
    from flightstack.control.mu_design.lti import upper_lft_static
    from flightstack.control.mu_design.weights import P_DRAG, P_INERTIA
    plant = channel_plant(channel)
    delta = np.diag([1.0 if real else 0.0 for real in plant.real_blocks])
    perturbed = upper_lft_static(plant.system, delta)
    k = model_constants()
    scaled = {"x": {"MDL_IYY": k["MDL_IYY"] * (1 + P_INERTIA), "MDL_KR_XY": k["MDL_KR_XY"] * (1 + P_DRAG),
                    "MDL_KT_XY": k["MDL_KT_XY"] * (1 + P_DRAG)},
              "y": {"MDL_IXX": k["MDL_IXX"] * (1 + P_INERTIA), "MDL_KR_XY": k["MDL_KR_XY"] * (1 + P_DRAG),
                    "MDL_KT_XY": k["MDL_KT_XY"] * (1 + P_DRAG)},
              "z": {"MDL_KT_Z": k["MDL_KT_Z"] * (1 + P_DRAG)},
              "psi": {"MDL_IZZ": k["MDL_IZZ"] * (1 + P_INERTIA), "MDL_KR_Z": k["MDL_KR_Z"] * (1 + P_DRAG)}}[channel]
    expected = plant.weights.actuator * nominal_model(channel, scaled)
    omega = np.array([0.1, 1.0, 10.0])
    # position measurement is y_K's second row; u_c the last input
    got = frequency_response(perturbed, omega)[:, plant.n_e + 1, -1]
    want = np.array([complex(expected(1j * om)) for om in omega])
    np.testing.assert_allclose(got, want, rtol=1e-9)
