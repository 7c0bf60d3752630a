"""The mu controllers flying the vehicle (CTRL_TYPE = 1): selection, arming, the step against an independent
numpy evaluation of D.2's inputs, bumpless start, clipping (acceptance tests E7, E8)."""

import math

import numpy as np
import pytest

from flightstack.commander import Commander
from flightstack.control import mu_onboard
from flightstack.control.mu import load_controllers
from flightstack.control.mu_onboard import CLIP_TAU_XY, CLIP_TAU_Z, CONFIG, STATE, dc_gains, with_balanced_reference
from flightstack.estimation.estimator import Estimate
from flightstack.mission import ItemKind, MissionItem
from flightstack.onboard import OUT_ATT_REF, OUT_CLIPS, OUT_LIFT, OUT_TORQUE, FlightStack
from flightstack.params import ParamError, ParamRegistry
from frames.constants import GRAVITY
from quadstack.lockstep import LockstepVehicle

SLOW_MOTOR_GAINS = {"BS_MOT_A1": 0.4, "BS_MOT_A2": 0.016}  # Table 2.8: the rotor error decays in 1.41 s


def _registry(**values) -> ParamRegistry:
    reg = ParamRegistry()
    for name, value in values.items():
        reg.set(name, value)
    return reg


def _until_estimate(vehicle: LockstepVehicle, limit_steps: int = 1000) -> None:
    for _ in range(limit_steps):
        vehicle.step()
        if vehicle.stack.estimate is not None:
            return
    raise AssertionError("no estimate")


def test_ctrl_type_and_the_mu_options_are_refused_while_armed():
    """E8: CTRL_TYPE (and the mu options) may change on the ground, not in flight."""
    reg = ParamRegistry()
    reg.set("CTRL_TYPE", 1)
    reg.armed = True
    for name in ("CTRL_TYPE", "MU_XY_FRAME", "MU_TILT_COMP", "MU_REF_BALANCE"):
        with pytest.raises(ParamError, match="armed"):
            reg.set(name, 0)
        with pytest.raises(ParamError, match="armed"):
            ParamRegistry().set(name, 1, in_flight=True)
    assert reg["CTRL_TYPE"] == 1
    with pytest.raises(ParamError, match="outside"):
        ParamRegistry().set("MU_MEAS_SRC", 1)  # raw measurements: not built


def test_arming_refused_with_a_motor_loop_slower_than_the_design():
    """D.1: Table 2.8's motor gains (1.4 s) are outside W_a; backstepping still arms with them."""
    mu_slow = LockstepVehicle(1, _registry(CTRL_TYPE=1, **SLOW_MOTOR_GAINS))
    _until_estimate(mu_slow)
    why = Commander(mu_slow.stack).prearm_failure()
    assert why is not None and "motor loop too slow (1.41 s > 0.4 s" in why
    with pytest.raises(RuntimeError, match="motor loop too slow"):
        mu_slow.stack.arm()
    assert not mu_slow.stack.armed
    backstepping_slow = FlightStack(_registry(**SLOW_MOTOR_GAINS))
    assert backstepping_slow.arming_refusal() is None
    assert FlightStack(_registry(CTRL_TYPE=1)).arming_refusal() is None  # default gains: 0.21 s


def test_balanced_reference_gives_no_offset_from_r_equal_y():
    """MU_REF_BALANCE: the DC gains from r and from the measured position cancel; the loop's matrices (a, c and
    b, d of the measurements) are untouched."""
    for channel, k in load_controllers().items():
        balanced = with_balanced_reference(k)
        g = dc_gains(balanced)
        assert abs(g[0] + g[1]) < 1e-12 * abs(g[1]), channel
        assert abs(dc_gains(k)[0] + dc_gains(k)[1]) > 1e-4 * abs(g[1]), channel  # the shipped ones do differ
        np.testing.assert_array_equal(balanced.a, k.a)
        np.testing.assert_array_equal(balanced.b[:, 1:], k.b[:, 1:])


def _inputs_by_hand(est: np.ndarray, pf: np.ndarray) -> dict[str, np.ndarray]:
    """D.2 written out in numpy: heading frame (2.69) of r, position and R_t a_t."""
    att, rate = est[Estimate._fields.index("attitude")], est[Estimate._fields.index("attitude_rate")]
    pos, acc_t = est[Estimate._fields.index("position")], est[Estimate._fields.index("accel_t")]
    phi, theta, psi = att
    rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
    ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
    rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    acc = rz @ ry @ rx @ acc_t
    heading = rz[:2, :2].T
    r_h, p_h, a_h = heading @ pf[0, :2], heading @ pos[:2], heading @ acc[:2]
    return {"x": np.array([r_h[0], p_h[0], a_h[0], theta, rate[1]]),
            "y": np.array([r_h[1], p_h[1], a_h[1], phi, rate[0]]),
            "z": np.array([pf[0, 2], pos[2], acc[2]]), "psi": np.array([pf[0, 3], psi, rate[2]])}


def _take_off(registry: ParamRegistry, seconds: float) -> LockstepVehicle:
    vehicle = LockstepVehicle(2, registry)
    _until_estimate(vehicle)
    for _ in range(300):  # 3 s on the floor for the estimator
        vehicle.step()
    vehicle.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0),
                                 MissionItem(ItemKind.WAYPOINT, (0.5, 0.3, 1.2), 0.6)])
    for _ in range(round(seconds * 100)):
        vehicle.step()
    return vehicle


@pytest.mark.parametrize("xy_frame", [0, 1])
def test_flight_stack_step_equals_the_controllers_evaluated_by_hand(xy_frame):
    """E8: in flight, the torque and lift FlightStack outputs are u = C x + D y of the four (balanced) controllers
    on D.2's inputs computed independently here, and the state advances to A x + B y (after the yaw-increment
    rotation of the x/y state pairs with MU_XY_FRAME = 1)."""
    vehicle = _take_off(_registry(CTRL_TYPE=1, MU_XY_FRAME=xy_frame), 6.0)
    stack = vehicle.stack
    controllers = {ch: with_balanced_reference(k) for ch, k in load_controllers().items()}
    for _ in range(50):
        before = STATE.views(stack.mu.state.copy())
        vehicle.step()
        est, pf = stack.estimator.out, stack.prefilter.state
        assert stack.out[OUT_CLIPS] == 0
        y = _inputs_by_hand(est, pf)
        x = {ch: before[f"state_{ch}"].copy() for ch in controllers}
        if xy_frame:
            turn = est[Estimate._fields.index("attitude"), 2] - before["yaw"][0]
            c, s = math.cos(turn), math.sin(turn)
            x["x"], x["y"] = c * x["x"] + s * x["y"], -s * x["x"] + c * x["y"]
        u = {ch: (k.c @ x[ch] + k.d @ y[ch])[0] for ch, k in controllers.items()}
        after = STATE.views(stack.mu.state)
        for ch, k in controllers.items():
            np.testing.assert_allclose(after[f"state_{ch}"], k.a @ x[ch] + k.b @ y[ch], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(stack.out[OUT_TORQUE], [u["y"], u["x"], u["psi"]], rtol=1e-9, atol=1e-12)
        assert stack.out[OUT_LIFT] == pytest.approx(stack.control.mass * GRAVITY + u["z"], rel=1e-12)
        assert stack.out[OUT_ATT_REF][0] == 0.0 and stack.out[OUT_ATT_REF][1] == 0.0  # no attitude reference
    assert np.abs(stack.out[OUT_TORQUE]).max() > 1e-4  # the channels are working, not idling at zero


def test_bumpless_start_asks_for_hover():
    """E7 on board: the first mu step after a mission start on the floor asks for f = m g and tau = 0 (the
    controllers are strictly proper: the prefilter's first step toward the target shows only in the next)."""
    vehicle = LockstepVehicle(3, _registry(CTRL_TYPE=1))
    _until_estimate(vehicle)
    for _ in range(300):
        vehicle.step()
    stack = vehicle.stack
    stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0)])
    assert not stack.mu.started
    vehicle.step()
    assert stack.mu.started
    assert abs(stack.out[OUT_LIFT] - stack.control.mass * GRAVITY) < 1e-6  # N
    assert np.abs(stack.out[OUT_TORQUE]).max() < 1e-9  # N m
    floor = vehicle.world.state[2]
    for _ in range(500):
        vehicle.step()
    assert vehicle.world.state[2] - floor > 0.3  # m: then it takes off


def test_outputs_clipped_and_every_clip_counted():
    """D.3: a 50 m position error and a 30 rad yaw error drive every output past its clip; each counts."""
    stack = FlightStack(_registry(CTRL_TYPE=1))
    c = stack.control
    est = np.zeros((len(Estimate._fields), 3))
    pf = np.zeros((3, 4))
    pf[0] = (50.0, -50.0, 60.0, 30.0)
    mu = stack.mu
    mu.start(est, np.zeros((3, 4)))
    clipped = set()
    for _ in range(30):
        tau_x, tau_y, tau_z, lift, clips = mu_onboard.control_step(est, pf, mu.state, mu.config, c)
        outputs = {"tau_x": abs(tau_x) == CLIP_TAU_XY, "tau_y": abs(tau_y) == CLIP_TAU_XY,
                   "tau_z": abs(tau_z) == CLIP_TAU_Z, "lift": lift == pytest.approx(stack.max_lift, rel=1e-12)}
        assert clips == sum(outputs.values())
        clipped |= {name for name, hit in outputs.items() if hit}
    assert clipped == {"tau_x", "tau_y", "tau_z", "lift"}


def test_tilt_compensation_divides_the_lift_by_the_tilt():
    """MU_TILT_COMP = 1: f = (m g + u') / (cos Phi cos Theta), the same controller state otherwise."""
    est = np.zeros((len(Estimate._fields), 3))
    est[Estimate._fields.index("attitude")] = (0.1, -0.05, 0.0)
    lifts = []
    for comp in (0, 1):
        stack = FlightStack(_registry(CTRL_TYPE=1, MU_TILT_COMP=comp))
        assert stack.mu.config[CONFIG.start("tilt_comp")] == comp
        stack.mu.start(est, np.zeros((3, 4)))
        lifts.append(mu_onboard.control_step(est, np.zeros((3, 4)), stack.mu.state, stack.mu.config,
                                             stack.control)[3])
    assert lifts[1] == pytest.approx(lifts[0] / (math.cos(0.1) * math.cos(-0.05)), rel=1e-12)
