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
    SAMPLE_TIME_S,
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
from flightstack.control.mu_design.mu_analysis import OMEGA, analyse  # noqa: E402
from flightstack.control.mu_design.plants import CHANNELS, channel_plant  # noqa: E402
from flightstack.control.mu_design.reduction import ncf_reduce  # noqa: E402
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
    """E4: orders 8, 8, 5, 5 where they keep mu < 1 with the full P; above that only if one state less fails."""
    record = DATA["channels"][channel]
    assert record["order_reduced"] >= REDUCED_ORDER[channel]
    if record["order_reduced"] > REDUCED_ORDER[channel]:
        smaller, _ = ncf_reduce(_shipped(channel, "continuous_full"), record["order_reduced"] - 1)
        assert analyse(channel_plant(channel), smaller, OMEGA, mixed_bound=False).mu_complex >= 1.0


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
