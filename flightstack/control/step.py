"""One control period of one vehicle after its estimator and navigator: the prefilter one step toward the
navigator's target, then the cascades (backstepping) or the mu controllers, the allocation and the motor loop."""

from numba import njit

from flightstack.control import backstepping
from flightstack.control.mu_onboard import control_step as mu_control_step
from flightstack.estimation.estimator import Estimate
from flightstack.guidance.prefilter import prefilter_step
from packing.layout import Layout

#: The control output, as reference_and_control (or reference_and_mu_control) writes it: motor voltages (V), lift
#: f (N), torque (N m, K_h), attitude reference (rad; the mu controllers have none: 0, 0, Psi_d), the number of
#: outputs the mu controllers clipped this step (backstepping: 0).
OUT = Layout([("volts", 4), ("lift", 1), ("torque", 3), ("attitude_ref", 3), ("clips", 1)], size=12)
OUT_VOLTS, OUT_TORQUE, OUT_ATT_REF = OUT["volts"], OUT["torque"], OUT["attitude_ref"]
OUT_LIFT, OUT_CLIPS = OUT.start("lift"), OUT.start("clips")
#: The kernels' config: the packed ControlConfig, then the prefilter's a (4x3x3) and b (3x4).
CONFIG = Layout([("control", backstepping.N_CONFIG), ("prefilter_a", (4, 3, 3)), ("prefilter_b", (3, 4))])
_CONTROL, _PREFILTER_A, _PREFILTER_B = (CONFIG[name] for name in CONFIG)
#: The element of CONFIG holding ControlConfig.volts_max (V): the power module's voltage lowers it.
VOLTS_MAX = _CONTROL.start + backstepping.ControlConfig._fields.index("volts_max")
_MEMORY_SPEED_REF, _MEMORY_SPEED_REF_RATE = backstepping.MEMORY["speed_ref"], backstepping.MEMORY["speed_ref_rate"]
_PREFILTER_A_SHAPE, _PREFILTER_B_SHAPE = CONFIG.shapes["prefilter_a"], CONFIG.shapes["prefilter_b"]
#: The scratch reference_and_control needs (backstepping.control_step's work).
WORK_SIZE = 15
#: The estimate rows (Estimate's order) the cascades read.
_EST_ATTITUDE, _EST_ATTITUDE_RATE, _EST_POSITION, _EST_VELOCITY = (Estimate._fields.index(name) for name in (
    "attitude", "attitude_rate", "position", "velocity"))


@njit(cache=True)
def reference_and_control(est, rotor_speeds, pf_state, target, memory, config, out, dt, work):
    """Prefilter one step toward the target, then run the cascades on the estimate rows `est`.

    config: the CONFIG layout; memory: ControlMemory's buffer; out: the OUT layout; work: WORK_SIZE floats of
    scratch.
    """
    prefilter_step(pf_state, config[_PREFILTER_A].reshape(_PREFILTER_A_SHAPE),
                   config[_PREFILTER_B].reshape(_PREFILTER_B_SHAPE), target)
    c = backstepping.unpack(config[_CONTROL])
    out[OUT_LIFT] = backstepping.control_step(
        est[_EST_POSITION], est[_EST_VELOCITY], est[_EST_ATTITUDE], est[_EST_ATTITUDE_RATE], rotor_speeds, pf_state,
        memory[_MEMORY_SPEED_REF], memory[_MEMORY_SPEED_REF_RATE], dt, c, out[OUT_VOLTS], out[OUT_TORQUE],
        out[OUT_ATT_REF], work)


@njit(cache=True)
def reference_and_mu_control(est, rotor_speeds, pf_state, target, memory, mu_state, mu_config, config, out, dt):
    """Prefilter one step toward the target, then the mu controllers (mu_onboard.control_step) in place of both
    cascades, the allocation (2.48) and the motor loop (2.46). mu_state, mu_config: mu_onboard's STATE, CONFIG."""
    prefilter_step(pf_state, config[_PREFILTER_A].reshape(_PREFILTER_A_SHAPE),
                   config[_PREFILTER_B].reshape(_PREFILTER_B_SHAPE), target)
    c = backstepping.unpack(config[_CONTROL])
    torque = out[OUT_TORQUE]
    torque[0], torque[1], torque[2], lift, clips = mu_control_step(est, pf_state, mu_state, mu_config, c)
    backstepping.drive_motors(torque, lift, rotor_speeds, memory[_MEMORY_SPEED_REF], memory[_MEMORY_SPEED_REF_RATE],
                              dt, c, out[OUT_VOLTS])
    out[OUT_LIFT] = lift
    att_ref = out[OUT_ATT_REF]
    att_ref[0], att_ref[1], att_ref[2] = 0.0, 0.0, pf_state[0, 3]
    out[OUT_CLIPS] = clips
