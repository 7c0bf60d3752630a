"""Levant's robust exact differentiator (flightstack/estimation/differentiator.py), Euler-discretised.

Test signal: f(t) = 0.5 sin(2 t + phase) on three channels (phases 0, 1, 2.5 rad), so f' = cos(2 t + phase)
and |f''| <= 2; step dt = 0.01 s as in the estimator. The state starts NaN (new_differentiator), i.e. at
z0 = f(0), z1 = 0, an initial rate error of |f'(0)| up to 1.

Facts (measured values over these signals; bounds with margin):
  - Noise-free, L > 2: z1 reaches f' in finite time and then stays within 4 L dt of it. Measured: after
    0.39 s (L = 3), 0.22 s (L = 5), 0.06 s (L = 10) the error is below 4 L dt; from 1 s on its maximum is
    2.27, 2.22, 1.91 L dt. The discrete differentiator chatters by lambda0 L dt per step, so no bound
    below about L dt can hold; 4 L dt is 1.8x the worst measured. z0, the state after the step with
    f(t_k), is the Euler prediction of f(t_k + dt), within 5 L dt^2 of it (measured 3.2, 2.5, 1.8 L dt^2).
  - With L < |f''|max the rate cannot follow: z1 slews at exactly lambda0 L per second (checks that L
    bounds the second derivative it can track).
  - White noise uniform in [-eps, eps] on f, eps >= 20 L dt^2 (noise dominates the discretisation): the
    rate error stays below 2.5 sqrt(L eps) after 1 s. Measured over 20 seeds, max error / sqrt(L eps):
    L = 5: 1.60 (eps 0.01), 1.40 (0.03), 1.14 (0.1); L = 30: 1.22 (eps 0.1). A finite difference of the
    noisy signal would be off by up to 2 eps / dt, 9 to 28 sqrt(L eps) here.
"""

import math

import numpy as np
import pytest

from flightstack.estimation.differentiator import LAMBDA0, differentiator_step, new_differentiator

DT = 0.01
PHASES = np.array([0.0, 1.0, 2.5])


def signal(t):
    """(f, f') at times t (n,) for the three channels: (n, 3) each."""
    arg = 2.0 * np.asarray(t)[:, None] + PHASES
    return 0.5 * np.sin(arg), np.cos(arg)


def run(lipschitz, seconds, eps=0.0, seed=0):
    """States after each step (n, 3, 2) for samples f(t_k) (+ uniform noise of amplitude eps), t_k = k dt."""
    t = np.arange(int(round(seconds / DT))) * DT
    f, _ = signal(t)
    if eps:
        f = f + eps * np.random.default_rng(seed).uniform(-1.0, 1.0, f.shape)
    state = new_differentiator(3)
    out = np.empty((len(t), 3, 2))
    for k in range(len(t)):
        differentiator_step(state, f[k], lipschitz, DT)
        out[k] = state
    return t, out


@pytest.mark.parametrize("lipschitz", [3.0, 5.0, 10.0])
def test_converges_to_derivative_in_finite_time(lipschitz):
    """Noise-free, L above |f''| <= 2: the rate error, 1 at the start on channel 0, is below 4 L dt from t = 1 s
    on (measured: from 0.06-0.39 s on; worst 2.3 L dt), and z0 tracks f(t_k + dt) to 5 L dt^2 (worst 3.2)."""
    t, z = run(lipschitz, 10.0)
    f_next, df = signal(t + DT)[0], signal(t)[1]
    rate_err = np.abs(z[:, :, 1] - df)
    assert rate_err[0, 0] == pytest.approx(1.0)  # started at rate 0 against f'(0) = 1: there was something to do
    late = t >= 1.0
    assert rate_err[late].max() < 4.0 * lipschitz * DT, rate_err[late].max() / (lipschitz * DT)
    assert np.abs(z[late, :, 0] - f_next[late]).max() < 5.0 * lipschitz * DT**2


@pytest.mark.parametrize("lipschitz", [0.5, 1.0])
def test_rate_slews_at_lambda0_l_and_cannot_follow_a_faster_signal(lipschitz):
    """Each step moves z1 by at most lambda0 L dt (to 1e-12), so with lambda0 L = 0.55 or 1.1 below
    |f''|max = 2 the rate estimate falls behind: its error after 1 s exceeds 0.3 (measured 1.29, 1.06),
    where L = 3 achieves 0.07 (previous test). This is what makes L the bound on the tracked |f''|."""
    t, z = run(lipschitz, 10.0)
    steps = np.abs(np.diff(z[:, :, 1], axis=0))
    assert steps.max() == pytest.approx(LAMBDA0 * lipschitz * DT, rel=1e-12)
    assert np.abs(z[t >= 1.0, :, 1] - signal(t[t >= 1.0])[1]).max() > 0.3


@pytest.mark.parametrize("lipschitz,eps", [(5.0, 0.01), (5.0, 0.03), (5.0, 0.1), (30.0, 0.1)])
def test_noise_error_is_order_sqrt_l_eps(lipschitz, eps):
    """Uniform noise of amplitude eps on f (eps >= 20 L dt^2): after 1 s the rate error stays below
    2.5 sqrt(L eps), 5 seeds (measured worst over 20 seeds: 1.60 sqrt(L eps); module docstring)."""
    assert eps >= 20.0 * lipschitz * DT**2
    for seed in range(5):
        t, z = run(lipschitz, 10.0, eps=eps, seed=seed)
        late = t >= 1.0
        err = np.abs(z[late, :, 1] - signal(t[late])[1]).max()
        assert err < 2.5 * math.sqrt(lipschitz * eps), (seed, err / math.sqrt(lipschitz * eps))


def test_nan_state_starts_at_signal_with_zero_rate():
    """A state whose row is NaN starts at the signal with rate 0 (exactly), per channel: a channel that is
    already running is stepped as usual in the same call (to rtol 1e-14: the same formula evaluated
    here), and the state (stepped in place) carries no NaN."""
    state = new_differentiator(3)
    assert np.isnan(state).all()
    sig = np.array([0.7, -1.3, 2.0])
    differentiator_step(state, sig, 5.0, DT)
    out = state
    np.testing.assert_array_equal(out, np.column_stack([sig, np.zeros(3)]))
    mixed = np.array([[np.nan, np.nan], [1.0, 0.5], [np.nan, np.nan]])
    differentiator_step(mixed, sig, 4.0, DT)
    out = mixed
    np.testing.assert_array_equal(out[[0, 2]], [[0.7, 0.0], [2.0, 0.0]])
    # running channel: e = 1 - (-1.3) = 2.3 > 0, Euler step of both equations with Levant's lambda1 = 1.5,
    # lambda0 = 1.1 and sqrt(L) = 2
    np.testing.assert_allclose(out[1], [1.0 + DT * (-1.5 * 2.0 * math.sqrt(2.3) + 0.5), 0.5 - DT * 1.1 * 4.0],
                               rtol=1e-14)
    assert not np.isnan(out).any()
