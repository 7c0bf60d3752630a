"""The offline mu design and the shipped controllers re-analysed (robust-control acceptance tests E3-E6)."""

import itertools
import json

import numpy as np
import pytest

ct = pytest.importorskip("control")
slycot = pytest.importorskip("slycot")

from flightstack.control.mu import SHIPPED  # noqa: E402
from flightstack.control.mu_design.design import (  # noqa: E402
    REDUCED_ORDER,
    REDUCTION_METHODS,
    SAMPLE_TIME_S,
    THESIS_ORDER,
    discrete_loop_radius,
)
from flightstack.control.mu_design.hinf import balanced, hinf_synthesis  # noqa: E402
from flightstack.control.mu_design.lti import (  # noqa: E402
    frequency_response,
    lower_lft,
    matrices,
    spectral_abscissa,
    spectral_radius,
    upper_lft_static,
)
from flightstack.control.mu_design.mu_analysis import OMEGA, analyse, reference_floor  # noqa: E402
from flightstack.control.mu_design.plants import CHANNELS, channel_plant, model_constants  # noqa: E402
from flightstack.control.mu_design.reduction import balanced_residualisation, left_coprime_factors, ncf_reduce  # noqa: E402
from flightstack.control.mu_design.scales import fit_scale  # noqa: E402
from flightstack.params import ParamRegistry  # noqa: E402

DATA = json.loads(SHIPPED.read_text())


def _shipped(channel: str, key: str):
    m = DATA["channels"][channel][key]
    dt = SAMPLE_TIME_S if key == "tustin" else 0
    return ct.ss(np.array(m["a"]), np.array(m["b"]), np.array(m["c"]), np.array(m["d"]), dt)


@pytest.mark.parametrize("channel", ["x", "z", "psi"])
def test_validated_k_step(channel):
    """E3: the K-step's gamma bounds the closed loop's norm, sampled here on a fine grid, and is near-optimal:
    sb10fd 1 % below it gives no controller that passes the same validation."""
    plant = channel_plant(channel)
    result = hinf_synthesis(plant.system, plant.n_y, plant.n_u)
    loop = lower_lft(plant.system, result.controller, plant.n_y, plant.n_u)
    assert spectral_abscissa(loop) < 0
    sampled = np.linalg.svd(frequency_response(loop, np.logspace(-4, 4, 2000)), compute_uv=False)[:, 0].max()
    assert sampled <= result.gamma * (1 + 1e-3)
    p = balanced(plant.system)
    a, b, c, d = matrices(p)
    below = 0.99 * result.gamma
    try:
        ak, bk, ck, dk, _ = slycot.sb10fd(a.shape[0], b.shape[1], c.shape[0], 1, plant.n_y, below, a, b, c, d)
    except ArithmeticError:
        return
    lower = lower_lft(p, ct.ss(ak, bk, ck, dk), plant.n_y, plant.n_u)
    assert spectral_abscissa(lower) >= 0 or ct.linfnorm(lower)[0] > below * (1 + 1e-3)


@pytest.mark.parametrize("channel", CHANNELS)
def test_shipped_controllers_robust_performance(channel):
    """E3, E4: full and reduced shipped controllers stable; the reduced one's mixed mu < 1 with the full P
    (161 frequencies over 1e-3..1e3 rad/s), as recorded."""
    plant = channel_plant(channel)
    record = DATA["channels"][channel]
    assert len(OMEGA) >= 160 and OMEGA[0] == pytest.approx(1e-3) and OMEGA[-1] == pytest.approx(1e3)
    assert spectral_abscissa(_shipped(channel, "continuous_full")) < 0
    assert record["mu"] < 1.0
    reduced = _shipped(channel, "continuous")
    assert spectral_abscissa(reduced) < 0
    analysis = analyse(plant, reduced)
    assert analysis.mu_mixed < 1.0
    assert analysis.mu_mixed == pytest.approx(record["mu_reduced"], abs=1e-3)
    assert analysis.mu_complex == pytest.approx(record["mu_reduced_complex"], abs=1e-3)
    assert _shipped(channel, "continuous").nstates == record["order_reduced"]


@pytest.mark.parametrize("channel", CHANNELS)
def test_reduced_order_is_the_thesis_order_or_the_least_that_keeps_mu_below_1(channel):
    """E4: orders 8, 8, 5 and Psi's runtime order 7 where they keep mu < 1 with the full P; above that only if one
    state less fails by both methods. The shipped controller is the first method's (truncation, then
    residualisation) that keeps mu < 1 at its order."""
    record = DATA["channels"][channel]
    full, plant = _shipped(channel, "continuous_full"), channel_plant(channel)
    assert record["order_reduced"] >= REDUCED_ORDER[channel]
    if record["order_reduced"] > REDUCED_ORDER[channel]:
        for method in REDUCTION_METHODS:
            smaller, _ = ncf_reduce(full, record["order_reduced"] - 1, method)
            assert analyse(plant, smaller, OMEGA, mixed_bound=False).mu_complex >= 1.0
    for method in REDUCTION_METHODS:
        reduced, _ = ncf_reduce(full, record["order_reduced"], method)
        if analyse(plant, reduced, OMEGA, mixed_bound=False).mu_complex < 1.0:
            break
    omega = np.logspace(-2, 2, 20)
    np.testing.assert_allclose(frequency_response(reduced, omega),
                               frequency_response(_shipped(channel, "continuous"), omega), rtol=1e-6, atol=1e-9)


def test_psi_at_the_thesis_order_5_keeps_robust_performance_by_residualisation():
    """Psi's order 5 (the thesis's): NCF truncation loses robust performance, residualisation of the same balanced
    factors keeps it (mixed mu < 1 with the full P) and robust stability at every corner, continuous and at 10 ms,
    with W_a and with the motor loop. Shipping it waits for the on-board runtime's state layout (order 7)."""
    full, plant = _shipped("psi", "continuous_full"), channel_plant("psi")
    truncated, _ = ncf_reduce(full, THESIS_ORDER["psi"], "truncate")
    assert analyse(plant, truncated, OMEGA, mixed_bound=False).mu_complex >= 1.0
    reduced, _ = ncf_reduce(full, THESIS_ORDER["psi"], "residualise")
    assert reduced.nstates == 5 and spectral_abscissa(reduced) < 0
    assert analyse(plant, reduced, OMEGA).mu_mixed < 0.9
    tustin = ct.c2d(reduced, SAMPLE_TIME_S, "tustin")
    for actuator in (None, motor_loop_actuator()):
        corner_plant = channel_plant("psi", actuator=actuator)
        for delta in _corners(corner_plant):
            perturbed = upper_lft_static(corner_plant.system, delta)
            assert spectral_abscissa(lower_lft(perturbed, reduced, plant.n_y, plant.n_u)) < 0
            discrete = ct.c2d(perturbed, SAMPLE_TIME_S, "zoh")
            assert spectral_radius(lower_lft(discrete, tustin, plant.n_y, plant.n_u)) < 1


#: Lowest frequency of E4's match, rad/s. The full z controller carries slow dynamics from its fitted D scales
#: (poles at 1.0e-3 and 1.02e-2 rad/s) that order 5 drops: 1.7 dB apart at 0.01 rad/s, 0.8 dB at 0.07; a decade
#: above the 1.02e-2 rad/s pole the match holds.
MATCH_FROM = {"x": 0.01, "y": 0.01, "z": 0.1, "psi": 0.01}


@pytest.mark.parametrize("channel", CHANNELS)
def test_reduced_controller_matches_full_at_low_and_mid_frequency(channel):
    """E4: |K_r(jw)| within 1 dB and its angle within 10 deg of K(jw), w in [0.01, 30] rad/s (z: from
    0.1 rad/s), reference and position inputs (Fig. 2.8)."""
    omega = np.logspace(np.log10(MATCH_FROM[channel]), np.log10(30.0), 60)
    full = frequency_response(_shipped(channel, "continuous_full"), omega)[:, 0, :2]
    reduced = frequency_response(_shipped(channel, "continuous"), omega)[:, 0, :2]
    assert np.abs(20 * np.log10(np.abs(reduced / full))).max() < 1.0
    assert np.degrees(np.abs(np.angle(reduced / full))).max() < 10.0


def _corners(plant):
    """Every corner of Table 2.4's box for the real blocks, with the neglected dynamics at -1, 0 and +1."""
    choices = [(-1.0, 1.0) if real else (-1.0, 0.0, 1.0) for real in plant.real_blocks]
    return [np.diag(c) for c in itertools.product(*choices)]


def motor_loop_actuator() -> ct.TransferFunction:
    """The flight stack's real actuator, linearised: the motor loop (2.46) makes the rotor error decay at
    lam = (1 + a1 a2) / (1 + a1 + a2) and feeds forward dOmega_d/dt through a tau_f low-pass, so
    (s + lam) Omega = (s / (tau_f s + 1) + lam) Omega_d; torques and lift follow Omega linearly about hover."""
    registry = ParamRegistry()
    a1, a2, tau_f = registry["BS_MOT_A1"], registry["BS_MOT_A2"], registry["BS_MOT_RATE_TAU"]
    lam = (1 + a1 * a2) / (1 + a1 + a2)
    return ct.tf([1 + tau_f * lam, lam], np.polymul([tau_f, 1.0], [1.0, lam]))


@pytest.mark.parametrize("actuator", ["W_a", "motor loop"])
@pytest.mark.parametrize("channel", CHANNELS)
def test_robust_stability_at_every_corner_continuous_and_discrete(channel, actuator):
    """E5: the reduced controller stabilises every corner, continuous, and Tustin K with the ZOH plant at 10 ms;
    with W_a (2.85) and with the flight stack's motor loop in its place."""
    plant = channel_plant(channel, actuator=motor_loop_actuator() if actuator == "motor loop" else None)
    reduced, tustin = _shipped(channel, "continuous"), _shipped(channel, "tustin")
    corners = _corners(plant)
    assert len(corners) == {"x": 72, "y": 72, "z": 6, "psi": 12}[channel]
    worst_c, worst_d = -np.inf, 0.0
    for delta in corners:
        perturbed = upper_lft_static(plant.system, delta)
        worst_c = max(worst_c, spectral_abscissa(lower_lft(perturbed, reduced, plant.n_y, plant.n_u)))
        discrete = ct.c2d(perturbed, SAMPLE_TIME_S, "zoh")
        worst_d = max(worst_d, spectral_radius(lower_lft(discrete, tustin, plant.n_y, plant.n_u)))
    assert worst_c < 0
    assert worst_d < 1
    if actuator == "W_a":
        assert discrete_loop_radius(plant, tustin) == pytest.approx(
            DATA["channels"][channel]["discrete_spectral_radius"], abs=1e-6)


@pytest.mark.parametrize("channel", CHANNELS)
def test_shipped_tustin_is_c2d_of_shipped_continuous(channel):
    """E6: the Tustin matrices are control.c2d(K_r, 10 ms, 'tustin') of the shipped continuous ones."""
    want = ct.c2d(_shipped(channel, "continuous"), SAMPLE_TIME_S, "tustin")
    for got_m, want_m in zip(matrices(_shipped(channel, "tustin")), matrices(want)):
        np.testing.assert_allclose(got_m, want_m, rtol=1e-12, atol=1e-12)


def test_ncf_reduction_is_exact_at_full_order_and_its_hankel_values_are_below_one():
    """The coprime factors of a controller are normalised (Hankel singular values < 1) and keeping every state
    gives the controller back."""
    full = _shipped("z", "continuous_full")
    same, hsv = ncf_reduce(full, full.nstates)
    assert np.all(hsv < 1.0) and np.all(np.diff(hsv) <= 1e-12)
    omega = np.logspace(-3, 3, 50)
    np.testing.assert_allclose(frequency_response(same, omega), frequency_response(full, omega), rtol=1e-6)


def test_d_scale_fit_recovers_a_rational_scale():
    """fit_scale returns the stable minimum-phase d(s) whose magnitude it was given."""
    true = ct.tf([2.0 / 0.1, 2.0], [1.0 / 3.0, 1.0])  # 2 (s / 0.1 + 1) / (s / 3 + 1)
    omega = OMEGA
    magnitude = np.abs(np.array([complex(true(1j * w)) for w in omega]))
    fit = fit_scale(omega, magnitude, np.ones_like(omega), 1)
    got = np.abs(np.array([complex(fit(1j * w)) for w in omega]))
    np.testing.assert_allclose(got, magnitude, rtol=1e-4)
    assert np.all(fit.poles().real < 0) and np.all(fit.zeros().real < 0)


def test_balanced_residualisation_keeps_the_dc_gain_and_is_exact_at_full_order():
    """Residualising the balanced coprime factors of a controller keeps their DC gain at every order."""
    factors, _ = left_coprime_factors(_shipped("psi", "continuous_full"))
    dc = frequency_response(factors, np.array([0.0]))[0]
    for order in (2, 5):
        reduced, _ = balanced_residualisation(factors, order)
        assert reduced.nstates == order
        np.testing.assert_allclose(frequency_response(reduced, np.array([0.0]))[0], dc, rtol=1e-8, atol=1e-10)
    same, _ = balanced_residualisation(factors, factors.nstates)
    omega = np.logspace(-3, 3, 50)
    np.testing.assert_allclose(frequency_response(same, omega), frequency_response(factors, omega), rtol=1e-6)


@pytest.mark.parametrize("channel", CHANNELS)
def test_reference_floor_is_below_the_shipped_controllers_reference_column(channel):
    """reference_floor bounds |N_e,r(jw)| of the shipped controllers from below at every frequency, and so
    their mu."""
    plant = channel_plant(channel)
    loop = lower_lft(plant.system, _shipped(channel, "continuous"), plant.n_y, plant.n_u)
    column = np.linalg.norm(frequency_response(loop, OMEGA)[:, plant.n_delta:plant.n_delta + plant.n_e,
                                                         plant.n_delta], axis=1)
    floor = reference_floor(plant)
    assert np.all(column >= floor * (1 - 1e-9))
    assert DATA["channels"][channel]["mu_reduced"] >= floor.max()


#: Table 2.4's real parameters of each channel (registry name, relative uncertainty), as the plants use them.
REAL_PARAMETERS = {"x": (("MDL_KR_XY", 0.25), ("MDL_IYY", 0.10), ("MDL_KT_XY", 0.25)),
                   "z": (("MDL_KT_Z", 0.25),), "psi": (("MDL_KR_Z", 0.25), ("MDL_IZZ", 0.10))}


def robust_reference_floor(channel: str) -> float:
    """A lower bound of mu for every controller: mu < beta keeps the performance below beta for parameters
    1 / beta of the way beyond Table 2.4's box, so beta >= the reference floor of the plant with every real
    parameter raised by p / beta (the direction that needs most effort); the smallest such beta, by bisection."""
    constants = model_constants()
    lo, hi = 0.1, 2.0
    while hi - lo > 1e-4:
        beta = 0.5 * (lo + hi)
        raised = {name: constants[name] * (1 + p / beta) for name, p in REAL_PARAMETERS[channel]}
        if reference_floor(channel_plant(channel, raised)).max() <= beta:
            hi = beta
        else:
            lo = beta
    return hi


def test_yaw_mu_of_the_thesis_is_out_of_reach_of_table_2_5_and_the_design_is_near_the_floor():
    """Psi with Table 2.5's weights and Table 2.4's I_z, K_rz: following M_ref = 1/(0.8 s + 1)^3 takes about
    0.07 N m per rad near 0.8 rad/s against W_u = 10, and the drag K_rz 25 % up takes more: no controller has
    mu below 0.86, against the thesis's 0.297. The shipped controller is within 2 % of that floor; z's floor is
    the thesis's z mu (0.896) within 4 %."""
    psi = robust_reference_floor("psi")
    assert 0.85 < psi < 0.88
    assert psi <= DATA["channels"]["psi"]["mu_reduced"] < psi * 1.02
    assert robust_reference_floor("z") == pytest.approx(0.896, rel=0.04)
