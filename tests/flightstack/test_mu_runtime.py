"""The shipped mu controllers on board: loading without slycot, the kernels (acceptance tests E6, E7)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.control.mu import (
    SHIPPED,
    bumpless_state,
    controller_step,
    heading_frame,
    load_controllers,
    rotate_state_pairs,
    steady_state,
)

REPO = Path(__file__).resolve().parents[2]


def test_shipped_controllers_load_without_control_or_slycot():
    """E6: the runtime needs neither package (they are blocked from import in a fresh interpreter)."""
    code = ("import sys; sys.modules['control'] = None; sys.modules['slycot'] = None\n"
            "from flightstack.control.mu import load_controllers\n"
            "c = load_controllers(); print(sorted(c), [c[k].a.shape[0] for k in ('x', 'y', 'z', 'psi')])")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    orders = [json.loads(SHIPPED.read_text())["channels"][k]["order_reduced"] for k in ("x", "y", "z", "psi")]
    assert out.stdout.strip() == f"['psi', 'x', 'y', 'z'] {orders}"


def _run(controller, inputs: np.ndarray, state: np.ndarray) -> np.ndarray:
    scratch = np.empty(state.shape[0])
    return np.array([controller_step(controller.a, controller.b, controller.c, controller.d, state, y, scratch)
                     for y in inputs])


@pytest.mark.parametrize("channel", ["x", "y", "z", "psi"])
def test_kernel_step_response_equals_control_forced_response(channel):
    """E6: the kernel's response to a step and noise on every input = control.forced_response, to 1e-12."""
    ct = pytest.importorskip("control")
    k = load_controllers()[channel]
    rng = np.random.default_rng(3)
    steps = 300
    inputs = np.ones((steps, k.b.shape[1])) + 0.1 * rng.standard_normal((steps, k.b.shape[1]))
    got = _run(k, inputs, np.zeros(k.a.shape[0]))
    want = ct.forced_response(ct.ss(k.a, k.b, k.c, k.d, 0.01), U=inputs.T).outputs
    np.testing.assert_allclose(got, np.ravel(want), rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))


HOVER_INPUTS = [("z", [3.0, 3.0, 0.0]), ("x", [1.2, 1.2, 0.0, 0.0, 0.0]), ("y", [-0.7, -0.7, 0.0, 0.0, 0.0]),
                ("psi", [0.4, 0.4, 0.0])]
#: the channels' control limits behind W_u (2.90), Table 2.5: N m, N m, N, N m
LIMIT = {"x": 0.25, "y": 0.25, "z": 2.5, "psi": 0.1}


@pytest.mark.parametrize("channel, inputs", HOVER_INPUTS)
def test_steady_state_holds_still_with_the_dc_output(channel, inputs):
    """x_0 = (I - A)^+ B y_0 does not move under y_0, and its output is the DC gain K(1) y_0."""
    k = load_controllers()[channel]
    y0 = np.array(inputs)
    state = steady_state(k, y0)
    start = state.copy()
    outputs = _run(k, np.tile(y0, (100, 1)), state)
    np.testing.assert_allclose(state, start, rtol=0, atol=1e-9 * max(1.0, np.abs(start).max()))
    dc_gain = k.c @ np.linalg.solve(np.eye(k.a.shape[0]) - k.a, k.b) + k.d
    np.testing.assert_allclose(outputs, (dc_gain @ y0)[0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("channel, inputs", HOVER_INPUTS)
def test_bumpless_start_at_hover(channel, inputs):
    """E7: at hover with r equal to the measured position the first output is |u'| < 1e-6 N, |tau| < 1e-9 N m,
    and over the first second it moves by less than 0.5 % of the channel's limit a step."""
    k = load_controllers()[channel]
    y0 = np.array(inputs)
    outputs = _run(k, np.tile(y0, (100, 1)), bumpless_state(k, y0))
    assert abs(outputs[0]) < (1e-6 if channel == "z" else 1e-9)
    assert np.abs(np.diff(outputs)).max() < 5e-3 * LIMIT[channel]


def test_y_controller_is_the_x_controller_on_sign_flipped_attitude():
    """E7: K_y(r, y, a, Phi, Phi') = -K_x(r, y, a, -Phi, -Phi') at every step."""
    ks = load_controllers()
    rng = np.random.default_rng(5)
    inputs = rng.standard_normal((200, 5))
    got_y = _run(ks["y"], inputs, np.zeros(ks["y"].a.shape[0]))
    got_x = _run(ks["x"], inputs * np.array([1, 1, 1, -1, -1]), np.zeros(ks["x"].a.shape[0]))
    np.testing.assert_allclose(got_y, -got_x, rtol=0, atol=1e-12)


def test_heading_frame_rotation_2_69():
    """E7: at Psi = 90 deg x^h = y and y^h = -x; the rotation keeps lengths."""
    xh, yh = heading_frame(math.pi / 2, 2.0, 3.0)
    assert (xh, yh) == pytest.approx((3.0, -2.0), abs=1e-15)
    xh, yh = heading_frame(0.3, 1.0, -2.0)
    assert math.hypot(xh, yh) == pytest.approx(math.sqrt(5.0), rel=1e-15)


def test_state_pair_rotation():
    """E7: MU_XY_FRAME = 1's rotation: zero increment is the identity; otherwise the heading-frame turn of each
    (x_k, y_k) pair, and a planar loop's outputs turn with it."""
    rng = np.random.default_rng(7)
    sx, sy = rng.standard_normal(8), rng.standard_normal(8)
    ax, ay = sx.copy(), sy.copy()
    rotate_state_pairs(ax, ay, 0.0)
    assert np.array_equal(ax, sx) and np.array_equal(ay, sy)
    rotate_state_pairs(ax, ay, 0.4)
    want = [heading_frame(0.4, a, b) for a, b in zip(sx, sy)]
    np.testing.assert_allclose(np.column_stack([ax, ay]), np.array(want), rtol=0, atol=1e-15)
    rotate_state_pairs(ax, ay, -0.4)
    np.testing.assert_allclose(np.column_stack([ax, ay]), np.column_stack([sx, sy]), atol=1e-15)


def test_shipped_file_is_the_default():
    assert SHIPPED.name == "mu_controllers.json" and SHIPPED.exists()
