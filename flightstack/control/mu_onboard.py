"""The mu controllers of section 2.5 flying the vehicle (CTRL_TYPE = 1): packed matrices and state, the inputs of
one step from the estimate and the reference, and the outputs tau and f for the allocation (2.48).

Per step (10 ms), with c = cos Psi, s = sin Psi of the estimated yaw, planar vectors in the heading frame (2.69):
    K_x   : [r_x^h, x^h, a_x^h, Theta, Theta']  -> tau_y
    K_y   : [r_y^h, y^h, a_y^h, Phi,   Phi'  ]  -> tau_x    (the x design mirrored; the sign flip is inside K_y)
    K_z   : [r_z,   z,   a_z               ]  -> u'       (f = m g + u')
    K_Psi : [r_Psi, Psi, Psi'              ]  -> tau_z
r: the prefilter's value row; a = R_t(eta) a_t, the estimator's kinematic acceleration in K_E. Outputs are clipped
(f to [BS_LIFT_MIN, 4 b Omega_max^2], |tau| to CLIP_* below) and every clip is counted.
"""

import math

import numpy as np
from numba import njit

from flightstack.control import backstepping
from flightstack.control.mu import (
    DiscreteController,
    bumpless_state,
    controller_step,
    heading_frame,
    load_controllers,
    rotate_state_pairs,
)
from flightstack.estimation.estimator import Estimate
from frames.constants import GRAVITY
from frames.rotations import rot_body_to_world_into
from packing.layout import Layout

CHANNELS = ("x", "y", "z", "psi")
#: The shipped controllers' orders and input counts; load checks the data file against them (the compiled
#: kernels freeze the offsets below).
ORDERS = {"x": 8, "y": 8, "z": 5, "psi": 7}
N_INPUTS = {"x": 5, "y": 5, "z": 3, "psi": 3}
#: Torque clips (N m): four times the limits behind W_u (2.90), Table 2.5: 0.25 N m for tau_x, tau_y, 0.1 for tau_z.
CLIP_TAU_XY = 1.0
CLIP_TAU_Z = 0.4
#: The slowest motor loop (s, 1 / rotor error decay rate of (2.46)) the design's W_a (T_a = 0.2 s) stands for.
MOTOR_LOOP_TAU_MAX = 0.4

#: The controllers' matrices, channel after channel: a (n, n), b (n, m), c (1, n), d (1, m).
MATRICES = Layout([(f"{name}_{ch}", shape) for ch in CHANNELS for name, shape in (
    ("a", (ORDERS[ch], ORDERS[ch])), ("b", (ORDERS[ch], N_INPUTS[ch])), ("c", (1, ORDERS[ch])),
    ("d", (1, N_INPUTS[ch])))])
#: The packed config: the matrices, then the options MU_XY_FRAME and MU_TILT_COMP (0.0 / 1.0).
CONFIG = Layout([("matrices", MATRICES.size), ("xy_frame", 1), ("tilt_comp", 1)])
#: The controller state: each channel's x_k, the yaw (rad) its x/y states are expressed at, the inputs y_k of
#: the step and a scratch row for controller_step and write_inputs' R_t (3, 3).
STATE = Layout([*((f"state_{ch}", ORDERS[ch]) for ch in CHANNELS), ("yaw", 1),
                *((f"inputs_{ch}", N_INPUTS[ch]) for ch in CHANNELS), ("scratch", max(9, *ORDERS.values()))])

_M = {name: MATRICES[name] for name in MATRICES}
_S = {name: MATRICES.shapes[name] for name in MATRICES}
_A_X, _B_X, _C_X, _D_X = (_M[f"{k}_x"] for k in "abcd")
_A_Y, _B_Y, _C_Y, _D_Y = (_M[f"{k}_y"] for k in "abcd")
_A_Z, _B_Z, _C_Z, _D_Z = (_M[f"{k}_z"] for k in "abcd")
_A_P, _B_P, _C_P, _D_P = (_M[f"{k}_psi"] for k in "abcd")
_SA_X, _SB_X, _SC_X, _SD_X = (_S[f"{k}_x"] for k in "abcd")
_SA_Y, _SB_Y, _SC_Y, _SD_Y = (_S[f"{k}_y"] for k in "abcd")
_SA_Z, _SB_Z, _SC_Z, _SD_Z = (_S[f"{k}_z"] for k in "abcd")
_SA_P, _SB_P, _SC_P, _SD_P = (_S[f"{k}_psi"] for k in "abcd")
_MATRICES = CONFIG["matrices"]
_XY_FRAME, _TILT_COMP = CONFIG.start("xy_frame"), CONFIG.start("tilt_comp")
_X_X, _X_Y, _X_Z, _X_P = (STATE[f"state_{ch}"] for ch in CHANNELS)
_IN_X, _IN_Y, _IN_Z, _IN_P = (STATE[f"inputs_{ch}"] for ch in CHANNELS)
_YAW, _SCRATCH = STATE.start("yaw"), STATE["scratch"]
_EST_ATTITUDE, _EST_ATTITUDE_RATE, _EST_POSITION, _EST_ACCEL_T = (Estimate._fields.index(name) for name in (
    "attitude", "attitude_rate", "position", "accel_t"))


def load_checked() -> dict[str, DiscreteController]:
    """The shipped controllers, checked against ORDERS and N_INPUTS."""
    controllers = load_controllers()
    for ch in CHANNELS:
        k = controllers[ch]
        if k.a.shape[0] != ORDERS[ch] or k.b.shape[1] != N_INPUTS[ch]:
            raise ValueError(f"mu controller {ch}: order {k.a.shape[0]} with {k.b.shape[1]} inputs, "
                             f"{ORDERS[ch]} with {N_INPUTS[ch]} expected")
    return controllers


def dc_gains(controller: DiscreteController) -> np.ndarray:
    """The controller's gain at z = 1 from each input: C (I - A)^-1 B + D."""
    n = controller.a.shape[0]
    return (controller.c @ np.linalg.solve(np.eye(n) - controller.a, controller.b) + controller.d)[0]


def with_balanced_reference(controller: DiscreteController) -> DiscreteController:
    """The controller with its reference input (the first) scaled by -g_y / g_r, its DC gains from the measured
    position (the second input) and from r: then r = y is the steady state, wherever r is. The shipped
    controllers have no integral action and these gains differ (Psi: 1.3 %), so unscaled the held yaw lags a
    reference of 7 rad by 0.09 rad. r is outside the feedback loop: stability and robustness are unchanged."""
    g = dc_gains(controller)
    scale = -g[1] / g[0]
    b, d = controller.b.copy(), controller.d.copy()
    b[:, 0] *= scale
    d[:, 0] *= scale
    return controller._replace(b=b, d=d)


def pack_config(controllers: dict[str, DiscreteController], xy_frame: bool, tilt_comp: bool) -> np.ndarray:
    """The CONFIG array of the controllers and the options."""
    matrices = MATRICES.pack(**{f"{name}_{ch}": getattr(controllers[ch], name) for ch in CHANNELS for name in "abcd"})
    return CONFIG.pack(matrices=matrices, xy_frame=float(xy_frame), tilt_comp=float(tilt_comp))


def motor_loop_time_constant(c: backstepping.ControlConfig) -> float:
    """1 / the rotor error's decay rate (1 + a1 a2) / (1 + a1 + a2) of (2.46), s."""
    return (1.0 + c.mot_a1 + c.mot_a2) / (1.0 + c.mot_a1 * c.mot_a2)


def arming_refusal(c: backstepping.ControlConfig) -> str | None:
    """Why the mu controllers may not fly with these motor gains, or None."""
    tau = motor_loop_time_constant(c)
    if tau > MOTOR_LOOP_TAU_MAX:
        return (f"mu controller: motor loop too slow ({tau:.2f} s > {MOTOR_LOOP_TAU_MAX} s, BS_MOT_A1/A2), "
                "outside the design's actuator model")
    return None


@njit(cache=True)
def write_inputs(est, pf_state, state):
    """The channels' inputs y_k (state's inputs_* fields) from the estimate rows est and the prefilter state."""
    att, rate, pos, acc_t = est[_EST_ATTITUDE], est[_EST_ATTITUDE_RATE], est[_EST_POSITION], est[_EST_ACCEL_T]
    r = state[_SCRATCH][:9].reshape(3, 3)
    rot_body_to_world_into(r, att[0], att[1], att[2])
    acc0 = r[0, 0] * acc_t[0] + r[0, 1] * acc_t[1] + r[0, 2] * acc_t[2]  # R_t a_t, in K_E
    acc1 = r[1, 0] * acc_t[0] + r[1, 1] * acc_t[1] + r[1, 2] * acc_t[2]
    acc2 = r[2, 0] * acc_t[0] + r[2, 1] * acc_t[1] + r[2, 2] * acc_t[2]
    psi = att[2]
    rx, ry = heading_frame(psi, pf_state[0, 0], pf_state[0, 1])
    px, py = heading_frame(psi, pos[0], pos[1])
    ax, ay = heading_frame(psi, acc0, acc1)
    ix, iy, iz, ip = state[_IN_X], state[_IN_Y], state[_IN_Z], state[_IN_P]
    ix[0], ix[1], ix[2], ix[3], ix[4] = rx, px, ax, att[1], rate[1]
    iy[0], iy[1], iy[2], iy[3], iy[4] = ry, py, ay, att[0], rate[0]
    iz[0], iz[1], iz[2] = pf_state[0, 2], pos[2], acc2
    ip[0], ip[1], ip[2] = pf_state[0, 3], psi, rate[2]


@njit(cache=True)
def _clip(value, low, high, clips):
    """(value clipped to [low, high], clips + 1 if it was clipped)."""
    if value < low:
        return low, clips + 1
    if value > high:
        return high, clips + 1
    return value, clips


@njit(cache=True)
def control_step(est, pf_state, state, config, c):
    """One step of the four controllers: inputs from est and pf_state, state advanced in place.

    c: the backstepping ControlConfig (mass, lift limits, volts_max for the largest lift).
    Returns (tau_x, tau_y, tau_z) (N m, K_h), lift f (N) and the number of outputs clipped.
    """
    write_inputs(est, pf_state, state)
    m, scratch, psi = config[_MATRICES], state[_SCRATCH], est[_EST_ATTITUDE, 2]
    if config[_XY_FRAME] == 1.0:
        rotate_state_pairs(state[_X_X], state[_X_Y], psi - state[_YAW])
    state[_YAW] = psi
    tau_y = controller_step(m[_A_X].reshape(_SA_X), m[_B_X].reshape(_SB_X), m[_C_X].reshape(_SC_X),
                            m[_D_X].reshape(_SD_X), state[_X_X], state[_IN_X], scratch)
    tau_x = controller_step(m[_A_Y].reshape(_SA_Y), m[_B_Y].reshape(_SB_Y), m[_C_Y].reshape(_SC_Y),
                            m[_D_Y].reshape(_SD_Y), state[_X_Y], state[_IN_Y], scratch)
    lift_dev = controller_step(m[_A_Z].reshape(_SA_Z), m[_B_Z].reshape(_SB_Z), m[_C_Z].reshape(_SC_Z),
                               m[_D_Z].reshape(_SD_Z), state[_X_Z], state[_IN_Z], scratch)
    tau_z = controller_step(m[_A_P].reshape(_SA_P), m[_B_P].reshape(_SB_P), m[_C_P].reshape(_SC_P),
                            m[_D_P].reshape(_SD_P), state[_X_P], state[_IN_P], scratch)
    lift = c.mass * GRAVITY + lift_dev
    if config[_TILT_COMP] == 1.0:
        lift /= math.cos(est[_EST_ATTITUDE, 0]) * math.cos(est[_EST_ATTITUDE, 1])
    clips = 0
    lift, clips = _clip(lift, c.lift_min, 4.0 * c.lift_b * backstepping.max_rotor_speed(c) ** 2, clips)
    tau_x, clips = _clip(tau_x, -CLIP_TAU_XY, CLIP_TAU_XY, clips)
    tau_y, clips = _clip(tau_y, -CLIP_TAU_XY, CLIP_TAU_XY, clips)
    tau_z, clips = _clip(tau_z, -CLIP_TAU_Z, CLIP_TAU_Z, clips)
    return tau_x, tau_y, tau_z, lift, clips


def bumpless_start(controllers: dict[str, DiscreteController], est: np.ndarray, pf_state: np.ndarray,
                   state: np.ndarray) -> None:
    """Each channel's state set to bumpless_state of the present inputs (zero output, nearest to holding
    still), the yaw to the estimate's: the first step then asks for hover without a bump."""
    write_inputs(est, pf_state, state)
    for ch in CHANNELS:
        state[STATE[f"state_{ch}"]] = bumpless_state(controllers[ch], state[STATE[f"inputs_{ch}"]])
    state[_YAW] = est[_EST_ATTITUDE, 2]


class MuController:
    """The four controllers of one vehicle: the packed config (CONFIG) and state (STATE), and whether the
    state has been started bumplessly since the last reset."""

    def __init__(self, xy_frame: bool, tilt_comp: bool, balanced_reference: bool,
                 arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        """arrays: (config, state, started) views to work in (a fleet's row; started: 1 element, 1.0 when
        started); default its own."""
        self.controllers = load_checked()
        if balanced_reference:
            self.controllers = {ch: with_balanced_reference(k) for ch, k in self.controllers.items()}
        self.config, self.state, self._started = arrays or (np.zeros(CONFIG.size), np.zeros(STATE.size), np.zeros(1))
        self.config[:] = pack_config(self.controllers, xy_frame, tilt_comp)
        self.state[:] = 0.0
        self._started[0] = 0.0

    @property
    def started(self) -> bool:
        """Whether the state has been started bumplessly since the last reset."""
        return bool(self._started[0] == 1.0)

    def reset(self) -> None:
        """The next step starts bumplessly again (arming, disarming, a mission started on the ground)."""
        self._started[0] = 0.0

    def start(self, est: np.ndarray, pf_state: np.ndarray) -> None:
        bumpless_start(self.controllers, est, pf_state, self.state)
        self._started[0] = 1.0
