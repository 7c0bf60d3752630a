"""The reference prefilter is 1 / (T_f s + 1)^3 (2.94), with consistent derivatives."""

import numpy as np

from flightstack.guidance.prefilter import Prefilter


def test_step_response_of_a_third_order_lag():
    """Unit step: y(t) = 1 - e^(-t/T)(1 + t/T + t^2 / 2T^2), exact at the samples (ZOH of a step is exact)."""
    pf = Prefilter(0.5, 5.0, 0.01)
    pf.reset([0.0, 0.0, 0.0], 0.0)
    ys, yaw = [], []
    for _ in range(2000):
        s = pf.step([1.0, 0.0, 0.0], 1.0)
        ys.append(s[:, 0].copy())
        yaw.append(s[0, 3])
    t = np.arange(1, 2001) * 0.01
    for tf, y in ((0.5, np.array(ys)[:, 0]), (5.0, np.array(yaw))):
        u = t / tf
        np.testing.assert_allclose(y, 1 - np.exp(-u) * (1 + u + u**2 / 2), atol=1e-12)
    d = np.array(ys)
    np.testing.assert_allclose(np.gradient(d[:, 0], 0.01)[5:-5], d[5:-5, 1], atol=2e-4)  # rate is dy/dt
    np.testing.assert_allclose(np.gradient(d[:, 1], 0.01)[5:-5], d[5:-5, 2], atol=2e-3)  # accel is d2y/dt2
